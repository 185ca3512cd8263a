"""The environment is exactly what `make setup` produced, and the packages are laid out for
`ros2 run` (ament index, lib/<pkg>/<exe>) and for the activated shell (robbit-* scripts)."""

import configparser
import importlib.metadata
import os
import pathlib
import subprocess
import xml.etree.ElementTree as ET

import pytest

from robbit_common.testing import resolve_executable

ROOT = pathlib.Path(__file__).resolve().parents[1]
PYTHON_PACKAGES = ('robbit_sim', 'robbit_control', 'robbit_bringup', 'robbit_analysis')
ALL_PACKAGES = ('robbit_msgs', *PYTHON_PACKAGES)


def test_interpreter_and_ros_come_from_the_project_venv():
    import rclpy

    import robbit_msgs

    venv = (ROOT / '.venv').resolve()
    assert pathlib.Path(rclpy.__file__).resolve().is_relative_to(venv)
    # Not resolved: with --symlink-install the generated files are links into ros2_ws/build.
    install = ROOT / 'ros2_ws' / 'install'
    assert pathlib.Path(os.path.abspath(robbit_msgs.__file__)).is_relative_to(install)


def test_installed_distributions_are_exactly_the_lock_file():
    """Nothing installed by hand: every pip-installed distribution is pinned in the lock."""
    lock = {}
    for line in (ROOT / 'requirements.lock').read_text().splitlines():
        if line and not line.startswith('#'):
            name, version = line.split('==')
            lock[name.lower().replace('_', '-')] = version
    installed = {}
    for dist in importlib.metadata.distributions():
        if (dist.read_text('INSTALLER') or '').strip() == 'pip':
            name = dist.metadata['Name'].lower().replace('_', '-')
            if name != 'pip':
                installed[name] = dist.version
    assert installed == lock


def _executables(package):
    config = configparser.ConfigParser()
    config.read(ROOT / package / 'setup.cfg')
    lines = config.get('options.entry_points', 'console_scripts', fallback='').splitlines()
    executables = dict(line.split(' = ', 1) for line in lines if line.strip())
    if not executables:
        raise AssertionError(f'{package}/setup.cfg has no console_scripts')
    return executables


@pytest.mark.parametrize('package', ALL_PACKAGES)
def test_package_xml_is_format_3_with_a_valid_maintainer(package):
    root = ET.parse(ROOT / package / 'package.xml').getroot()
    assert root.tag == 'package' and root.get('format') == '3'
    assert root.findtext('name') == package
    maintainer = root.find('maintainer')
    assert maintainer is not None and '@' in maintainer.get('email', '')
    build_type = root.find('export/build_type').text
    assert build_type == ('ament_cmake' if package == 'robbit_msgs' else 'ament_python')


@pytest.mark.parametrize('package', PYTHON_PACKAGES)
def test_executables_resolve_like_ros2_run_and_as_console_scripts(package):
    from ament_index_python.packages import get_package_share_directory

    share = pathlib.Path(get_package_share_directory(package))
    assert (share / 'package.xml').is_file()
    for name in _executables(package):
        assert resolve_executable(package, name).is_file()
        script = 'robbit-' + name.replace('_', '-')
        found = subprocess.run(['which', script], capture_output=True, text=True)
        assert found.returncode == 0, f'{script} is not on PATH'
    for config in (ROOT / package / 'config').glob('*.yaml'):
        assert (share / 'config' / config.name).is_file()


def test_activate_works_from_any_directory(tmp_path):
    script = (
        f'cd {tmp_path} && source {ROOT}/ros2_ws/activate.sh && '
        'python -c "import rclpy, robbit_msgs.msg; print(robbit_msgs.msg.BrakeEvent.__name__)" && '
        'echo "$ROS_AUTOMATIC_DISCOVERY_RANGE ${ROS_LOCALHOST_ONLY-unset}"'
    )
    env = {k: v for k, v in os.environ.items() if k not in ('VIRTUAL_ENV', 'PYTHONPATH')}
    env['PATH'] = '/usr/local/bin:/usr/bin:/bin'
    env.pop('AMENT_PREFIX_PATH', None)
    env['ROS_LOCALHOST_ONLY'] = '1'
    out = subprocess.run(['bash', '-c', script], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ['BrakeEvent', 'LOCALHOST', 'unset']
