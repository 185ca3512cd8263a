"""Bags built from a known trajectory and known brake events (the analysis tests' input).

`write_run_bag` serializes real robbit_msgs / geometry_msgs messages with rclpy and writes them
with the recorder's own writer (robbit_bag.writer), so the analysis reads exactly
what the recorder would produce. Trajectory, at `rate` Hz from t = 0 to `duration`:

    x(t) = speed·t + amplitude·sin(2π t)       (whole 1 s periods cancel over a 10 s window)
    φ(t) = 0.3 sin(2π t / 0.25),  y = R − a cos φ (+ 0.02 in flight)
    in_contact = false for `flight` seconds after every brake

Installed (ROS-free at import; rclpy only when a bag is written), so that the analysis tests,
the benches and other packages' tests share one factory: ``from robbit_analysis import
synthetic``.
"""

import math
import pathlib

import numpy as np

R, A = 0.2, 0.1
NS = 1_000_000_000


def periodic_brakes(first=0.5, strides=(0.25,), duration=20.0):
    """Brake times [s] from `first`, cycling through `strides`, up to `duration`."""
    times, t, k = [], first, 0
    while t <= duration + 1e-9:
        times.append(round(t, 9))
        t += strides[k % len(strides)]
        k += 1
    return np.array(times)


def _stamp(msg, t_ns):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(t_ns), NS)


def write_run_bag(
    path,
    *,
    brake_times=None,
    impulses=0.05,
    duration=20.0,
    rate=500.0,
    speed=0.4,
    amplitude=0.02,
    flight=0.05,
    sim=True,
    mocap=False,
    mocap_speed=None,
    clock=True,
    motor_state=True,
    parameters=None,
    compression='zstd',
    close=True,
):
    """Write the bag; returns the McapBagWriter (still open when close=False).

    ``brake_times`` [s] default to :func:`periodic_brakes` over ``duration``.
    """
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock

    from robbit_bag.writer import McapBagWriter, qos_dict
    from robbit_msgs.msg import BrakeEvent, MotorState, RobotState

    path = pathlib.Path(path)
    writer = McapBagWriter(path, compression=compression, overwrite=True)
    writer.add_metadata('robbit', {'parameters': __import__('json').dumps(parameters or {})})
    reliable = [qos_dict(reliability='reliable')]
    sensor = [qos_dict(reliability='best_effort')]
    events = [qos_dict(reliability='reliable', durability='transient_local')]
    if sim:
        writer.add_topic('/robbit/sim/state', 'robbit_msgs/msg/RobotState', sensor)
    if mocap:
        writer.add_topic('/robbit/mocap/pose', 'geometry_msgs/msg/PoseStamped', sensor)
    if motor_state:
        writer.add_topic('/robbit/motor/state', 'robbit_msgs/msg/MotorState', reliable)
    writer.add_topic('/robbit/brake/events', 'robbit_msgs/msg/BrakeEvent', events)
    if clock:
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock', reliable)

    if brake_times is None:
        brake_times = periodic_brakes(duration=duration)
    brake_times = np.asarray(brake_times, dtype=float)
    impulses = np.broadcast_to(np.asarray(impulses, dtype=float), brake_times.shape)
    brake_ns = [round(t * NS) for t in brake_times]
    step_ns = round(NS / rate)
    n = round(duration * rate) + 1
    next_brake = 0
    last_brake_ns = None
    for i in range(n):
        t_ns = i * step_ns
        t = t_ns / NS
        if clock:
            c = Clock()
            c.clock.sec, c.clock.nanosec = divmod(t_ns, NS)
            writer.write('/clock', serialize_message(c), t_ns, t_ns)
        while next_brake < len(brake_ns) and brake_ns[next_brake] <= t_ns:
            ev = BrakeEvent()
            _stamp(ev, brake_ns[next_brake])
            ev.hop = next_brake + 1
            ev.impulse = float(impulses[next_brake])
            ev.relative_speed = ev.impulse / 1e-3
            ev.torque = 0.16
            writer.write('/robbit/brake/events', serialize_message(ev), t_ns, brake_ns[next_brake])
            last_brake_ns = brake_ns[next_brake]
            next_brake += 1
        airborne = last_brake_ns is not None and t_ns - last_brake_ns < round(flight * NS)
        x = speed * t + amplitude * math.sin(2 * math.pi * t)
        phi = 0.3 * math.sin(2 * math.pi * t / 0.25)
        y = R - A * math.cos(phi) + (0.02 if airborne else 0.0)
        if sim:
            st = RobotState()
            _stamp(st, t_ns)
            st.x, st.y, st.phi = x, y, phi
            st.flywheel_velocity = 50.0 * ((t_ns - (last_brake_ns or 0)) / NS)
            st.in_contact = not airborne
            writer.write('/robbit/sim/state', serialize_message(st), t_ns, t_ns)
        if mocap and i % 2 == 0:
            pose = PoseStamped()
            _stamp(pose, t_ns)
            pose.header.frame_id = 'world'
            mx = (mocap_speed if mocap_speed is not None else speed) * t + amplitude * math.sin(
                2 * math.pi * t
            )
            pose.pose.position.x, pose.pose.position.z = mx, y
            pose.pose.orientation.y = math.sin(-phi / 2)
            pose.pose.orientation.w = math.cos(-phi / 2)
            writer.write('/robbit/mocap/pose', serialize_message(pose), t_ns, t_ns)
        if motor_state and i % 5 == 0:
            ms = MotorState()
            _stamp(ms, t_ns)
            ms.torque_applied = 0.0 if airborne else 0.16
            writer.write('/robbit/motor/state', serialize_message(ms), t_ns, t_ns)
    if close:
        writer.close()
    return writer
