"""Install robbit_analysis: executables go to lib/robbit_analysis/ where `ros2 run` finds them."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'robbit_analysis'

# Executable name -> entry point. Each is also installed as `robbit-<name>` (underscores
# as hyphens), the console script of the activated environment (DESIGN.md §6).
EXECUTABLES = {
    'fixed_points': 'robbit_analysis.fixed_points_cli:main',
    'sweep': 'robbit_analysis.sweep:main',
    'analyze': 'robbit_analysis.analyze:main',
    'replay': 'robbit_analysis.replay:main',
    'gait_metrics': 'robbit_analysis.gait_metrics:main',
    'view': 'robbit_analysis.view:main',
    'animate': 'robbit_analysis.animate:main',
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
    description='Robbit analysis: bags, replay, gait metrics, return map, fixed points, sweeps.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()]
        + [f'robbit-{name.replace("_", "-")} = {target}' for name, target in EXECUTABLES.items()],
    },
)
