"""``replay BAG [--rate R] [--topics T ...] [--loop] [--start-offset S] [--playback-duration S]
[--delay S] [--remap OLD:=NEW ...] [--clock [HZ]] [--start-paused] [--wait-for T ...] [--view]``:
play a bag (an ``.mcap`` file or a bag directory), as ``ros2 bag play`` does.

Controls, as rosbag2's player (docs/analysis.md, "rosbag2 and robbit"): services on the node
(``/replay/...``) ``~/pause``, ``~/resume``, ``~/toggle_paused``, ``~/is_paused``,
``~/play_next`` (std_srvs/Trigger; is_paused answers in ``success``), ``~/set_rate``
(robbit_msgs/SetRate) and ``~/seek`` (robbit_msgs/Seek, a bag log time); and on a terminal the
keys space (pause/resume), right arrow (the next message while paused), up/down arrow (rate
x1.1, /1.1).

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
import math
import os
import signal
import subprocess
import sys
import threading
import time

os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

from mcap.reader import make_reader
import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)

from robbit_analysis.playback import BagStream, PlaybackClock
from robbit_bag.bag import files_of
from robbit_bag.reader import DAMAGE_ERRORS, BagError, check_mcap, has_footer
from robbit_bag.writer import adapt_qos_to_offers, parse_qos_profiles
from robbit_common.diagnostics import NodeDiagnostics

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
    """BagError saying what it is unless ``path`` is a finished, readable bag (a file or a bag
    directory of files)."""
    for f in files_of(path):
        check_mcap(f)  # missing, empty, text, other bytes
        if not has_footer(f):
            raise BagError(
                f'{f}: truncated (no MCAP footer: the recorder was killed); rewrite it first '
                f'with robbit-bag recover {path}'
            )
        try:
            with open(f, 'rb') as handle:
                summary = make_reader(handle).get_summary()
        except Exception as error:  # mcap raises McapError, struct.error, ... on damaged bytes
            raise BagError(f'{f}: unreadable MCAP ({type(error).__name__}: {error})') from None
        if summary is None:
            raise BagError(f'{f}: no summary section (not written by a finished recorder)')


def _named(topic: str, names) -> bool:
    return any(topic == t or topic.endswith('/' + t.lstrip('/')) for t in names)


class Player:
    """Publishers for a bag's topics and the paced playback loop, with rosbag2's controls.

    The loop runs in the caller's thread; the controls (services, keyboard) come from other
    threads and take ``self.lock``; every change wakes the loop at once (a condition)."""

    def __init__(
        self,
        node,
        path,
        topics=None,
        rate=1.0,
        *,
        start_offset: float = 0.0,
        playback_duration: float | None = None,
        start_paused: bool = False,
        clock_rate: float = 0.0,
    ):
        from rosgraph_msgs.msg import Clock

        check_bag(path)
        self.node, self.path = node, path
        self.Clock = Clock
        self.stream = BagStream(
            path, lambda c: c.topic != CLOCK_TOPIC and (not topics or _named(c.topic, topics))
        )
        self.publishers = {}
        for channel, schema in self.stream.channels.values():
            if channel.topic in self.publishers or not self.stream.keep(channel):
                continue
            self.publishers[channel.topic] = node.create_publisher(
                _message_class(schema.name), channel.topic, recorded_qos(channel.metadata)
            )
        self.clock_pub = node.create_publisher(
            Clock, CLOCK_TOPIC, QoSProfile(depth=100, reliability=QoSReliabilityPolicy.RELIABLE)
        )
        self.begin_ns = self.stream.start_ns + round(start_offset * 1e9)
        self.until_ns = (
            None if playback_duration is None else self.begin_ns + round(playback_duration * 1e9)
        )
        self.clock = PlaybackClock(self.begin_ns, rate, paused=start_paused)
        self.clock_rate = float(clock_rate)  # 0: /clock at each message's log time
        self.lock = threading.Condition()
        self._seek_to: int | None = None
        self._play_next = 0  # messages to play by hand while paused
        self._played_next: list[threading.Event] = []
        self._last_clock = None
        self.published = 0
        self.started = False
        self.done = False

    # -- controls (any thread) ----------------------------------------------------------------

    def pause(self) -> None:
        with self.lock:
            self.clock.pause()
            self.lock.notify_all()

    def resume(self) -> None:
        with self.lock:
            self.clock.resume()
            self.lock.notify_all()

    def toggle_paused(self) -> None:
        with self.lock:
            self.clock.resume() if self.clock.paused else self.clock.pause()
            self.lock.notify_all()

    def set_rate(self, rate: float) -> bool:
        with self.lock:
            ok = self.clock.set_rate(rate)
            self.lock.notify_all()
            return ok

    def seek(self, bag_ns: int) -> bool:
        """Go on from ``bag_ns`` (log time); False outside the bag."""
        if not self.stream.start_ns <= bag_ns <= self.stream.end_ns:
            return False
        with self.lock:
            self._seek_to = int(bag_ns)
            self.clock.jump(bag_ns)
            self.lock.notify_all()
        return True

    def play_next(self, timeout: float = 5.0) -> bool:
        """While paused: publish the next message now; False when playing or at the end."""
        with self.lock:
            if not self.clock.paused or self.done:
                return False
            played = threading.Event()
            self._played_next.append(played)
            self._play_next += 1
            self.lock.notify_all()
        return played.wait(timeout)

    # -- the loop -------------------------------------------------------------------------------

    def wait_for_subscribers(self, topics, timeout=60.0) -> bool:
        wanted = [pub for pub in self.publishers.values() if _named(pub.topic_name, topics)]
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(pub.get_subscription_count() > 0 for pub in wanted):
                return True
            time.sleep(0.02)
        return False

    def publish_clock(self, t_ns: int, repeat: bool = False) -> None:
        """/clock at ``t_ns``; never back (not even on a seek backwards), and the same time
        again only when ``repeat`` (--clock HZ while paused)."""
        last = self._last_clock
        if last is not None and (t_ns < last or (t_ns == last and not repeat)):
            return
        self._last_clock = t_ns
        msg = self.Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        self.clock_pub.publish(msg)

    def play_once(self) -> None:
        """One pass through the chosen window; BagError if its data turn out damaged."""
        try:
            with self.lock:
                self.clock.jump(self.begin_ns)
                self.started = True
            self._play_once()
        except DAMAGE_ERRORS as error:
            raise BagError(
                f'{self.path}: damaged data after {self.published} messages '
                f'({type(error).__name__}: {error}); rewrite it with robbit-bag recover'
            ) from None

    def _play_once(self) -> None:
        position = self.begin_ns
        while position is not None:
            target = None
            for log_time, channel, message in self.stream.messages(position, self.until_ns):
                how, target = self._wait_until(log_time)
                if how == 'seek':
                    break  # start again from there
                if self.clock_rate <= 0:
                    self.publish_clock(log_time)
                self.publishers[channel.topic].publish(message.data)
                self.published += 1
                if how == 'by hand':
                    with self.lock:
                        self.clock.jump(log_time)
                        self._played_next.pop(0).set()
                target = None
            position = target

    def _wait_until(self, log_time: int) -> tuple[str, int | None]:
        """Wait until the message at ``log_time`` is due: ('due', None); ('by hand', None) for
        a play_next; ('seek', time) when a seek came first."""
        with self.lock:
            while True:
                if not self.node.context.ok():  # SIGINT/SIGTERM: rclpy shut the context down
                    raise ExternalShutdownException()
                if self._seek_to is not None:
                    target, self._seek_to = self._seek_to, None
                    return 'seek', target
                if self._play_next and self.clock.paused:
                    self._play_next -= 1
                    return 'by hand', None
                wait = self.clock.wait_for(log_time)
                if wait <= 0:
                    return 'due', None
                # pacing to the timeline; a control wakes it at once
                self.lock.wait(min(wait, 0.5))

    def clock_loop(self, stop: threading.Event) -> None:
        """--clock HZ: /clock from the playback clock at that rate (also while paused)."""
        period = 1.0 / self.clock_rate
        next_tick = time.monotonic()
        while not stop.is_set():
            with self.lock:  # the start time until the playback starts (--wait-for, --delay)
                now = self.clock.bag_now() if self.started else self.begin_ns
            self.publish_clock(now, repeat=True)
            next_tick = max(next_tick + period, time.monotonic())  # late: no burst after it
            stop.wait(max(0.0, next_tick - time.monotonic()))

    def report_values(self) -> dict:
        """The player's /diagnostics values: where it is, how fast, what it published."""
        with self.lock:
            now = self.clock.bag_now() if self.started else self.begin_ns
            values = {
                'bag': str(self.path),
                'bag time [s]': round(now * 1e-9, 6),
                'rate': self.clock.rate,
                'paused': 'yes' if self.clock.paused else 'no',
                'published': self.published,
            }
        return values

    def finish(self) -> None:
        with self.lock:
            self.done = True
            for waiting in self._played_next:
                waiting.set()

    def wait_for_acks(self, timeout=5.0) -> None:
        for pub in [*self.publishers.values(), self.clock_pub]:
            if pub.qos_profile.reliability == QoSReliabilityPolicy.RELIABLE:
                pub.wait_for_all_acked(Duration(seconds=timeout))


def add_services(node, player: Player) -> None:
    """rosbag2's player services, on the replay node (~/pause, ~/seek, ...)."""
    from std_srvs.srv import Trigger

    from robbit_msgs.srv import Seek, SetRate

    def trigger(action, text):
        def callback(request, response):
            response.success = bool(action())
            response.message = text()
            return response

        return callback

    def state():
        return (
            f'{"paused" if player.clock.paused else "playing"} at bag time '
            f'{player.clock.bag_now() * 1e-9:.6f} s, rate {player.clock.rate:g}'
        )

    def act(method):
        def run():
            method()
            return True

        return run

    for name, action in (
        ('~/pause', act(player.pause)),
        ('~/resume', act(player.resume)),
        ('~/toggle_paused', act(player.toggle_paused)),
        ('~/is_paused', lambda: player.clock.paused),  # success = rosbag2's IsPaused.paused
        ('~/play_next', player.play_next),
    ):
        node.create_service(Trigger, name, trigger(action, state))

    def on_set_rate(request, response):
        response.success = player.set_rate(request.rate)
        return response

    def on_seek(request, response):
        response.success = player.seek(request.time.sec * 1_000_000_000 + request.time.nanosec)
        return response

    node.create_service(SetRate, '~/set_rate', on_set_rate)
    node.create_service(Seek, '~/seek', on_seek)


def keyboard_loop(player: Player, stop: threading.Event, stream=None) -> None:
    """ros2 bag play's keys on a terminal: space pause/resume, right arrow play the next
    message, up/down arrow rate x1.1 / /1.1. The terminal is back to normal at the end."""
    import select
    import termios
    import tty

    stream = stream or sys.stdin
    fd = stream.fileno()
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        pending = b''
        while not stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if not ready:
                continue
            data = os.read(fd, 16)
            if not data:
                return
            pending += data
            while pending:
                if pending.startswith(b' '):
                    player.toggle_paused()
                    pending = pending[1:]
                elif pending.startswith(b'\x1b[C'):
                    threading.Thread(target=player.play_next, daemon=True).start()
                    pending = pending[3:]
                elif pending.startswith(b'\x1b[A'):
                    player.set_rate(player.clock.rate * 1.1)
                    pending = pending[3:]
                elif pending.startswith(b'\x1b[B'):
                    player.set_rate(player.clock.rate / 1.1)
                    pending = pending[3:]
                elif pending.startswith(b'\x1b') and len(pending) < 3:
                    break  # the rest of an arrow key is still coming
                else:
                    pending = pending[1:]
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


KEYS_HELP = 'keys: space pause/resume, right arrow next message, up/down rate x1.1'


def _non_negative(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f'{text}: must be a number of seconds >= 0')
    return value


def take_remaps(argv: list[str]) -> tuple[list[str], list[str]]:
    """(argv without the values of --remap/-m, those OLD:=NEW rules): rcl would take a bare
    ``a:=b`` argument for a remap rule of its own (deprecated syntax) and remove_ros_args drop
    it before argparse sees it."""
    rest, rules, taking = [], [], False
    for arg in argv:
        if arg == '--ros-args':
            taking = False
        if arg in ('--remap', '-m'):
            taking = True
            rest.append(arg)
            continue
        if taking and ':=' in arg and not arg.startswith('-'):
            rules.append(arg)
            continue
        taking = False
        rest.append(arg)
    return rest, rules


def main(argv=None) -> int:
    argv, remap_rules = take_remaps(list(sys.argv[1:] if argv is None else argv))
    cli = rclpy.utilities.remove_ros_args(['replay', *argv])[1:]
    cli = [a for a in cli if a not in ('--remap', '-m')]
    parser = argparse.ArgumentParser(
        prog='replay',
        description='Play a Robbit bag (an .mcap file or a bag directory) back, with the '
        'options, services and keys of ros2 bag play. ' + KEYS_HELP + '.',
    )
    parser.add_argument('bag', metavar='BAG')
    parser.add_argument('-r', '--rate', type=float, default=1.0, help='playback speed factor')
    parser.add_argument('--topics', nargs='+', help='only these topics (absolute or relative)')
    parser.add_argument('-l', '--loop', action='store_true', help='start again at the end')
    parser.add_argument(
        '--start-offset', type=_non_negative, default=0.0, metavar='S',
        help="start this many s after the bag's first message",
    )  # fmt: skip
    parser.add_argument(
        '--playback-duration', type=float, default=-1.0, metavar='S',
        help='play this many s of the bag from the start offset (negative: to the end)',
    )  # fmt: skip
    parser.add_argument(
        '-d', '--delay', type=_non_negative, default=0.0, metavar='S',
        help='wait this many s of wall time before playing (each loop)',
    )  # fmt: skip
    parser.add_argument(
        '-m', '--remap', nargs='*', default=[], metavar='OLD:=NEW',
        help='publish topic OLD as NEW (full names, as ros2 bag play --remap)',
    )  # fmt: skip
    parser.add_argument(
        '--clock', type=float, nargs='?', const=40.0, default=0.0, metavar='HZ',
        help='publish /clock at HZ from the playback time (default 40); without it, /clock '
        "follows each message's log time",
    )  # fmt: skip
    parser.add_argument(
        '-p', '--start-paused', action='store_true', help='start paused (~/resume, space)'
    )
    parser.add_argument(
        '--disable-keyboard-controls', action='store_true', help='ignore the terminal keys'
    )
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
    args.remap = remap_rules
    if not (math.isfinite(args.rate) and args.rate > 0):
        parser.error('--rate must be > 0')
    if not (math.isfinite(args.clock) and args.clock >= 0):
        parser.error('--clock must be a rate in Hz > 0')
    if not 0 <= args.view_port <= 65535:
        parser.error('--view-port must be in 0..65535')
    for rule in args.remap:
        old, sep, new = rule.partition(':=')
        if not (sep and old and new):
            parser.error(f'--remap {rule!r}: expected OLD:=NEW')
    try:
        check_bag(args.bag)
    except BagError as error:
        print(f'replay: {error}', file=sys.stderr)
        return 1
    remaps = [item for rule in args.remap for item in ('-r', rule)]
    rclpy.init(args=['replay', *argv, *(['--ros-args', *remaps] if remaps else [])])
    node = rclpy.create_node('replay')
    status = 0
    view = None
    stop = threading.Event()
    threads = []
    executor = None
    try:
        duration = args.playback_duration if args.playback_duration >= 0 else None
        player = Player(
            node,
            args.bag,
            args.topics,
            args.rate,
            start_offset=args.start_offset,
            playback_duration=duration,
            start_paused=args.start_paused,
            clock_rate=args.clock,
        )
        add_services(node, player)
        report = NodeDiagnostics(node)  # its state on /diagnostics, as every node's
        report.add_values(player.report_values)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        threads.append(threading.Thread(target=executor.spin, daemon=True))
        if args.clock > 0:
            threads.append(threading.Thread(target=player.clock_loop, args=(stop,), daemon=True))
        if sys.stdin.isatty() and not args.disable_keyboard_controls:
            print(f'replay: {KEYS_HELP}', flush=True)
            threads.append(
                threading.Thread(target=keyboard_loop, args=(player, stop), daemon=True)
            )
        for thread in threads:
            thread.start()
        wait_for = list(args.wait_for)
        if args.view:
            view = start_view(args.bag, args.view_port, node.get_namespace())
            wait_for.append('sim/state')
        if wait_for and not player.wait_for_subscribers(wait_for):
            node.get_logger().warning(f'no subscriber on {wait_for}; playing anyway')
        while True:
            if args.delay:
                time.sleep(args.delay)  # --delay: the user's wait before playing
            player.play_once()
            if not args.loop:
                break
        player.finish()
        player.wait_for_acks()
        node.get_logger().info(f'replayed {player.published} messages from {args.bag}')
    except BagError as error:
        print(f'replay: {error}', file=sys.stderr)
        status = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop.set()
        if executor is not None:
            executor.shutdown(timeout_sec=2.0)  # the services' thread ends before the node
        for thread in threads:
            thread.join(2.0)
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
    from robbit_bag.bag import read_bag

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
