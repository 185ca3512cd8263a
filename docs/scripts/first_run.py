"""The first run of the issue-3 acceptance: from rest, T = 0.16 N*m, dzeta_lim = 0.059 N*m*s.

ROS-free: robbit_sim's Simulator driven by robbit_control's MsiCycle at every physics step
(ideal sensing), the same loop as the parameter sweep. Prints the first brake time, the
distance after 20 s and the gait of the last strides, and plots x, y, phi over time to
docs/img/first_run_xyphi.png.   Run: python docs/scripts/first_run.py
"""

import pathlib
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt
import numpy as np

from robbit_analysis.metrics import classify_gait
from robbit_control.msi import MsiCycle, MsiParams
from robbit_sim.physics import RobotParams, Simulator

TORQUE, IMPULSE_LIMIT, DURATION = 0.16, 0.059, 20.0


OUT = pathlib.Path(__file__).resolve().parents[1] / 'img' / 'first_run_xyphi.png'


def main(out=OUT):
    params = RobotParams()
    sim = Simulator(params, 1)
    cycle = MsiCycle(
        MsiParams(TORQUE, IMPULSE_LIMIT, hold_time=0.1, release_delay=0.05,
                  impulse_gain=params.impulse_gain), 1)  # fmt: skip
    steps = round(DURATION / params.dt)
    trace = np.empty((steps, 4))
    brakes = []
    for k in range(steps):
        result = cycle.update(sim.t, sim.u[:, 3])
        if result.triggered[0]:
            brakes.append(sim.t)
        sim.step(result.torque, result.brake)
        q = sim.q[0]
        trace[k] = sim.t, q[0], q[1], q[2]
    brakes = np.array(brakes)
    strides = np.diff(brakes[brakes >= DURATION - 10.0])
    print(f'first brake at {brakes[0]:.3f} s; {len(brakes)} brakes in {DURATION:g} s')
    print(f'distance after {DURATION:g} s: {trace[-1, 1]:.3f} m')
    print(
        f'last 10 s: period {strides.mean():.4f} s (stride spread '
        f'{np.ptp(strides) / strides.mean() * 100:.2f} %), gait {classify_gait(strides)}'
    )
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 6))
    for ax, column, label in zip(axes, (1, 2, 3), ('x [m]', 'y [m]', 'φ [rad]')):
        ax.plot(trace[:, 0], trace[:, column], lw=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for t in brakes:
        axes[2].axvline(t, color='tab:red', lw=0.3, alpha=0.5)
    axes[-1].set_xlabel('sim time [s]  (red: brake events)')
    fig.suptitle(f'From rest, T = {TORQUE} N·m, dζ_lim = {IMPULSE_LIMIT} N·m·s (ideal sensing)')
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    print(f'plot: {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
