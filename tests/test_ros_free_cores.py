"""Every core imports with rclpy absent: physics, devices, simulated hardware and mocap, the MSI
cycle, motor and brake logic, protocols, bags, metrics, theory (docs/design.md, "Packages").

A fresh interpreter gets a ``sys.meta_path`` finder that refuses ``rclpy`` and then imports
every module of every Robbit Python package that is not ROS glue.  ROS_GLUE lists the modules
that may need rclpy (nodes, their topic adapters, the shared node plumbing); any other module,
a new one included, must stay importable without it.
"""

import json
import subprocess
import sys

PACKAGES = (
    'robbit_protocols',
    'robbit_common',
    'robbit_bag',
    'robbit_sim',
    'robbit_control',
    'robbit_analysis',
    'robbit_bringup',
)

ROS_GLUE = frozenset(
    {
        'robbit_common.params',
        'robbit_common.polled',
        'robbit_common.qos',
        'robbit_control.brake_trigger',
        'robbit_control.driver_main',
        'robbit_control.epos2_transport',
        'robbit_control.links',
        'robbit_control.motor_driver',
        'robbit_control.serial_servo_link',
        'robbit_control.transports',
        'robbit_sim.emulator_nodes',
        'robbit_sim.mocap_node',
        'robbit_sim.sim_node',
        'robbit_analysis.gait_metrics',
        'robbit_analysis.replay',
        'robbit_analysis.view',
        'robbit_bringup.recorder',
    }
)

PROBE = r"""
import importlib, json, pkgutil, sys

class NoRclpy:
    def find_spec(self, name, path=None, target=None):
        if name == 'rclpy' or name.startswith('rclpy.'):
            raise ImportError(f'rclpy is absent ({name})')
        return None

sys.meta_path.insert(0, NoRclpy())
packages, glue = json.loads(sys.argv[1]), set(json.loads(sys.argv[2]))
imported, failed = [], {}
for name in packages:
    package = importlib.import_module(name)
    for info in pkgutil.walk_packages(package.__path__, name + '.'):
        if info.name in glue:
            continue
        try:
            importlib.import_module(info.name)
            imported.append(info.name)
        except Exception as exc:
            failed[info.name] = f'{type(exc).__name__}: {exc}'
print(json.dumps({'imported': imported, 'failed': failed, 'rclpy': 'rclpy' in sys.modules}))
"""


def test_every_core_imports_without_rclpy():
    result = subprocess.run(
        [sys.executable, '-c', PROBE, json.dumps(PACKAGES), json.dumps(sorted(ROS_GLUE))],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.splitlines()[-1])
    assert report['failed'] == {}
    assert not report['rclpy']
    cores = set(report['imported'])
    # The cores the architecture promises, by name (a rename must update this list).
    for core in (
        'robbit_sim.physics.simulator',
        'robbit_sim.devices',
        'robbit_sim.hardware',
        'robbit_sim.mocap',
        'robbit_sim.emulators.epos2_emulator',
        'robbit_sim.emulators.arduino_emulator',
        'robbit_control.msi',
        'robbit_control.motor',
        'robbit_control.brake_logic',
        'robbit_control.epos2.device',
        'robbit_control.servo_client',
        'robbit_protocols.epos2.framing',
        'robbit_protocols.servo_line',
        'robbit_bag.reader',
        'robbit_bag.writer',
        'robbit_analysis.metrics',
        'robbit_analysis.theory.return_map',
    ):
        assert core in cores, core


def test_the_blocker_does_block():
    """The probe's finder really refuses rclpy (else the test above proves nothing)."""
    result = subprocess.run(
        [sys.executable, '-c', PROBE, json.dumps(['robbit_common']), json.dumps([])],
        capture_output=True,
        text=True,
        timeout=120,
    )
    report = json.loads(result.stdout.splitlines()[-1])
    assert 'rclpy is absent' in report['failed']['robbit_common.params']
