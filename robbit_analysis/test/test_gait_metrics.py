"""Online metrics: a replayed bag into the gait_metrics node gives the offline figures.

Both the node and the replay run as their own processes (ros2 run executables); the test node
only listens on gait/metrics. The bag's x is linear in t, so a best-effort sample dropped on
the way cannot change Δx; brakes (reliable, transient local) sit away from the whole seconds
at which the node publishes; the node's `latency` keeps a brake and the sample of the same
instant (different topics) on the same side of the window end.
"""

import math

import pytest

from robbit_analysis import synthetic as bf
from robbit_analysis.analyze import figures_for, run_series
from robbit_analysis.metrics import OnlineGaitMetrics, compute_gait_figures
from robbit_bag.reader import read_bag


def test_online_accumulator_matches_offline_function():
    import numpy as np

    t = np.arange(0, 15.0, 0.002)
    x = 0.35 * t + 0.01 * np.sin(2 * np.pi * t)
    brakes = bf.periodic_brakes(first=0.6, strides=(0.26,), duration=15.0)
    online = OnlineGaitMetrics(window=10.0)
    ends = iter((3.0, 9.99, 12.5, 14.998))
    end = next(ends)
    next_brake = 0
    for ti, xi in zip(t, x):  # fed as a live node is, queried as time passes
        while next_brake < len(brakes) and brakes[next_brake] <= ti:
            online.add_brake(brakes[next_brake], 0.05, next_brake + 1)
            online.add_brake(brakes[next_brake], 0.05, next_brake + 1)  # duplicate: ignored
            next_brake += 1
        online.add_sample(ti, xi)
        if ti >= end:
            got = online.figures(t_end=end)
            want = compute_gait_figures(t, x, brakes, np.full(len(brakes), 0.05), t_end=end)
            for key in (
                'speed',
                'impulse_per_distance',
                'hop_frequency',
                'hops',
                'window',
                'period',
                'gait',
                'first_brake_time',
                'transient_length',
            ):
                a, b = getattr(got, key), getattr(want, key)
                assert a == b or math.isclose(a, b, rel_tol=1e-12), (end, key)
            end = next(ends, math.inf)
    assert end == math.inf


@pytest.mark.ros
def test_replay_into_gait_metrics_gives_offline_figures(ros_processes, test_node, tmp_path):
    from rclpy.qos import QoSProfile

    from robbit_msgs.msg import GaitMetrics

    bag = tmp_path / 'replayed.mcap'
    bf.write_run_bag(
        bag,
        # off the windows' edges (they end on x.1 s): a brake exactly on an edge falls on either
        # side by the last bit of its stamp's float conversion, online and offline alike
        brake_times=bf.periodic_brakes(first=0.61, strides=(0.25,), duration=12.0),
        duration=12.0,
        speed=0.4,
        amplitude=0.0,
        motor_state=False,
    )
    received = []
    sub = test_node.node.create_subscription(
        GaitMetrics, 'gait/metrics', received.append, QoSProfile(depth=100)
    )
    metrics = ros_processes(
        'robbit_analysis',
        'gait_metrics',
        args=['--ros-args', '-r', '__ns:=/robbit'],
        params={'use_sim_time': True, 'window': 4.0},
    )
    test_node.wait_for_publishers(sub)
    replay = ros_processes(
        'robbit_analysis',
        'replay',
        args=[str(bag), '--rate', '2.0', '--wait-for', 'sim/state', 'brake/events'],
    )
    test_node.spin_until(lambda: not replay.alive(), timeout=60, what='the replay to finish')
    assert replay.proc.returncode == 0, replay.output()
    test_node.spin_until(lambda: len(received) >= 10, timeout=10, what='10 GaitMetrics')
    assert metrics.alive(), metrics.output()

    series = run_series(read_bag(bag))
    checked = 0
    for msg in received:
        end = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if end < 4.5:
            continue  # a full window only: its start never depends on the first sample
        entry = figures_for(series, window=4.0, t_end=end + 1e-6).as_dict()
        assert msg.header.frame_id == 'sim'
        assert msg.hops == entry['hops'], end
        assert msg.window == pytest.approx(entry['window'], rel=1e-9)
        assert msg.speed == pytest.approx(entry['speed'], rel=1e-9)
        assert msg.hop_frequency == pytest.approx(entry['hop_frequency'], rel=1e-9)
        assert msg.impulse_per_distance == pytest.approx(entry['impulse_per_distance'], rel=1e-9)
        checked += 1
    assert checked >= 6
    last = received[-1]
    assert last.window == pytest.approx(4.0, abs=1e-9) and last.hops == 16
    assert last.speed == pytest.approx(0.4, rel=1e-9)
