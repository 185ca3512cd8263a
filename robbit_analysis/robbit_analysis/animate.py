"""``robbit-animate BAG --out FILE.gif|FILE.mp4 [--start S] [--end S] [--fps N] [--speed X]``.

An animated replay of a recorded run, drawn with matplotlib like the live view
(robbit_analysis.view; geometry from robbit_analysis.scene): the disc with its off-centred
mass (CoM, black dot) and a white body spoke, the flywheel with a dark spoke at its angle
relative to the body, the disc red while the brake is engaged (brake/command), the CoM trail
of the last seconds, the mocap pose as a dashed translucent green disc when recorded; below,
a strip of ω_rel and the applied torque over the window with a cursor at the frame's time.

Times are sim time [s] (the bag's header stamps; the sim starts at 0). The window is
[--start, --end] (default: the whole bag); a frame every --speed/--fps seconds of sim time, so
the file holds (end − start) / speed · fps frames shown at --fps. GIF through Pillow, MP4
through the ffmpeg of the imageio-ffmpeg wheel. A progress bar (tqdm) while it renders.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys

import numpy as np

from robbit_analysis import scene
from robbit_bag.bag import read_bag  # a file or a bag directory
from robbit_bag.reader import BagError
from robbit_sim.mocap_frames import poses_to_planar

TOPICS = ('sim/state', 'motor/state', 'mocap/pose', 'brake/command')
TRAIL = 2.0  # [s] of sim time
VIEW_HALF_WIDTH = 0.9  # [m] of ground either side of the disc


class AnimateError(Exception):
    """Bad input: one line, non-zero exit."""


def frame_times(start: float, end: float, fps: float, speed: float) -> np.ndarray:
    """Sim times [s] of the frames: one every speed/fps s, (end − start)/speed·fps of them."""
    count = round((end - start) / speed * fps)
    return start + np.arange(count) * (speed / fps)


def load(bag, start=None, end=None):
    """(arrays dict, geometry, (start, end)) of a bag's window [s of sim time]."""
    run = read_bag(bag, TOPICS)
    state = run.topic('sim/state')
    if state is None or len(state) < 2:
        raise AnimateError(f'{bag}: no sim/state to animate (the ground truth is needed)')
    t = state.t
    first, last = float(t[0]), float(t[-1])
    start = first if start is None else float(start)
    end = last if end is None else float(end)
    if not (math.isfinite(start) and math.isfinite(end)) or end <= start:
        raise AnimateError(f'empty window: --start {start:g} s, --end {end:g} s')
    if end < first or start > last:
        raise AnimateError(
            f'window [{start:g}, {end:g}] s is outside the bag ([{first:.3f}, {last:.3f}] s)'
        )
    start, end = max(start, first), min(end, last)
    data = {
        't': t,
        'x': state.field('x'),
        'y': state.field('y'),
        'phi': state.field('phi'),
        'flywheel_angle': state.field('flywheel_angle'),
        'omega': state.field('flywheel_velocity'),
        'braked': braked_at(t, state.field('brake_locked', bool), run.topic('brake/command')),
    }
    motor = run.topic('motor/state')
    if motor is not None and len(motor):
        data['torque_t'], data['torque'] = motor.t, motor.field('torque_applied')
    pose = run.topic('mocap/pose')
    if pose is not None and len(pose):
        mx, my, mphi = poses_to_planar(
            pose.field('pose.position.x'),
            pose.field('pose.position.z'),
            *(pose.field(f'pose.orientation.{axis}') for axis in 'xyzw'),
        )
        data.update(mocap_t=pose.t, mocap_x=mx, mocap_y=my, mocap_phi=mphi)
    return data, scene.Geometry.from_run_parameters(run.parameters), (start, end)


def braked_at(t, locked, commands) -> np.ndarray:
    """Per sample: the brake is engaged (the newest brake/command engages) or locked.

    The sim's brake_locked is true only at the instant the flywheel locks; the command
    holds for the whole engagement (hold_time), which is what the eye should see."""
    braked = np.asarray(locked, dtype=bool).copy()
    if commands is not None and len(commands):
        engage = commands.field('engage', bool)
        k = np.searchsorted(commands.t, t, side='right') - 1
        braked |= (k >= 0) & engage[np.clip(k, 0, None)]
    return braked


def _index(times: np.ndarray, t: float) -> int:
    """The newest sample at or before t."""
    return max(0, int(np.searchsorted(times, t, side='right')) - 1)


class Animation:
    """The figure and its artists; draw(t) updates them to sim time t."""

    def __init__(self, data, geometry: scene.Geometry, window, size=(6.4, 3.8)):
        import matplotlib

        matplotlib.use('Agg')
        from matplotlib.patches import Circle
        import matplotlib.pyplot as plt

        self.data, self.geometry = data, geometry
        t0, t1 = window
        self.fig = plt.figure(figsize=size)
        grid = self.fig.add_gridspec(2, 1, height_ratios=(1.9, 1.0), hspace=0.45)
        ax = self.ax = self.fig.add_subplot(grid[0])
        strip = self.strip = self.fig.add_subplot(grid[1])
        R = geometry.radius
        ax.set_aspect('equal')
        ax.set_ylim(-0.06, 2.0 * R + 0.16)
        ax.axhline(0.0, color='#8c8073', lw=2)
        ax.set_xlabel('x [m]')
        ax.tick_params(labelsize=7)
        ax.xaxis.label.set_size(8)
        self.ground = ax.fill_between([-1e3, 1e3], -1.0, 0.0, color='#d9d2c5', zorder=0)
        self.mocap = None
        if 'mocap_t' in data:
            self.mocap = Circle(
                (0, 0), R, fc=(0.2, 0.8, 0.3, 0.15), ec='#1f9a2e', ls='--', lw=1.2, zorder=9
            )
            ax.add_patch(self.mocap)
        self.disc = Circle((0, 0), R, fc='#4d73b3', ec='#23395d', lw=1.5, zorder=3)
        self.flywheel = Circle(
            (0, 0), geometry.flywheel_radius, fc='#d9d9cc', ec='#555555', lw=1, zorder=4
        )
        ax.add_patch(self.disc)
        ax.add_patch(self.flywheel)
        (self.body_spoke,) = ax.plot([], [], color='white', lw=2.5, zorder=5)
        (self.spoke,) = ax.plot([], [], color='#1a1a1a', lw=2.5, zorder=6)
        (self.com,) = ax.plot([], [], 'o', color='black', ms=7, zorder=7)
        (self.trail,) = ax.plot([], [], color='#f29a1a', lw=1.5, zorder=8)
        self.label = ax.text(
            0.01, 0.97, '', transform=ax.transAxes, va='top', fontsize=8, family='monospace'
        )

        t = data['t']
        sel = (t >= t0) & (t <= t1)
        strip.plot(t[sel], data['omega'][sel], color='black', lw=0.8)
        strip.set_ylabel('ω_rel [rad/s]', fontsize=8)
        strip.set_xlim(t0, t1)
        strip.tick_params(labelsize=7)
        strip.set_xlabel('sim time [s]', fontsize=8)
        strip.grid(alpha=0.3)
        if 'torque_t' in data:
            twin = strip.twinx()
            tt = data['torque_t']
            tsel = (tt >= t0) & (tt <= t1)
            twin.step(tt[tsel], data['torque'][tsel], where='post', color='tab:red', lw=0.8)
            twin.set_ylabel('torque [N·m]', color='tab:red', fontsize=8)
            twin.tick_params(labelsize=7, colors='tab:red')
        self.cursor = strip.axvline(t0, color='tab:blue', lw=1.2)
        ax.text(
            0.99,
            0.03,
            'red: brake engaged · orange: CoM trail' + (' · green: mocap' if self.mocap else ''),
            transform=ax.transAxes,
            ha='right',
            fontsize=6,
            color='#444444',
        )
        self.fig.subplots_adjust(left=0.1, right=0.88, top=0.97, bottom=0.11)

    def draw(self, t: float) -> None:
        d, g = self.data, self.geometry
        i = _index(d['t'], t)
        x, y, phi = d['x'][i], d['y'][i], d['phi'][i]
        cx, cy = scene.disc_centre(g, x, y, phi)
        self.disc.center = (cx, cy)
        self.flywheel.center = (cx, cy)
        self.disc.set_facecolor('#d9332a' if d['braked'][i] else '#4d73b3')
        (fx, fy), (tx, ty) = scene.flywheel_spoke(g, x, y, phi, d['flywheel_angle'][i])
        self.spoke.set_data([fx, tx], [fy, ty])
        mx, my = scene.body_marker(g, x, y, phi)
        self.body_spoke.set_data([cx, mx], [cy, my])
        self.com.set_data([x], [y])
        j0 = _index(d['t'], t - TRAIL)
        self.trail.set_data(d['x'][j0 : i + 1], d['y'][j0 : i + 1])
        if self.mocap is not None:
            k = _index(d['mocap_t'], t)
            if abs(d['mocap_t'][k] - t) < 0.1:
                mcx, mcy = scene.disc_centre(
                    g, d['mocap_x'][k], d['mocap_y'][k], d['mocap_phi'][k]
                )
                self.mocap.center = (mcx, mcy)
                self.mocap.set_visible(True)
            else:
                self.mocap.set_visible(False)  # a mocap dropout
        self.ax.set_xlim(cx - VIEW_HALF_WIDTH, cx + VIEW_HALF_WIDTH)
        self.cursor.set_xdata([t, t])
        brake = 'BRAKE' if d['braked'][i] else '     '
        self.label.set_text(
            f't = {t:6.2f} s  x = {x:5.2f} m  ω_rel = {d["omega"][i]:6.1f} rad/s  {brake}'
        )

    def close(self):
        import matplotlib.pyplot as plt

        plt.close(self.fig)


def writer_for(path: pathlib.Path, fps: float):
    import matplotlib as mpl
    from matplotlib import animation

    suffix = path.suffix.lower()
    if suffix == '.gif':
        return animation.PillowWriter(fps=fps)
    if suffix == '.mp4':
        import imageio_ffmpeg

        mpl.rcParams['animation.ffmpeg_path'] = imageio_ffmpeg.get_ffmpeg_exe()
        return animation.FFMpegWriter(
            fps=fps, codec='libx264', extra_args=['-pix_fmt', 'yuv420p', '-crf', '23']
        )
    raise AnimateError(f'{path}: the output must end in .gif or .mp4')


def render(
    bag, out, *, start=None, end=None, fps=20.0, speed=1.0, dpi=80, size=(6.4, 3.8), progress=True
) -> int:
    """Write the animation; returns the number of frames."""
    from tqdm import tqdm

    out = pathlib.Path(out)
    writer = writer_for(out, fps)
    data, geometry, window = load(bag, start, end)
    times = frame_times(*window, fps, speed)
    if len(times) == 0:
        raise AnimateError(f'window {window[1] - window[0]:.3f} s gives no frame at {fps:g} fps')
    out.parent.mkdir(parents=True, exist_ok=True)
    animation = Animation(data, geometry, window, size)
    try:
        with writer.saving(animation.fig, str(out), dpi):
            for t in tqdm(
                times, desc=f'animate {out.name}', unit='frame', disable=not progress, leave=False
            ):
                animation.draw(float(t))
                writer.grab_frame()
    finally:
        animation.close()
    return len(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='robbit-animate', description='Animated replay of a Robbit bag (GIF or MP4).'
    )
    parser.add_argument('bag', metavar='BAG')
    parser.add_argument('--out', required=True, type=pathlib.Path, help='FILE.gif or FILE.mp4')
    parser.add_argument('--start', type=float, help='window start [s of sim time]')
    parser.add_argument('--end', type=float, help='window end [s of sim time]')
    parser.add_argument('--fps', type=float, default=20.0, help='frames per second of the file')
    parser.add_argument('--speed', type=float, default=1.0, help='sim seconds per file second')
    parser.add_argument('--dpi', type=int, default=80, help='pixels per inch (6.4 x 3.8 in)')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    args = parser.parse_args(argv)
    for name in ('fps', 'speed'):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            parser.error(f'--{name} must be a positive number, not {value}')
    if not 10 <= args.dpi <= 400:
        parser.error('--dpi must be in 10..400')
    try:
        frames = render(
            args.bag,
            args.out,
            start=args.start,
            end=args.end,
            fps=args.fps,
            speed=args.speed,
            dpi=args.dpi,
            progress=not args.no_progress,
        )
    except (AnimateError, BagError) as error:
        print(f'animate: {error}', file=sys.stderr)
        return 1
    print(f'animate: {args.out} ({frames} frames at {args.fps:g} fps)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
