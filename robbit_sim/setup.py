"""Install robbit_sim: executables go to lib/robbit_sim/ where `ros2 run` finds them."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'robbit_sim'

# Executable name -> entry point. Each is also installed as `robbit-<name>` (underscores
# as hyphens), the console script of the activated environment (DESIGN.md §6).
EXECUTABLES = {
    'sim_node': 'robbit_sim.sim_node:main',
    'mocap_node': 'robbit_sim.mocap_node:main',
    'epos2_emulator': 'robbit_sim.emulator_nodes:epos2_main',
    'servo_emulator': 'robbit_sim.emulator_nodes:servo_main',
}

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Robbit maintainers',
    maintainer_email='robbit-maintainers@example.org',
    description='Robbit physics simulation, sim node, mocap source and device emulators.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()]
        + [f'robbit-{name.replace("_", "-")} = {target}' for name, target in EXECUTABLES.items()],
    },
)
