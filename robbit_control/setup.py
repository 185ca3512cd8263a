"""Install robbit_control: executables go to lib/robbit_control/ where `ros2 run` finds them."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'robbit_control'

# Executable name -> entry point. Each is also installed as `robbit-<name>` (underscores
# as hyphens), the console script of the activated environment (DESIGN.md §6).
EXECUTABLES = {
    'motor_driver': 'robbit_control.motor_driver:main',
    'brake_trigger': 'robbit_control.brake_trigger:main',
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
    description='Robbit drivers: motor-torque driver and servo-brake trigger (MSI cycle).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()]
        + [f'robbit-{name.replace("_", "-")} = {target}' for name, target in EXECUTABLES.items()],
    },
)
