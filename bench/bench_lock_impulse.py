"""Benchmark: the impulse delivered at the brake lock against dzeta_lim, plain vs compensated.

Runs `robbit-stack` (the demo control of robbit.yaml) per pacing (lockstep, realtime) and per
brake_trigger `trigger` (plain: the paper's trigger; compensated: the default, the lock
predicted from the servo model and the ramp of omega_rel) and reads each bag with the
project's reader:

- lock impulse (sim truth): I_S*I_R/(I_S+I_R) * sim/state.flywheel_velocity on the last state
  before each brake_locked rising edge (sim/state at 1 kHz for these runs, so the state is at
  most one period before the lock), relative error against impulse_limit; the first two
  hops are left out (the compensated trigger learns the servo's frame phase on the first);
- the trigger's own figure (BrakeEvent.impulse: plain the estimate at the trigger,
  compensated the impulse it predicts at the lock) and the delay brake command -> lock.

    source ros2_ws/activate.sh; export ROS_DOMAIN_ID=<yours>
    python bench/bench_lock_impulse.py [--duration 20] [--pacing lockstep realtime]
        [--trigger plain compensated] [-p NODE:NAME:=VALUE ...]

`--emulate DELAY...` runs no ROS: robbit_sim's SimulatedHardware (physics, EPOS2 and servo
models as the sim node builds them) and the trigger's cycle in one loop, with the lockstep
contract's command delay of DELAY periods, for both torque readings (a few seconds).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import sys

import numpy as np
from stack_runs import LOCK_GAIN, stack_row, write_rows

from robbit_common.robot import GEAR_RATIO, TORQUE_CONSTANT

SKIP_HOPS = 2


def lock_impulses(bag: pathlib.Path, gain: float) -> dict:
    """Lock times [s], impulses at the lock [N*m*s], brake command stamps [s] from a bag."""
    from robbit_bag.reader import read_bag

    run = read_bag(bag, topics=['/robbit/sim/state', '/robbit/brake/command'])
    state = run.topic('sim/state')
    locked = state.field('brake_locked', bool)
    omega = state.field('flywheel_velocity')
    rising = np.flatnonzero(locked[1:] & ~locked[:-1]) + 1
    command = run.topic('brake/command')
    engage = command.field('engage', bool) if command is not None else np.zeros(0, bool)
    stamps = command.t if command is not None else np.zeros(0)
    commands = stamps[engage & ~np.concatenate(([False], engage[:-1]))]
    return {
        't': state.t[rising],
        'impulse': gain * np.abs(omega[rising - 1]),
        'commands': commands,
    }


def summarise(locks: dict, limit: float) -> dict:
    errors = (locks['impulse'][SKIP_HOPS:] - limit) / limit
    delays = []
    for t in locks['t'][SKIP_HOPS:]:
        before = locks['commands'][locks['commands'] <= t]
        if before.size:
            delays.append(t - before[-1])
    if errors.size == 0:
        return {'n': 0}
    return {
        'n': int(errors.size),
        'median': float(np.median(errors)),
        'min': float(errors.min()),
        'max': float(errors.max()),
        'max_abs': float(np.abs(errors).max()),
        'within_2': float(np.mean(np.abs(errors) <= 0.02)),
        'within_3': float(np.mean(np.abs(errors) <= 0.03)),
        'delay_median': statistics.median(delays) if delays else None,
        'delay_max': max(delays) if delays else None,
    }


def emulate(
    trigger, reference, delay, duration, limit, torque=0.16, gear=GEAR_RATIO, kt=TORQUE_CONSTANT
):
    """Lock impulse errors of a ROS-free lockstep loop: the controller answers sample k and
    its current and pulse apply at boundary k + delay, as sim_node's lockstep pacing."""
    import collections
    import math

    from robbit_control.lock_prediction import CompensationParams, make_cycle
    from robbit_control.msi import MsiParams, impulse_gain
    from robbit_sim.hardware import build_hardware
    from robbit_sim.sim_params import SIM_SPECS, defaults

    hw = build_hardware(defaults(SIM_SPECS))
    gain = impulse_gain(3e-3, 1.5e-3)
    flywheel = torque * (gear if reference == 'motor' else 1.0)
    cycle = make_cycle(
        trigger, MsiParams(flywheel, limit, impulse_gain=gain), CompensationParams()
    )
    pending = collections.deque()
    impulses, hops, was_locked, last_speed = [], 0, False, 0.0
    for k in range(round(duration / 1e-3)):
        _, rpm, _, _ = hw.feedback()
        out = cycle.update(k * 1e-3, rpm * 2.0 * math.pi / 60.0 / gear)
        hops += bool(out.triggered[0])
        pulse = 1600.0 if out.brake[0] else 1500.0
        pending.append((k + delay, float(out.torque[0]) / (gear * kt) * 1e3, pulse))
        while pending and pending[0][0] <= k:
            _, current_ma, pulse_us = pending.popleft()
            hw.command_current(current_ma)
            hw.command_pulse(pulse_us)
        state = hw.state()
        if state.brake_locked and not was_locked:
            impulses.append(gain * abs(last_speed))
        was_locked, last_speed = state.brake_locked, state.flywheel_velocity
        hw.advance()
    errors = (np.array(impulses[SKIP_HOPS:]) - limit) / limit
    return errors, hops


def stack_args(pacing, trigger, params) -> list[str]:
    args = ['--pacing', pacing, '-p', 'sim_node:state_publish_rate:=1000.0']
    if trigger != 'default':
        args += ['-p', f'brake_trigger:trigger:={trigger}']
    for p in params:
        args += ['-p', p]
    return args


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=20.0)
    parser.add_argument('--pacing', nargs='+', default=['lockstep', 'realtime'])
    parser.add_argument(
        '--trigger', nargs='+', default=['plain', 'compensated'], help="'default': no override"
    )
    parser.add_argument('-p', '--param', action='append', default=[], help='NODE:NAME:=VALUE')
    parser.add_argument('--limit', type=float, default=0.059, help='impulse_limit [N*m*s]')
    parser.add_argument('--gain', type=float, default=LOCK_GAIN, help='[kg*m^2]')
    parser.add_argument('--out', type=pathlib.Path, default=pathlib.Path('/tmp/bench_lock'))
    parser.add_argument('--emulate', type=int, nargs='+', metavar='DELAY', help='no ROS')
    args = parser.parse_args()
    if args.emulate:
        for delay in args.emulate:
            for reference in ('flywheel', 'motor'):
                for trigger in args.trigger:
                    e, hops = emulate(trigger, reference, delay, args.duration, args.limit)
                    print(
                        f'emulated lockstep, delay {delay}, {reference:8s} {trigger:12s} lock '
                        f'impulse error median {np.median(e):+.2%}, range {e.min():+.2%} .. '
                        f'{e.max():+.2%} (n {e.size}); {hops} hops',
                        flush=True,
                    )
        return
    if 'ROS_DOMAIN_ID' not in os.environ:
        sys.exit('export a ROS_DOMAIN_ID of your own first (others run on this host)')
    args.out.mkdir(parents=True, exist_ok=True)
    print(
        f'impulse_limit {args.limit:g} N*m*s, {args.duration:g} s per run, hops after the '
        f'first {SKIP_HOPS}, params {args.param or "robbit.yaml"}'
    )
    rows = []
    for pacing in args.pacing:
        for trigger in args.trigger:
            name = f'{pacing}_{trigger}'
            result = stack_row(
                args.out,
                name,
                args.duration,
                stack_args(pacing, trigger, args.param),
                args.duration * 20 + 120,
                lambda bag: summarise(lock_impulses(bag, args.gain), args.limit),
                pacing=pacing,
                trigger=trigger,
            )
            rows.append(result)
            if result['n'] == 0:
                print(f'{pacing:9s} {trigger:12s} no locks after hop {SKIP_HOPS}')
                continue
            print(
                f'{pacing:9s} {trigger:12s} lock impulse error median {result["median"]:+.2%}, '
                f'range {result["min"]:+.2%} .. {result["max"]:+.2%} (max |e| '
                f'{result["max_abs"]:.2%}; within 2 %: {result["within_2"]:.0%}, 3 %: '
                f'{result["within_3"]:.0%}; n {result["n"]}); command->lock median '
                f'{result["delay_median"] * 1e3:.0f} ms, max {result["delay_max"] * 1e3:.0f} ms; '
                f'{result["hops"]} hops, {result["distance"]:.2f} m, RTF {result["rtf"]:.2f}',
                flush=True,
            )
    write_rows(args.out, 'bench_lock_impulse', rows)


if __name__ == '__main__':
    main()
