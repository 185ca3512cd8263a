"""Long bags: streamed columns equal the whole-bag reader, --start/--end windows, the rolling
plot and the zoomed time series."""

import pathlib

import numpy as np
import pytest

FACTORY = pathlib.Path(__file__).with_name('test_bag_factory.py')


def _factory():
    import importlib.util

    spec = importlib.util.spec_from_file_location('test_bag_factory', FACTORY)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


bf = _factory()


@pytest.fixture(scope='module')
def long_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('long') / 'long.mcap'
    bf.write_run_bag(
        path, brake_times=bf.periodic_brakes(duration=90.0), duration=90.0, rate=100.0, mocap=True
    )
    return path


def test_streamed_columns_equal_the_whole_bag_reader(long_bag):
    from robbit_analysis.analyze import FIELDS
    from robbit_analysis.bag import read_bag, read_columns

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
