"""Long bags: streamed columns equal the whole-bag reader, --start/--end windows, the rolling
plot and the zoomed time series."""

import numpy as np
import pytest

from robbit_analysis import synthetic as bf


@pytest.fixture(scope='module')
def long_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('long') / 'long.mcap'
    bf.write_run_bag(path, duration=90.0, rate=100.0, mocap=True)
    return path


def test_streamed_columns_equal_the_whole_bag_reader(long_bag):
    from robbit_analysis.analyze import FIELDS
    from robbit_bag.reader import read_bag, read_columns

    whole = read_bag(long_bag)
    streamed = read_columns(long_bag, FIELDS)
    for topic, fields in FIELDS.items():
        a, b = whole.topic(topic), streamed.topic(topic)
        assert np.array_equal(a.stamp_ns, b.stamp_ns), topic
        for name in fields:
            assert np.array_equal(a.field(name), b.field(name)), (topic, name)
    part = read_columns(long_bag, {'sim/state': ('x',)}, start=30.0, end=40.0)
    t = part.topic('sim/state').t
    assert t[0] == pytest.approx(30.0) and t[-1] <= 40.0 + 1e-9
    assert len(t) == pytest.approx(10 * 100, abs=2)


def test_start_end_pick_the_window(long_bag):
    from robbit_analysis.analyze import analyze_bag

    entry, series, figures, _ = analyze_bag(long_bag, start=20.0, end=40.0)
    assert series.t[0] == pytest.approx(20.0) and series.t[-1] == pytest.approx(40.0, abs=0.011)
    assert figures.window_end == pytest.approx(40.0, abs=0.011)
    assert entry['speed'] == pytest.approx(0.4, rel=0.01)  # the factory's mean speed
    assert series.brake_t.min() >= 20.0 and series.brake_t.max() <= 40.0


def test_long_run_report_has_rolling_figures_and_a_zoom(long_bag, tmp_path):
    from robbit_analysis import plots
    from robbit_analysis.analyze import analyze_bag, main

    assert main([str(long_bag), '--out', str(tmp_path)]) == 0
    assert (tmp_path / 'long_rolling.png').is_file()
    assert (tmp_path / 'long_timeseries.png').is_file()
    _, series, _, _ = analyze_bag(long_bag)
    t0, t1 = plots.zoom_window(series)
    assert t1 == pytest.approx(series.brake_t.max()) and 1.0 < t1 - t0 < 2.0  # 6 strides
    rolling = plots.rolling_figures(series, 10.0)
    assert np.nanmean(rolling['speed']) == pytest.approx(0.4, rel=0.01)
    assert np.nanmedian(rolling['stride']) == pytest.approx(0.25, abs=1e-6)
    ipd = rolling['impulse_per_distance']
    assert np.nanmedian(ipd) == pytest.approx(0.05 / (0.4 * 0.25), rel=0.05)


def test_bad_windows_are_refused(long_bag, tmp_path):
    from robbit_analysis.analyze import main

    with pytest.raises(SystemExit):
        main([str(long_bag), '--out', str(tmp_path), '--start', '5', '--end', '2'])
    with pytest.raises(SystemExit):
        main([str(long_bag), '--out', str(tmp_path), '--start', 'nan'])


def test_streamed_analysis_equals_the_whole_bag_analysis(long_bag):
    """analyze's default (streamed columns) gives the whole-bag reader's report and arrays
    (for a --start/--end window: the same arrays; run_start differs, see docs/analysis.md)."""
    from robbit_analysis.analyze import analyze_bag

    for window in ({}, {'start': 20.0, 'end': 40.0}):
        streamed = analyze_bag(long_bag, **window)
        whole = analyze_bag(long_bag, salvage=True, **window)
        for name, value in vars(whole[1]).items():
            if isinstance(value, np.ndarray):
                assert np.array_equal(getattr(streamed[1], name), value), (window, name)
    streamed, whole = analyze_bag(long_bag), analyze_bag(long_bag, salvage=True)
    assert streamed[2] == whole[2]
    for key, value in whole[0].items():
        if not key.startswith('salvage'):
            assert streamed[0][key] == value or value != value, key


def _mixed_bag(path, *, indexed=True):
    """Small chunks, MotorState whose fault string changes length, log times out of order."""
    from mcap.writer import IndexType, Writer
    from rclpy.serialization import serialize_message

    from robbit_bag.writer import message_definition
    from robbit_msgs.msg import MotorState, RobotState

    with open(path, 'wb') as f:
        writer = Writer(
            f, chunk_size=4096, index_types=IndexType.ALL if indexed else IndexType.NONE
        )
        writer.start(profile='ros2', library='test')
        channels = {}
        for topic, type_name in (
            ('/robbit/sim/state', 'robbit_msgs/msg/RobotState'),
            ('/robbit/motor/state', 'robbit_msgs/msg/MotorState'),
        ):
            schema = writer.register_schema(
                type_name, 'ros2msg', message_definition(type_name).encode()
            )
            channels[topic] = writer.register_channel(topic, 'cdr', schema)
        times = list(range(2000))
        times[500:600] = times[500:600][::-1]  # a stretch logged out of order
        for i in times:
            t_ns = i * 1_000_000
            st = RobotState()
            st.header.stamp.sec, st.header.stamp.nanosec = divmod(t_ns + 7, 1_000_000_000)
            st.x, st.phi, st.in_contact = 0.001 * i, np.sin(i), i % 3 == 0
            writer.add_message(channels['/robbit/sim/state'], t_ns, serialize_message(st), t_ns)
            if i % 4 == 0:
                ms = MotorState()
                ms.header.stamp.sec, ms.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
                ms.fault = ('', 'overcurrent', 'x')[i % 3]
                ms.header.frame_id = 'motor' if i % 5 else ''
                ms.torque_applied, ms.cycle_rate = 0.01 * i, 200.0 + i
                data = serialize_message(ms)
                writer.add_message(channels['/robbit/motor/state'], t_ns, data, t_ns)
        writer.finish()


@pytest.mark.parametrize('indexed', [True, False])
def test_streamed_columns_across_chunks_layouts_and_order(tmp_path, indexed):
    from robbit_bag.reader import read_bag, read_columns

    path = tmp_path / 'mixed.mcap'
    _mixed_bag(path, indexed=indexed)
    fields = {
        'sim/state': ('x', 'phi', 'in_contact'),
        'motor/state': ('torque_applied', 'cycle_rate', 'enabled'),
    }
    whole = read_bag(path)
    assert whole.count('sim/state') == 2000 and whole.count('motor/state') == 500
    for window in ((None, None), (0.3, 1.2)):
        streamed = read_columns(path, fields, start=window[0], end=window[1])
        for topic, names in fields.items():
            a, b = whole.topic(topic), streamed.topic(topic)
            lo = -1 if window[0] is None else window[0] * 1e9
            hi = np.inf if window[1] is None else window[1] * 1e9
            sel = (a.log_time_ns >= lo) & (a.log_time_ns <= hi)
            assert np.array_equal(a.log_time_ns[sel], b.log_time_ns), (topic, window)
            assert np.array_equal(a.stamp_ns[sel], b.stamp_ns), (topic, window)
            for name in names:
                assert np.array_equal(a.field(name)[sel], b.field(name)), (topic, name, window)
