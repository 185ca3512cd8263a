"""Install robbit_bringup: executables go to lib/robbit_bringup/ where `ros2 run` finds them."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'robbit_bringup'

# Executable name -> entry point. Each is also installed as `robbit-<name>` (underscores
# as hyphens), the console script of the activated environment (DESIGN.md §6).
EXECUTABLES = {
    'recorder': 'robbit_bringup.recorder:main',
    'stack': 'robbit_bringup.stack:main',
    'demo': 'robbit_bringup.demo:main',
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
    description='Robbit bringup: one YAML, the stack launcher, launch file, MCAP recorder.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()]
        + [f'robbit-{name.replace("_", "-")} = {target}' for name, target in EXECUTABLES.items()],
    },
)
