"""Helpers for tests that run real ROS 2 processes over DDS.

- `claim_domain_id(first, last)`: a ROS domain of this run's own (a lock file per id).
- `resolve_executable(pkg, exe)`: the file `ros2 run PKG EXE` would start (ament index prefix
  + lib/PKG/EXE), so tests start nodes exactly the way users do.
- `RosProcess`: one node process with its output captured; stopped with SIGINT (then SIGKILL)
  and checked for its exit code.
- `TestNode`: an rclpy node in the test process with helpers that wait for matched endpoints
  and for conditions, spinning the executor meanwhile (no fixed sleeps).
"""

from __future__ import annotations

import fcntl
import os
import pathlib
import random
import signal
import subprocess
import time

from ament_index_python.packages import get_package_prefix

from robbit_common.ros_args import format_parameter


def claim_domain_id(first: int = 1, last: int = 100):
    """Claim a free ROS_DOMAIN_ID in first..last and set it in os.environ.

    Each id has an exclusive lock file, so two test runs or benches on one machine never see
    each other's topics.  Returns the lock: keep it open while the domain is in use.  Test runs
    take 1..100, benches 101..200 (Fast DDS: ids up to 232; well inside the port map).
    """
    ids = list(range(first, last + 1))
    random.shuffle(ids)
    for domain in ids:
        handle = open(f'/tmp/robbit-ros-domain-{domain}.lock', 'w')  # noqa: SIM115 - held
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        return handle
    raise RuntimeError(f'no free ROS_DOMAIN_ID in {first}..{last}: too many concurrent runs')


def resolve_executable(package: str, executable: str) -> pathlib.Path:
    """Path of `ros2 run package executable`, resolved the way ros2run does."""
    path = pathlib.Path(get_package_prefix(package), 'lib', package, executable)
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise FileNotFoundError(f'{package}/{executable}: no executable at {path}')
    return path


class RosProcess:
    """A ROS 2 executable started as its own OS process (like `ros2 run`)."""

    def __init__(self, package, executable, args=(), params=None, log_dir=None, env=None):
        self.name = f'{package}/{executable}'
        cmd = [str(resolve_executable(package, executable)), *args]
        if params:
            cmd += ['--ros-args'] + [
                item for k, v in params.items() for item in ('-p', f'{k}:={format_parameter(v)}')
            ]
        log_dir = pathlib.Path(log_dir or '/tmp')
        self.log_path = log_dir / f'{package}.{executable}.{os.getpid()}.{time.monotonic_ns()}.log'
        self._log = open(self.log_path, 'wb')  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            cmd,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env={**os.environ, 'PYTHONUNBUFFERED': '1', **(env or {})},
            start_new_session=True,
        )

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors='replace')

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, wait, then SIGKILL; returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode


class TestNode:
    """An rclpy node for the test process; spin helpers instead of sleeps."""

    __test__ = False  # not a pytest class

    def __init__(self, name='robbit_test'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, namespace='/robbit', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate, timeout: float = 10.0, what: str = 'condition'):
        """Spin until predicate() is true; AssertionError naming `what` after timeout s."""
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                raise AssertionError(f'timed out after {timeout} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.05)

    def wait_for_subscribers(self, publisher, count=1, timeout=15.0):
        self.spin_until(
            lambda: publisher.get_subscription_count() >= count,
            timeout,
            f'{count} subscriber(s) on {publisher.topic_name}',
        )

    def wait_for_publishers(self, subscription, count=1, timeout=15.0):
        self.spin_until(
            lambda: subscription.get_publisher_count() >= count,
            timeout,
            f'{count} publisher(s) on {subscription.topic_name}',
        )

    def call(self, srv_type, name: str, request=None, timeout: float = 15.0):
        """Call a service over DDS (waiting for it to appear); its response."""
        client = self.node.create_client(srv_type, name)
        try:
            self.spin_until(client.service_is_ready, timeout, f'service {name}')
            future = client.call_async(request if request is not None else srv_type.Request())
            self.spin_until(future.done, timeout, f'the response of {name}')
            return future.result()
        finally:
            self.node.destroy_client(client)

    def lockstep_sample(self, clock, publisher, msg, t: float, answers: dict, what: str):
        """/clock to ``t`` [s] and the sample ``msg``, then spin until ``answers`` (keyed by the
        stamp in s, rounded to 1 µs) holds the node's answer to it, which is returned. Sent up
        to 5 times: a best-effort sample may be lost."""
        from rosgraph_msgs.msg import Clock

        key = round(t, 6)
        for _attempt in range(5):
            clock.publish(Clock(clock=to_time(t)))
            publisher.publish(msg)
            try:
                self.spin_until(lambda: key in answers, timeout=1.0, what=f'{what} for {t} s')
                return answers[key]
            except AssertionError:
                continue
        raise AssertionError(f'no {what} answered the sample at {t} s')

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


NS_ARGS = ['--ros-args', '-r', '__ns:=/robbit']  # a node started by hand into the namespace


def to_time(t: float):
    """builtin_interfaces/Time of t [s] (rounded to the nanosecond)."""
    from builtin_interfaces.msg import Time

    ns = round(t * 1e9)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def seconds(stamp) -> float:
    """A builtin_interfaces/Time in seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def spin_until_stopped(node) -> None:
    """Spin a helper process's node until Ctrl-C / SIGINT, then destroy it and shut down."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


ROBBIT_MESSAGE_TYPES = (
    'BrakeCommand',
    'BrakeEvent',
    'EncoderState',
    'GaitMetrics',
    'HwMotorCommand',
    'HwMotorFeedback',
    'HwServoCommand',
    'MotorCommand',
    'MotorState',
    'RobotState',
)

_INT_RANGES = {
    'int8': (-128, 127),
    'uint8': (0, 255),
    'int16': (-32768, 32767),
    'uint16': (0, 65535),
    'int32': (-(2**31), 2**31 - 1),
    'uint32': (0, 2**32 - 1),
    'int64': (-(2**63), 2**63 - 1),
    'uint64': (0, 2**64 - 1),
}


def filled_message(msg_class, seed: int = 7):
    """An instance with every field set to a distinct, deterministic, non-default value.

    Integers use values near their type's limits (catches width/sign mistakes), floats
    values that are exact in binary but not round, strings non-empty text.
    """
    msg = msg_class()
    for index, (name, ftype) in enumerate(msg_class.get_fields_and_field_types().items()):
        k = seed + index
        if ftype == 'std_msgs/Header':
            msg.header.stamp.sec = 1000 + k
            msg.header.stamp.nanosec = 123456789 + k
            msg.header.frame_id = f'frame_{msg_class.__name__.lower()}'
        elif ftype in ('double', 'float'):
            setattr(msg, name, (k + 0.25) * (-1) ** k * (1.5 if ftype == 'double' else 1.0))
        elif ftype in _INT_RANGES:
            low, high = _INT_RANGES[ftype]
            setattr(msg, name, high - k if k % 2 else max(low, -high + k) if low else k)
        elif ftype == 'boolean':
            setattr(msg, name, True)
        elif ftype == 'string':
            setattr(msg, name, f'text {name} {k} µ')
        else:
            raise TypeError(f'{msg_class.__name__}.{name}: no filler for type {ftype}')
    return msg
