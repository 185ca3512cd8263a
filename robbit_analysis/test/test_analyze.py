"""The offline analysis on bags built from a known trajectory and known brake events.

Expected values follow from the construction (robbit_analysis.synthetic), not from earlier runs:
window (10, 20] s, x = v t + A sin(2π t) so Δx = 10 v exactly, brakes every 0.25 s from 0.5 s
so 40 brakes lie in the window.
"""

import json
import math

import numpy as np
import pytest

from robbit_analysis import synthetic as bf
from robbit_analysis.analyze import CSV_FIELDS, analyze_bag, main
from robbit_analysis.metrics import CubeParams
from robbit_analysis.theory.cube import cube_impulse_per_distance


def test_period_1_run_gives_the_constructed_figures(tmp_path):
    bag = tmp_path / 'p1.mcap'
    brakes = bf.periodic_brakes(strides=(0.25,))
    bf.write_run_bag(bag, brake_times=brakes, impulses=0.05, speed=0.4)
    entry, _series, figures, cube = analyze_bag(bag)
    assert figures.source == 'sim'
    assert figures.window == pytest.approx(10.0, abs=1e-12)
    assert figures.speed == pytest.approx(0.4, rel=1e-9)
    assert figures.hops == 40
    assert figures.impulse_per_distance == pytest.approx(40 * 0.05 / 4.0, rel=1e-9)
    assert figures.hop_frequency == pytest.approx(4.0, rel=1e-12)
    assert figures.period == pytest.approx(0.25, rel=1e-9)
    assert figures.gait == 'period-1'
    assert figures.first_brake_time == pytest.approx(0.5, abs=1e-9)
    assert figures.transient_hops == 0 and figures.transient_length == pytest.approx(0.5)
    assert figures.flight_fraction == pytest.approx(0.2, abs=1e-12)
    assert figures.strides.count == 39 and figures.strides.std == pytest.approx(0, abs=1e-9)
    want = cube_impulse_per_distance(
        0.4, lever=2 * (0.2 - 0.1), mass=0.974 + 0.431, inertia=3e-3, restitution=0.0
    )
    assert entry['cube_impulse_per_distance'] == pytest.approx(float(want), rel=1e-9)
    assert entry['cube_impulse_per_distance_087'] == pytest.approx(0.13 * float(want), rel=1e-9)
    assert cube == CubeParams()


def test_period_2_and_transient(tmp_path):
    bag = tmp_path / 'p2.mcap'
    # Three long transient strides, then alternating 0.2 / 0.3 s.
    head = [0.5, 1.1, 1.7, 2.3]
    tail = bf.periodic_brakes(first=2.3, strides=(0.2, 0.3))[1:]
    brakes = np.array(head + list(tail))
    bf.write_run_bag(bag, brake_times=brakes, impulses=0.04, speed=0.3)
    _entry, _series, figures, _cube = analyze_bag(bag)
    in_window = brakes[(brakes > 10.0) & (brakes <= 20.0)]
    assert figures.hops == len(in_window)
    assert figures.gait == 'period-2'
    assert figures.period == pytest.approx(np.mean(np.diff(in_window)), rel=1e-9)
    assert figures.speed == pytest.approx(0.3, rel=1e-9)
    assert figures.impulse_per_distance == pytest.approx(len(in_window) * 0.04 / 3.0, rel=1e-9)
    assert figures.hop_frequency == pytest.approx(len(in_window) / 10.0, rel=1e-12)
    assert figures.transient_hops == 3
    assert figures.transient_length == pytest.approx(2.3, abs=1e-9)


def test_irregular_gait_and_mocap_priority(tmp_path):
    bag = tmp_path / 'irr.mcap'
    rng = np.random.default_rng(3)
    brakes = np.round(np.cumsum(rng.uniform(0.2, 0.4, 80)), 3)
    brakes = brakes[brakes <= 20.0]
    # mocap says 0.5 m/s, ground truth 0.4: a bag with mocap is analysed from mocap.
    bf.write_run_bag(bag, brake_times=brakes, speed=0.4, mocap=True, mocap_speed=0.5)
    _entry, _series, figures, _cube = analyze_bag(bag)
    assert figures.source == 'mocap'
    assert figures.speed == pytest.approx(0.5, rel=1e-9)
    assert figures.gait == 'irregular'
    assert math.isnan(figures.transient_length)


def test_cli_writes_report_csv_and_plots(tmp_path, capsys):
    bags = []
    for speed, stride in ((0.3, 0.3), (0.45, 0.25)):
        bag = tmp_path / f'run_{speed}.mcap'
        bf.write_run_bag(
            bag,
            brake_times=bf.periodic_brakes(strides=(stride,)),
            speed=speed,
            parameters={'/robbit/sim_node': {'ros__parameters': {'radius': 0.2}}},
        )
        bags.append(str(bag))
    out = tmp_path / 'out'
    assert main([*bags, '--out', str(out)]) == 0
    report = json.loads((out / 'report.json').read_text())
    assert [e['name'] for e in report['bags']] == ['run_0.3', 'run_0.45']
    missing = set(CSV_FIELDS) - set(report['bags'][0])  # the JSON entry holds the CSV columns
    assert all(k.startswith('salvage_') for k in missing)  # but those of a salvaged bag
    assert report['bags'][1]['speed'] == pytest.approx(0.45, rel=1e-9)
    rows = (out / 'report.csv').read_text().splitlines()
    assert len(rows) == 3 and rows[0] == ','.join(CSV_FIELDS)
    for name in (
        'run_0.3_timeseries.png',
        'run_0.3_cycles.png',
        'speed_vs_impulse_per_distance.png',
    ):
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    printed = capsys.readouterr().out
    assert 'run_0.45: speed 0.450 m/s' in printed and 'period-1' in printed


def test_cli_errors_and_salvage(tmp_path, capsys):
    out = tmp_path / 'out'
    assert main([str(tmp_path / 'missing.mcap'), '--out', str(out), '--no-plots']) == 1
    assert 'no such bag' in capsys.readouterr().err

    bag = tmp_path / 'cut.mcap'
    writer = bf.write_run_bag(bag, duration=12.0, close=False)
    writer.flush()  # what a killed recorder leaves: flushed chunks, no summary or footer
    size = bag.stat().st_size
    with open(bag, 'r+b') as f:
        f.truncate(size - 100)  # and cut into the last chunk
    assert main([str(bag), '--out', str(out), '--no-plots']) == 1
    assert '--salvage' in capsys.readouterr().err
    assert main([str(bag), '--out', str(out), '--no-plots', '--salvage']) == 0
    entry = json.loads((out / 'report.json').read_text())['bags'][0]
    assert entry['salvaged'] and entry['salvage']['bytes_lost'] > 0
    assert entry['salvage']['messages_lost_estimate'] > 0
    assert 'salvaged' in capsys.readouterr().out
