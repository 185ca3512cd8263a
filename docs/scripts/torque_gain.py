"""Which torque gain are the paper's experiment figures consistent with? (docs/identification.md)

The paper gives no recording, only figures: the Fig 11 control (T = 0.16 N*m, dzeta_lim =
0.059 N*m*s) walks with a control cycle T_C of about 0.3 s (Fig 10). The gain from the commanded
torque to the flywheel torque is the one parameter the two readings of docs/fidelity.md differ
in (2.4: the commanded torque is the motor's, geared up 2.4x; 1: it is the flywheel's), so this
script treats it as robbit-identify does, as a continuous factor (the sim's
epos2.torque_constant scaled), runs the Fig 11 control under each gain in the in-process closed
loop (robbit_analysis.identify.closed_loop: the stack's controller classes and the sim's
hardware, lockstep; the controller keeps assuming the default gain, as the paper's did), and
reads T_C over the last 10 s of 20 s. The gains whose T_C lies in the band read from the
paper are the ones its figures allow.

    source ros2_ws/activate.sh; python docs/scripts/torque_gain.py [--band 0.28 0.32]
"""

from __future__ import annotations

import argparse

import numpy as np

from robbit_analysis.identify import closed_loop
from robbit_common import robot

GAINS = (1.0, 1.2, 1.4, 1.6, 1.8, 2.0, 2.2, 2.4, 2.6, 2.8, 3.0)
DEFAULT_GAIN = robot.GEAR_RATIO  # the motor-side reading: the sim's default torque constant


def cycle_time(gain: float, duration: float = 20.0) -> tuple[float, int]:
    """(median brake-to-brake time over the last 10 s [s], brakes) under ``gain``."""
    kt = robot.TORQUE_CONSTANT * gain / DEFAULT_GAIN
    run = closed_loop.run(None, duration, sim={'epos2.torque_constant': kt})
    t = run.arrays['event'][:, 0] * 1e-9
    late = t[t > duration - 10.0]
    if len(late) < 3:
        return float('nan'), len(t)
    return float(np.median(np.diff(late))), len(t)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--band', type=float, nargs=2, default=(0.28, 0.32), metavar=('LO', 'HI'))
    args = parser.parse_args()
    lo, hi = args.band[0] - 1e-9, args.band[1] + 1e-9  # T_C is on the 1 ms grid
    rows = []
    print(f'{"gain":>5s} {"T_C [s]":>8s} {"brakes":>7s}')
    for gain in GAINS:
        tc, brakes = cycle_time(gain)
        rows.append((gain, tc))
        mark = '  <- in the band' if lo <= tc <= hi else ''
        print(f'{gain:5.1f} {tc:8.3f} {brakes:7d}{mark}')
    inside = [g for g, tc in rows if lo <= tc <= hi]
    if inside:
        print(f'T_C in {list(args.band)} s for gains {min(inside):.1f}-{max(inside):.1f}')
    else:
        print(f'no gain of {GAINS} gives T_C in {list(args.band)} s')


if __name__ == '__main__':
    main()
