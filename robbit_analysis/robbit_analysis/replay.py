"""``replay BAG [--rate R] [--topics T ...] [--loop] [--wait-for T ...] [--view]``: play a bag.

Publishes every recorded topic (or the chosen ones) as serialized CDR, with the QoS recorded in
the channel's ``offered_qos_profiles`` (reliable / transient local only when every recorded
publisher offered it), in log-time order with the original spacing divided by ``--rate``, and
``/clock`` from the log times (the recorded /clock is not replayed: the generated one replaces
it, as ``ros2 bag play --clock`` does). Consumers run with ``use_sim_time:=true``.
``--wait-for`` holds the start until each named topic has a subscriber (e.g. gait_metrics),
so nothing is published into the void. ``--view`` also starts the live Foxglove view
(robbit_analysis.view, ``--view-port``, default 8765) on the replayed topics, waits until it
has subscribed, and stops it after the playback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import subprocess
import sys
import time

os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

from mcap.reader import make_reader
import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)

from robbit_bag.reader import DAMAGE_ERRORS, BagError, check_mcap, has_footer
from robbit_bag.writer import adapt_qos_to_offers, parse_qos_profiles

CLOCK_TOPIC = '/clock'


def recorded_qos(metadata: dict) -> QoSProfile:
    """Publisher QoS from a channel's offered_qos_profiles (rosbag2's rule, deep history)."""
    rule = adapt_qos_to_offers(parse_qos_profiles(metadata.get('offered_qos_profiles') or ''))
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_LAST,
        depth=1000,  # never overwrite unacknowledged samples of a reliable stream
        reliability=QoSReliabilityPolicy.RELIABLE
        if rule['reliability'] == 'reliable'
        else QoSReliabilityPolicy.BEST_EFFORT,
        durability=QoSDurabilityPolicy.TRANSIENT_LOCAL
        if rule['durability'] == 'transient_local'
        else QoSDurabilityPolicy.VOLATILE,
    )


def _message_class(type_name: str):
    package, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def check_bag(path) -> None:
    """BagError saying what the file is unless it is a finished, readable MCAP bag."""
    if os.path.isdir(path):
        raise BagError(f'{path}: a directory; give the .mcap file')
    check_mcap(path)  # missing, empty, text, other bytes
    if not has_footer(path):
        raise BagError(
            f'{path}: truncated (no MCAP footer: the recorder was killed); rewrite it first '
            'with robbit_bag.reader.salvage_file'
        )
    try:
        with open(path, 'rb') as f:
            summary = make_reader(f).get_summary()
    except Exception as error:  # mcap raises McapError, struct.error, ... on damaged bytes
        raise BagError(f'{path}: unreadable MCAP ({type(error).__name__}: {error})') from None
    if summary is None:
        raise BagError(f'{path}: no summary section (not written by a finished recorder)')


class Player:
    """Publishers for a bag's channels and the paced playback loop."""

    def __init__(self, node, path, topics=None, rate=1.0):
        from rosgraph_msgs.msg import Clock

        check_bag(path)
        self.node, self.path, self.rate = node, path, float(rate)
        self.Clock = Clock
        with open(path, 'rb') as f:
            summary = make_reader(f).get_summary()
        self.publishers = {}
        for channel in summary.channels.values():
            if channel.topic == CLOCK_TOPIC:
                continue
            if topics and not any(
                channel.topic == t or channel.topic.endswith('/' + t.lstrip('/')) for t in topics
            ):
                continue
            type_name = summary.schemas[channel.schema_id].name
            self.publishers[channel.id] = node.create_publisher(
                _message_class(type_name), channel.topic, recorded_qos(channel.metadata)
            )
        self.clock_pub = node.create_publisher(
            Clock, CLOCK_TOPIC, QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE)
        )
        self.published = 0

    def wait_for_subscribers(self, topics, timeout=60.0) -> bool:
        wanted = [
            pub
            for pub in self.publishers.values()
            if any(
                pub.topic_name == t or pub.topic_name.endswith('/' + t.lstrip('/')) for t in topics
            )
        ]
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(pub.get_subscription_count() > 0 for pub in wanted):
                return True
            time.sleep(0.02)
        return False

    def _publish_clock(self, t_ns: int) -> None:
        msg = self.Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.clock_pub.publish(msg)

    def play_once(self) -> None:
        """One pass through the bag; BagError if its data turn out damaged on the way."""
        try:
            self._play_once()
        except DAMAGE_ERRORS as error:
            raise BagError(
                f'{self.path}: damaged data after {self.published} messages '
                f'({type(error).__name__}: {error}); rewrite it with '
                'robbit_bag.reader.salvage_file'
            ) from None

    def _play_once(self) -> None:
        start_wall = None
        start_log = None
        last_clock = None
        with open(self.path, 'rb') as f:
            reader = make_reader(f)
            for _schema, channel, message in reader.iter_messages(log_time_order=True):
                publisher = self.publishers.get(channel.id)
                if publisher is None:
                    continue
                if start_wall is None:
                    start_wall, start_log = time.monotonic(), message.log_time
                target = start_wall + (message.log_time - start_log) * 1e-9 / self.rate
                delay = target - time.monotonic()
                if delay > 0:
                    time.sleep(delay)  # pacing to the recorded timeline
                if last_clock is None or message.log_time > last_clock:
                    self._publish_clock(message.log_time)
                    last_clock = message.log_time
                publisher.publish(message.data)
                self.published += 1

    def wait_for_acks(self, timeout=5.0) -> None:
        for pub in [*self.publishers.values(), self.clock_pub]:
            if pub.qos_profile.reliability == QoSReliabilityPolicy.RELIABLE:
                pub.wait_for_all_acked(Duration(seconds=timeout))


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    cli = rclpy.utilities.remove_ros_args(['replay', *argv])[1:]
    parser = argparse.ArgumentParser(prog='replay', description='Play a Robbit bag back.')
    parser.add_argument('bag', metavar='BAG')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor')
    parser.add_argument('--topics', nargs='+', help='only these topics (absolute or relative)')
    parser.add_argument('--loop', action='store_true', help='start again at the end')
    parser.add_argument(
        '--wait-for',
        nargs='+',
        default=[],
        metavar='TOPIC',
        help='start once each of these topics has a subscriber',
    )
    parser.add_argument(
        '--view', action='store_true', help='serve the Foxglove view of the replay (docs/view.md)'
    )
    parser.add_argument('--view-port', type=int, default=8765, metavar='PORT')
    args = parser.parse_args(cli)
    if not args.rate > 0:
        parser.error('--rate must be > 0')
    if not 0 <= args.view_port <= 65535:
        parser.error('--view-port must be in 0..65535')
    try:
        check_bag(args.bag)
    except BagError as error:
        print(f'replay: {error}', file=sys.stderr)
        return 1
    rclpy.init(args=['replay', *argv])
    node = rclpy.create_node('replay')
    status = 0
    view = None
    try:
        player = Player(node, args.bag, args.topics, args.rate)
        wait_for = list(args.wait_for)
        if args.view:
            view = start_view(args.bag, args.view_port, node.get_namespace())
            wait_for.append('sim/state')
        if wait_for and not player.wait_for_subscribers(wait_for):
            node.get_logger().warning(f'no subscriber on {wait_for}; playing anyway')
        while True:
            player.play_once()
            if not args.loop:
                break
        player.wait_for_acks()
        node.get_logger().info(f'replayed {player.published} messages from {args.bag}')
    except BagError as error:
        print(f'replay: {error}', file=sys.stderr)
        status = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if view is not None:
            view.send_signal(signal.SIGINT)
            try:
                view.wait(10)
            except subprocess.TimeoutExpired:
                view.kill()
                view.wait(5)
        node.destroy_node()
        rclpy.try_shutdown()
    return status


def start_view(bag, port: int, namespace: str = '/'):
    """The view process for a replay, drawing the disc of the bag's run parameters."""
    from ament_index_python.packages import get_package_prefix

    from robbit_analysis.scene import Geometry
    from robbit_bag.reader import read_bag

    geometry = Geometry.from_run_parameters(read_bag(bag, topics=[]).parameters)
    executable = os.path.join(
        get_package_prefix('robbit_analysis'), 'lib', 'robbit_analysis', 'view'
    )
    # The replayed topics keep their recorded names (/robbit/...): the view lives there too.
    ns = '/robbit' if namespace in ('', '/') else namespace
    cmd = [
        executable,
        '--ros-args', '-r', f'__ns:={ns}',
        '-p', f'port:={int(port)}',
        '-p', f'radius:={geometry.radius}',
        '-p', f'eccentricity:={geometry.eccentricity}',
    ]  # fmt: skip
    return subprocess.Popen(cmd, start_new_session=True)


if __name__ == '__main__':
    sys.exit(main())
