"""robbit_bringup.health: the health figures of a run from its nodes' /diagnostics reports."""

import pytest

from robbit_bringup.health import (
    NodeHealth,
    cpu_times,
    format_health,
    run_health,
    steal_percent,
)


def reports():
    """Final reports of a small run, as robbit_common.diagnostics.parse_array gives them."""
    return {
        'sim_node': {
            'published /robbit/hw/motor/feedback': 1000,
            'published /clock': 100,
            'received /robbit/hw/motor/command': 60,
            'slips': 2,
            'slipped [ms]': 230.5,
            'sched gap max [ms]': 41.0,
            'final': 1,
        },
        'motor_driver': {
            'published /robbit/encoder': 1000,
            'received /robbit/hw/motor/feedback': 1000,
            'trips watchdog': 3,
            'trips wall_watchdog': 1,
            'sched gap max [ms]': 2.5,
            'final': 1,
        },
        'brake_trigger': {
            'received /robbit/encoder': 990,
            'trips stale_encoder': 4,
            'sched gap max [ms]': 3.0,
            'final': 1,
        },
        'recorder': {
            'wrote /robbit/hw/motor/feedback': 998,
            'wrote /robbit/encoder': 1000,
            'wrote /clock': 100,
            'recorder lost': 2,
            'final': 1,
        },
    }


def test_health_figures_come_from_the_reports():
    nodes = {name: NodeHealth.from_values(values) for name, values in reports().items()}
    health = run_health(nodes, '/robbit', host_steal=7.25)
    assert health['feedback_samples'] == 1000 and health['samples_at_controller'] == 990
    assert health['controller_sample_ratio'] == pytest.approx(0.99)
    assert health['watchdog_trips'] == 3 and health['wall_watchdog_trips'] == 1
    assert health['stale_encoder_trips'] == 4
    assert health['recorder_lost'] == 2
    assert health['unrecorded'] == 2  # feedback 1000 published, 998 in the bag
    assert health['slips'] == 2 and health['slipped_ms'] == 230.5
    assert health['sched_gap_max_ms'] == {
        'sim_node': 41.0,
        'motor_driver': 2.5,
        'brake_trigger': 3.0,
    }
    line = format_health(health)
    for text in (
        'host steal 7.2 %',
        'largest scheduling gap brake_trigger 3.0 ms, motor_driver 2.5 ms, sim_node 41.0 ms',
        'sim slips 2 (230.5 ms',
        'watchdog trips 3',
        'encoder-timeout trips 4',
        'wall-time watchdog trips 1',
        'recorder lost 2 messages',
    ):
        assert text in line, line


def test_a_node_without_its_final_report_does_not_count_for_the_bag_check():
    values = reports()
    values['sim_node'].pop('final')  # killed: its last periodic report is all there is
    nodes = {name: NodeHealth.from_values(v) for name, v in values.items()}
    health = run_health(nodes)
    assert health['unrecorded'] == 0  # its partial counts are not held against the bag
    assert health['watchdog_trips'] == 3  # the trips it did report still count
    values['recorder'].pop('final')
    nodes = {name: NodeHealth.from_values(v) for name, v in values.items()}
    assert run_health(nodes)['unrecorded'] is None


def test_missing_reports_leave_the_figures_unknown():
    health = run_health({'sim_node': NodeHealth.from_values({})})
    assert health['controller_sample_ratio'] is None and health['recorder_lost'] is None
    assert health['watchdog_trips'] == 0 and health['sched_gap_max_ms'] == {}
    assert 'watchdog trips 0' in format_health(health)


def test_steal_comes_from_proc_stat(tmp_path):
    stat = tmp_path / 'stat'
    stat.write_text('cpu  100 0 50 800 10 0 5 35 0 0\ncpu0 1 2 3\n')
    before = cpu_times(str(stat))
    assert before == (35, 1000)
    stat.write_text('cpu  200 0 100 1550 20 0 10 120 0 0\n')
    assert steal_percent(before, cpu_times(str(stat))) == pytest.approx(100 * 85 / 1000)
    assert steal_percent(None, before) is None
    assert cpu_times(str(tmp_path / 'missing')) is None
    live = cpu_times()
    assert live is None or live[1] > 0
