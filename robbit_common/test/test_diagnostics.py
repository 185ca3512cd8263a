"""robbit_common.diagnostics: node counters on /diagnostics, read back by parse_array.

The publishing node is a process of its own (real DDS); the test process reads /diagnostics
as the stack's monitor does.
"""

import signal
import subprocess
import sys
import textwrap
import types

import pytest

from robbit_common import diagnostics
from robbit_common.diagnostics import parse_array, parse_value

pytestmark = pytest.mark.ros

# A node on sim time with no /clock in the graph: its reports must go on (steady-clock timer).
PROBE = textwrap.dedent(
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from robbit_common import diagnostics
    from robbit_common.params import RobbitNode
    from robbit_common.stop_flag import stop_on_signals
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=['probe', '--ros-args', '-r', '__ns:=/robbit', '-r', '__node:=diag_probe',
                     '-p', 'use_sim_time:=true'],
               signal_handler_options=SignalHandlerOptions.NO)
    stop = stop_on_signals()
    node = RobbitNode('diag_probe')
    report = diagnostics.NodeDiagnostics(node, period=0.2)
    ticks = {'n': 0, 'stopping': 0}
    def values():
        ticks['n'] += 1
        return {'reports': ticks['n'], 'rate [Hz]': 5.0, 'stopping': ticks['stopping']}
    report.add_values(values)
    report.add_values(lambda: {'published /robbit/encoder': 1234})
    report.set_status(lambda: (diagnostics.WARN, 'a warning for the test'))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not stop.is_set():
        executor.spin_once(timeout_sec=0.05)
    ticks['stopping'] = 1
    print('final sent', report.publish(wait=1.0, final=True), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    """
)


def test_a_node_reports_its_counters_every_period_and_once_more_when_it_goes(test_node):
    from diagnostic_msgs.msg import DiagnosticArray

    from robbit_common.qos import contract_qos

    got = []
    sub = test_node.node.create_subscription(
        DiagnosticArray, '/diagnostics', got.append, contract_qos('/diagnostics', 50)
    )
    proc = subprocess.Popen([sys.executable, '-c', PROBE], stdout=subprocess.PIPE, text=True)
    try:
        test_node.wait_for_publishers(sub, timeout=30.0)
        test_node.spin_until(lambda: len(got) >= 3, timeout=20.0, what='three reports')
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
        test_node.spin_until(
            lambda: parse_array(got[-1])['/robbit/diag_probe'].get('final') == 1,
            timeout=10.0,
            what='the final report',
        )
    finally:
        proc.kill()
    assert proc.returncode == 0 and 'final sent True' in out
    reports = [parse_array(msg)['/robbit/diag_probe'] for msg in got]
    first = reports[0]
    assert first['level'] == diagnostics.WARN
    assert first['message'] == 'a warning for the test'
    assert first['hardware_id'] == 'robbit'
    assert first['published /robbit/encoder'] == 1234
    assert first['rate [Hz]'] == 5.0
    counts = [r['reports'] for r in reports]
    assert counts == sorted(counts) and len(set(counts)) == len(counts)
    assert reports[-1]['stopping'] == 1 and reports[0]['stopping'] == 0
    assert [r.get('final') for r in reports].count(1) == 1  # the last report only


def test_parse_array_reads_any_message_shaped_object():
    pair = types.SimpleNamespace
    msg = types.SimpleNamespace(
        status=[
            types.SimpleNamespace(
                name='/robbit/sim_node',
                level=b'\x02',
                message='slipping',
                hardware_id='robbit',
                values=[pair(key='slips', value='3'), pair(key='lag [ms]', value='12.5')],
            ),
            types.SimpleNamespace(
                name='/robbit/recorder', level=0, message='', hardware_id='robbit', values=[]
            ),
        ]
    )
    parsed = parse_array(msg)
    assert parsed['/robbit/sim_node'] == {
        'level': diagnostics.ERROR,
        'message': 'slipping',
        'hardware_id': 'robbit',
        'slips': 3,
        'lag [ms]': 12.5,
    }
    assert parsed['/robbit/recorder']['level'] == diagnostics.OK


def test_values_round_trip_and_levels_are_checked():
    for value in (0, -7, 123456789012, 0.1, 1e-12, float('inf'), True):
        text = diagnostics.format_value(value)
        back = parse_value(text)
        assert back == value or (value is True and back == 'true')
    assert parse_value('hello world') == 'hello world'
    assert diagnostics.level_byte(3) == b'\x03'
    assert diagnostics.level_byte(b'\x01') == b'\x01'
    with pytest.raises(ValueError, match='OK, WARN, ERROR or STALE'):
        diagnostics.level_byte(7)
