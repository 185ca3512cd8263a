"""brake_trigger's ROS-free decisions (robbit_control.brake_logic): latch, staleness, enable.

The node over DDS is tested in test_brake_trigger_node.py; here the same rules without rclpy.
"""

from robbit_control.brake_logic import BrakeLogic
from robbit_control.msi import MsiCycle, MsiParams

DT = 0.001
GAIN = 1.0e-3


def logic(enabled=True):
    params = MsiParams(
        torque=0.16, impulse_limit=0.058, hold_time=0.1, release_delay=0.05, impulse_gain=GAIN
    )
    return BrakeLogic(MsiCycle(params, n=1), enabled)


def test_brake_level_is_sent_only_when_it_changes():
    brake = logic()
    sent = []
    for k in range(200):
        step = brake.on_sample(k * DT, k * DT, 0.0 if k > 120 else 0.5 * k)
        if step.brake is not None:
            sent.append((k, step.brake))
    # charging: no brake; the trigger engages once, the release follows once
    assert [level for _, level in sent] == [True, False]
    assert brake.brake is False
    assert all(step_k > 0 for step_k, _ in sent)


def test_stale_stream_gives_the_safe_brake_once_then_restarts_the_cycle():
    brake = logic()
    assert brake.check(0.0, 0.05, safe_brake=True) is None  # no sample yet: nothing to watch
    brake.on_sample(1.0, 1.0, 1.0)
    assert brake.check(1.04, 0.05, safe_brake=True) is None
    first = brake.check(1.2, 0.05, safe_brake=True)
    assert first.newly_stale and first.elapsed == 1.2 - 1.0 and first.brake is True
    again = brake.check(1.3, 0.05, safe_brake=True)
    assert not again.newly_stale and again.brake is None  # already engaged
    back = brake.on_sample(1.31, 1.31, 0.0)
    assert back.restarted and back.torque == 0.16  # a fresh stance: charging
    assert not brake.stale and back.brake is False  # the cycle releases the safe brake


def test_disabled_cycle_releases_and_gives_torque_zero():
    brake = logic(enabled=False)
    step = brake.on_sample(0.0, 0.0, 3.0)
    assert step.out is None and step.torque == 0.0 and step.brake is None
    assert brake.set_enabled(False) == (False, None)
    assert brake.set_enabled(True) == (True, None)
    assert brake.on_sample(0.001, 0.001, 3.0).torque == 0.16
    brake.brake = True  # engaged when the cycle is stopped
    assert brake.set_enabled(False) == (True, False)
    assert brake.release() is None  # already released
