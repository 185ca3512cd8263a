"""Replay publishes a bag's topics with their recorded QoS and timing, and /clock.

The replay runs as its own process; the test node subscribes to a reliable topic (motor/state),
the transient-local brake events and /clock, and checks contents, order and pacing.
"""

import time

import pytest

from robbit_analysis import synthetic as bf


def test_recorded_qos_follows_the_offers():
    from rclpy.qos import QoSDurabilityPolicy, QoSReliabilityPolicy

    from robbit_analysis.replay import recorded_qos
    from robbit_bag.writer import qos_dict, qos_profiles_yaml

    events = recorded_qos(
        {
            'offered_qos_profiles': qos_profiles_yaml(
                [qos_dict(reliability='reliable', durability='transient_local')]
            )
        }
    )
    assert events.reliability == QoSReliabilityPolicy.RELIABLE
    assert events.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL
    mixed = recorded_qos(
        {
            'offered_qos_profiles': qos_profiles_yaml(
                [qos_dict(reliability='reliable'), qos_dict(reliability='best_effort')]
            )
        }
    )
    assert mixed.reliability == QoSReliabilityPolicy.BEST_EFFORT
    assert recorded_qos({}).reliability == QoSReliabilityPolicy.BEST_EFFORT


@pytest.mark.ros
def test_replay_publishes_contents_clock_and_timing(ros_processes, test_node, tmp_path):
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from robbit_bag.reader import read_bag
    from robbit_msgs.msg import BrakeEvent, MotorState

    bag = tmp_path / 'play.mcap'
    duration, rate = 3.0, 2.0
    bf.write_run_bag(
        bag,
        duration=duration,
        rate=200.0,
        sim=False,
    )
    original = read_bag(bag)
    states, events, clocks = [], [], []
    arrival = []

    def on_state(msg):
        states.append(msg)
        arrival.append(time.monotonic())

    test_node.node.create_subscription(MotorState, 'motor/state', on_state, QoSProfile(depth=1000))
    test_node.node.create_subscription(
        BrakeEvent,
        'brake/events',
        events.append,
        QoSProfile(
            depth=100,
            reliability=QoSReliabilityPolicy.RELIABLE,
            durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
        ),
    )
    test_node.node.create_subscription(Clock, '/clock', clocks.append, QoSProfile(depth=1000))
    replay = ros_processes(
        'robbit_analysis',
        'replay',
        args=[str(bag), '--rate', str(rate), '--wait-for', 'motor/state'],
    )
    test_node.spin_until(lambda: not replay.alive(), timeout=60, what='the replay to finish')
    assert replay.proc.returncode == 0, replay.output()
    want_states = original.topic('motor/state')
    test_node.spin_until(lambda: len(states) == len(want_states), timeout=10, what='all states')

    def stamps_of(msgs):
        return [(m.header.stamp.sec, m.header.stamp.nanosec) for m in msgs]

    assert stamps_of(states) == stamps_of(want_states.messages)
    assert [m.torque_applied for m in states] == [m.torque_applied for m in want_states.messages]
    test_node.spin_until(
        lambda: len(events) == original.count('brake/events'), timeout=10, what='all brake events'
    )
    assert [e.hop for e in events] == list(range(1, len(events) + 1))
    # /clock comes from the log times, non-decreasing, ending at the bag's last log time.
    stamps = [c.clock.sec * 10**9 + c.clock.nanosec for c in clocks]
    assert stamps == sorted(stamps) and stamps[-1] == round(duration * 1e9)
    # Original spacing divided by the rate: never faster (the schedule is absolute); the upper
    # bound is generous because 2 shared cores can stall delivery.
    span = arrival[-1] - arrival[0]
    assert duration / rate * 0.9 < span < duration / rate * 4.0, span


def test_replay_refuses_a_truncated_bag(tmp_path):
    from robbit_analysis.replay import main

    bag = tmp_path / 'cut.mcap'
    bag.write_bytes(b'\x89MCAP0\r\n' + b'\0' * 20)
    assert main([str(bag)]) == 1
