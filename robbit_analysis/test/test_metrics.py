"""metrics.py on arrays: the definitions of docs/analysis.md, checked against closed forms."""

import math

import numpy as np
import pytest

from robbit_analysis.metrics import (
    CubeParams,
    classify_gait,
    compute_gait_figures,
    cycle_segments,
    flight_fraction,
    steady_tail,
    window_figures,
)
from robbit_analysis.theory.cube import cube_line_for


def test_gait_classes_with_the_2_percent_tolerance():
    assert classify_gait([0.3] * 8) == 'period-1'
    assert classify_gait([0.3, 0.305, 0.297, 0.302]) == 'period-1'  # within 2 % of the mean
    assert classify_gait([0.2, 0.3] * 4) == 'period-2'
    assert classify_gait([0.2, 0.3, 0.2, 0.3, 0.2, 0.33]) == 'irregular'  # 0.33 is 6 % off
    assert classify_gait([0.3, 0.25, 0.41, 0.28, 0.35]) == 'irregular'
    assert classify_gait([0.3, 0.3]) == 'none'
    assert classify_gait([]) == 'none'
    # (the sweep's cases, from test_sweep when the sweep had its own copy of the figures)
    assert classify_gait([0.2, 0.4] * 4) == 'period-2'
    assert classify_gait([0.2, 0.3, 0.5, 0.25, 0.41, 0.33]) == 'irregular'


def test_window_figures_are_the_definitions():
    core = window_figures(2.0, 4.0, [0.05] * 8, [0.5] * 7)
    assert core.speed == 0.5 and core.hop_frequency == 2.0 and core.hops == 8
    assert core.impulse == pytest.approx(0.4)
    assert core.impulse_per_distance == pytest.approx(0.2)
    assert core.period == 0.5 and core.gait == 'period-1'
    still = window_figures(0.0, 4.0, [], [])
    assert still.speed == 0.0 and math.isnan(still.impulse_per_distance)
    assert math.isnan(still.period) and still.gait == 'none' and still.hops == 0


def test_steady_tail_finds_the_end_of_the_transient():
    strides = [0.5, 0.45, 0.4, 0.3, 0.3, 0.3, 0.3, 0.3]
    assert steady_tail(strides, 'period-1') == 3
    strides = [0.6, 0.6, 0.2, 0.3, 0.2, 0.3, 0.2, 0.3, 0.2, 0.3]
    assert steady_tail(strides, 'period-2') == 2
    assert steady_tail(strides, 'irregular') == len(strides)


def test_window_is_half_open_and_covers_the_last_seconds():
    t = np.linspace(0.0, 20.0, 20001)
    x = 0.5 * t
    brakes = np.arange(0.5, 20.01, 0.5)  # one exactly at the window start (10.0): not counted
    fig = compute_gait_figures(t, x, brakes, np.full(len(brakes), 0.1))
    assert fig.window_start == pytest.approx(10.0) and fig.window == pytest.approx(10.0)
    assert fig.hops == 20
    assert fig.impulse_per_distance == pytest.approx(20 * 0.1 / 5.0)
    assert fig.hop_frequency == pytest.approx(2.0)
    assert fig.period == pytest.approx(0.5)
    assert fig.first_brake_time == pytest.approx(0.5)
    # A shorter run uses all of it.
    short = compute_gait_figures(t[t <= 4], x[t <= 4], brakes, np.ones(len(brakes)))
    assert short.window == pytest.approx(4.0) and short.hops == 8


def test_given_end_and_window():
    t = np.arange(0, 30.0, 0.01)
    x = 0.2 * t
    brakes = np.arange(0.25, 30.0, 0.3)
    fig = compute_gait_figures(t, x, brakes, np.ones(len(brakes)), window=5.0, t_end=12.0)
    assert fig.window_end == pytest.approx(12.0) and fig.window == pytest.approx(5.0)
    assert fig.hops == np.count_nonzero((brakes > 7.0 + 1e-9) & (brakes <= 12.0 + 1e-9))


def test_no_motion_and_no_brakes_are_undefined_not_errors():
    t = np.linspace(0, 5, 100)
    fig = compute_gait_figures(t, np.zeros(100), [], [])
    assert fig.speed == 0.0 and math.isnan(fig.impulse_per_distance)
    assert fig.hops == 0 and fig.gait == 'none' and math.isnan(fig.period)
    assert math.isnan(fig.cube_impulse_per_distance)
    assert compute_gait_figures([1.0], [0.0], [], []).window == 0.0


def test_cube_lines_are_eq_21_of_theory_cube():
    t = np.linspace(0, 20, 2001)
    fig = compute_gait_figures(t, 0.6 * t, [1.0, 2.0], [0.05, 0.05])
    cube = CubeParams()
    assert fig.cube_impulse_per_distance == pytest.approx(float(cube_line_for(cube, 0.6)))
    assert fig.cube_impulse_per_distance_087 == pytest.approx(
        float(cube_line_for(cube, 0.6, restitution=0.87))
    )
    # l = 2 (R - a) with the run's parameters, whichever node declared them.
    params = CubeParams.from_run_parameters(
        {
            '/robbit/sim_node': {
                'ros__parameters': {
                    'radius': 0.25,
                    'eccentricity': 0.05,
                    'body_mass': 1.0,
                    'flywheel_mass': 0.5,
                }
            }
        }
    )
    assert params.lever == pytest.approx(0.4) and params.mass == pytest.approx(1.5)


def test_flight_fraction_from_contact_flags_and_from_the_mocap_gap():
    t = np.arange(0, 10, 0.001)
    contact = (np.arange(len(t)) % 250) >= 50  # 50 of every 250 samples in flight
    assert flight_fraction(0.0, 10.0, contact_t=t, in_contact=contact) == pytest.approx(
        0.2, abs=1e-3
    )
    cube = CubeParams()
    phi = 0.2 * np.sin(t)
    y = cube.radius - cube.eccentricity * np.cos(phi) + np.where(contact, 0.0, 0.01)
    assert flight_fraction(0.0, 10.0, t=t, y=y, phi=phi) == pytest.approx(0.2, abs=1e-3)


def test_cycle_segments_go_from_brake_to_brake():
    t = np.arange(0, 3.0, 0.01)
    segs = cycle_segments(t, {'x': 0.5 * t, 'y': np.sin(t)}, [0.5, 1.0, 1.5, 2.0], count=2)
    assert len(segs) == 2
    assert segs[0]['progress'][0] == 0.0 and segs[0]['progress'][-1] == pytest.approx(100.0)
    assert segs[1]['x'][0] == 0.0 and segs[1]['x'][-1] == pytest.approx(0.25)


def test_a_reset_splits_the_run_and_the_distance_is_the_travel_within_segments():
    """Issue 13 item 6: reset at 10.5 s (x back to 0), 0.1 m/s before, 0.13 m/s after; the
    10 s window's distance is 0.05 + 0.13 * 9.5 m, not x(20) - x(10); the stride across the
    reset is left out; both segments are reported."""
    from robbit_analysis.metrics import travelled

    t = np.arange(0.0, 20.0 + 1e-9, 0.004)
    x = np.where(t < 10.5, 0.1 * t, 0.13 * (t - 10.5))
    brakes = np.concatenate((np.arange(0.3, 10.5, 0.5), np.arange(10.9, 20.0, 0.5)))
    fig = compute_gait_figures(t, x, brakes, np.full(len(brakes), 0.058), window=10.0)
    assert fig.resets == 1 and len(fig.segments) == 2
    assert fig.distance == pytest.approx(0.05 + 0.13 * 9.5, abs=2e-3)
    assert fig.segments[0]['distance'] == pytest.approx(0.1 * 10.5, abs=2e-3)
    assert fig.segments[1]['distance'] == pytest.approx(0.13 * 9.5, abs=2e-3)
    assert fig.strides.max == pytest.approx(0.5) and fig.gait == 'period-1'
    # a run without a reset is unchanged
    smooth, starts = travelled(t, 0.1 * t)
    assert len(starts) == 0 and np.array_equal(smooth, 0.1 * t)
    # a reset seen over two samples (a pose half-way, as mocap gave on a stack run) is one
    # reset and two segments, not an empty third one between them
    halfway = x.copy()
    k = int(np.searchsorted(t, 10.5))
    halfway[k] = 0.5 * (x[k - 1] + x[k + 1])
    fig = compute_gait_figures(t, halfway, brakes, np.full(len(brakes), 0.058), window=10.0)
    assert fig.resets == 1 and len(fig.segments) == 2, fig.segments
    assert fig.segments[0]['distance'] == pytest.approx(0.1 * 10.5, abs=2e-3)
    assert fig.segments[1]['distance'] == pytest.approx(0.13 * 9.5, abs=2e-3)
