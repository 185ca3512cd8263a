"""The live view's reading of the nodes' /diagnostics reports (ROS-free): the DiagnosticArray
layout rebuilt for Foxglove, and the run's health joined from the reports."""

from robbit_analysis.diagnostics_view import diagnostic_array, graph_health
from robbit_common.published import PublishRates

REPORTS = {
    '/robbit/sim_node': {
        'level': 0,
        'message': 'stepping',
        'hardware_id': 'robbit',
        'published /robbit/hw/motor/feedback': 1000,
        'rate /robbit/hw/motor/feedback [Hz]': 999.5,
        'real-time factor': 0.998,
        'sim time [s]': 1.0,
        'paused': 'no',
    },
    '/robbit/motor_driver': {
        'level': 1,
        'message': 'watchdog tripped',
        'received /robbit/hw/motor/feedback': 990,
        'published /robbit/encoder': 990,
        'trips watchdog': 2,
    },
    '/robbit/brake_trigger': {'level': 0, 'received /robbit/encoder': 985, 'trips stale': 1},
    '/robbit/recorder': {
        'level': 0,
        'wrote /robbit/encoder': 990,
        'wrote /robbit/hw/motor/feedback': 1000,
        'recorder lost': 0,
        'paused': 'yes',
    },
}


def test_health_joins_senders_and_receivers():
    health = graph_health(REPORTS)
    feedback = health['streams']['/robbit/hw/motor/feedback']
    assert feedback['publisher'] == 'sim_node' and feedback['sent'] == 1000
    assert feedback['received'] == {'motor_driver': 990, 'recorder': 1000}
    assert feedback['delivered'] == {'motor_driver': 0.99, 'recorder': 1.0}
    assert health['streams']['/robbit/encoder']['delivered']['brake_trigger'] == 0.994949
    assert health['trips'] == {'watchdog': 2, 'stale': 1}
    assert health['real_time_factor'] == 0.998 and health['recorder_paused'] is True
    assert health['nodes']['motor_driver'] == 'WARN: watchdog tripped'
    assert health['rates'] == {'sim_node /robbit/hw/motor/feedback [Hz]': 999.5}


def test_diagnostic_array_has_the_ros_layout():
    array = diagnostic_array(REPORTS, 1_500_000_000)
    assert array['header']['stamp'] == {'sec': 1, 'nsec': 500_000_000}
    by_name = {s['name']: s for s in array['status']}
    assert by_name['/robbit/motor_driver']['level'] == 1
    values = {v['key']: v['value'] for v in by_name['/robbit/sim_node']['values']}
    assert values['real-time factor'] == '0.998' and 'level' not in values


def test_publish_rates_are_per_wall_second_between_reports():
    import types

    node = types.SimpleNamespace(published_counts={'/a': 0})
    times = iter([10.0, 12.0])
    rates = PublishRates(node, now=lambda: next(times))
    assert rates() == {}  # the first report only starts the count
    node.published_counts = {'/a': 3000, '/b': 10}
    assert rates() == {'rate /a [Hz]': 1500.0, 'rate /b [Hz]': 5.0}
