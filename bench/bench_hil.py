"""Benchmark: the full stack over the serial links (EPOS2 + Arduino emulators) vs over topics.

Runs `stack --hardware sim` (drivers <-> sim over hw/* topics) and `stack --hardware emulated`
(motor_driver `transport: epos2`, brake_trigger `servo_link: serial`, against the emulators on
ptys) for --duration s of sim time each, --repeat times, and reads every bag:

- hops, distance (the stack's summary);
- event overshoot: BrakeEvent.impulse (the dzeta the trigger saw on its encoder sample)
  above impulse_limit, relative;
- lock overshoot: the actual lock, I_S*I_R/(I_S+I_R) * sim/state.flywheel_velocity on the
  last 1 ms sample before each brake_locked rising edge, above impulse_limit; and the delay
  from the brake event's stamp to that lock (sim time);
- encoder rate (samples per sim second) and motor/state.cycle_rate (the transport's
  achieved cycles/s inside the running driver; for topic, the hw/motor/feedback rate).

    source ros2_ws/activate.sh; export ROS_DOMAIN_ID=<yours>
    python bench/bench_hil.py [--duration 10] [--repeat 2] [--out /tmp/bench_hil]
"""

from __future__ import annotations

import argparse
import itertools
import os
import pathlib
import statistics
import sys

from stack_runs import LOCK_GAIN as GAIN
from stack_runs import stack_row, write_rows
import yaml


def config_limit() -> float:
    from ament_index_python.packages import get_package_share_directory

    path = pathlib.Path(get_package_share_directory('robbit_bringup'), 'config', 'robbit.yaml')
    return float(
        yaml.safe_load(path.read_text())['/robbit/brake_trigger']['ros__parameters'][
            'impulse_limit'
        ]
    )


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def analyse_bag(bag: pathlib.Path, limit: float, gain: float = GAIN) -> dict:
    """Overshoot, lock timing and rates from one run's bag."""
    from rosbags.highlevel import AnyReader

    events, locks, encoder_stamps, cycle_rates = [], [], [], []
    prev = None
    with AnyReader([bag]) as reader:
        wanted = {
            '/robbit/brake/events',
            '/robbit/sim/state',
            '/robbit/encoder',
            '/robbit/motor/state',
        }
        connections = [c for c in reader.connections if c.topic in wanted]
        for conn, _, raw in reader.messages(connections):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == '/robbit/brake/events':
                events.append((_seconds(msg.header.stamp), msg.impulse))
            elif conn.topic == '/robbit/sim/state':
                if prev is not None and msg.brake_locked and not prev.brake_locked:
                    locks.append((_seconds(msg.header.stamp), prev.flywheel_velocity))
                prev = msg
            elif conn.topic == '/robbit/encoder':
                if _seconds(msg.header.stamp) > 0.0:  # not the cycles before the sim started
                    encoder_stamps.append(_seconds(msg.header.stamp))
            elif msg.cycle_rate > 0:
                cycle_rates.append(msg.cycle_rate)
    events.sort()
    locks.sort()
    event_over = [(impulse - limit) / limit for _, impulse in events]
    lock_over = [(gain * abs(w) - limit) / limit for _, w in locks]
    delays = []
    for t_event, _ in events:  # the first lock after each event
        later = [t for t, _ in locks if t >= t_event]
        if later and later[0] - t_event < 0.5:
            delays.append(later[0] - t_event)
    encoder_stamps.sort()
    span = (encoder_stamps[-1] - encoder_stamps[0]) if len(encoder_stamps) > 1 else 0.0
    gaps = sorted(b - a for a, b in itertools.pairwise(encoder_stamps))

    def stats(values):
        if not values:
            return {'mean': None, 'max': None, 'n': 0}
        return {'mean': statistics.fmean(values), 'max': max(values), 'n': len(values)}

    return {
        'event_overshoot': stats(event_over),
        'lock_overshoot': stats(lock_over),
        'lock_delay': stats(delays),
        'encoder_rate': (len(encoder_stamps) - 1) / span if span > 0 else 0.0,
        'encoder_gap_p99': gaps[int(0.99 * (len(gaps) - 1))] if gaps else 0.0,
        'encoder_gap_max': gaps[-1] if gaps else 0.0,
        'cycle_rate_median': statistics.median(cycle_rates) if cycle_rates else 0.0,
    }


def fmt(d: dict, scale: float = 100.0, unit: str = '%') -> str:
    if d['n'] == 0:
        return 'n/a'
    return f'{d["mean"] * scale:5.2f}{unit} (max {d["max"] * scale:5.2f}{unit}, n {d["n"]})'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--repeat', type=int, default=2)
    parser.add_argument('--out', type=pathlib.Path, default=pathlib.Path('/tmp/bench_hil'))
    args = parser.parse_args()
    if 'ROS_DOMAIN_ID' not in os.environ:
        sys.exit('export a ROS_DOMAIN_ID of your own first (others run on this host)')
    args.out.mkdir(parents=True, exist_ok=True)
    limit = config_limit()
    print(f'impulse_limit {limit:g} N*m*s, gain {GAIN:g} kg*m^2, load {os.getloadavg()[0]:.1f}')
    rows = []
    for i in range(args.repeat):
        for hardware in ('sim', 'emulated'):
            name = f'{hardware}{i}'
            result = stack_row(
                args.out,
                name,
                args.duration,
                ['--hardware', hardware],
                args.duration * 10 + 120,
                lambda bag: analyse_bag(bag, limit),
                hardware=hardware,
            )
            rows.append(result)
            link = 'topic ' if hardware == 'sim' else 'serial'
            print(
                f'{link} run {i}: {result["hops"]:3d} hops, {result["distance"]:.3f} m in '
                f'{result["sim_time"]:.1f} s (RTF {result["rtf"]:.2f}); event overshoot '
                f'{fmt(result["event_overshoot"])}; lock overshoot '
                f'{fmt(result["lock_overshoot"])}; event->lock '
                f'{fmt(result["lock_delay"], 1e3, " ms")}; encoder '
                f'{result["encoder_rate"]:.0f}/s (gap p99 '
                f'{result["encoder_gap_p99"] * 1e3:.0f} ms, max '
                f'{result["encoder_gap_max"] * 1e3:.0f} ms), cycle_rate '
                f'{result["cycle_rate_median"]:.0f}/s',
                flush=True,
            )
    write_rows(args.out, 'bench_hil', rows)


if __name__ == '__main__':
    main()
