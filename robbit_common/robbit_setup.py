"""The one setup() of every Robbit ament_python package, imported by each package's setup.py.

Each executable (setup.cfg ``[options.entry_points] console_scripts``) is installed into
lib/<package>/ only, where ``ros2 run`` and
``ros2 pkg executables`` find it once.  The ``robbit-<name>`` commands of the activated
environment (underscores as hyphens) are links made by tools/build_ws.sh in
ros2_ws/install/robbit_bin, which ros2_ws/activate.sh puts on PATH.
"""

from glob import glob

from setuptools import find_packages, setup


def robbit_setup(package_name: str, description: str) -> None:
    """setup() for ``package_name``; its executables are the console_scripts of setup.cfg."""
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
        description=description,
        license='Apache-2.0',
    )
