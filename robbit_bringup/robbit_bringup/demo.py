"""`ros2 run robbit_bringup demo` (and `make demo`): one simulated run, recorded and analysed.

Runs the stack for --duration seconds of sim time in realtime pacing, recording
runs/<name>.mcap, then analyses the bag into reports/<name>/ (report.json, report.csv and the
plots), animates the last --gif-seconds of it into reports/<name>/demo.gif (robbit-animate)
and says where everything is.
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys
import time

from robbit_bringup import stack


def keep_previous(bag: pathlib.Path) -> pathlib.Path | None:
    """Move an earlier run's bag (and its logs) aside, named by its time, so that the demo can
    be run again without losing it; returns where it went (None: there was none)."""
    if not bag.exists():
        return None
    stamp = time.strftime('%Y%m%d-%H%M%S', time.localtime(bag.stat().st_mtime))
    kept = bag.with_name(f'{bag.stem}-{stamp}{bag.suffix}')
    n = 1
    while kept.exists():
        n += 1
        kept = bag.with_name(f'{bag.stem}-{stamp}-{n}{bag.suffix}')
    bag.rename(kept)
    logs = bag.with_suffix('.logs')
    if logs.is_dir():
        logs.rename(kept.with_suffix('.logs'))
    return kept


def main(argv=None):
    parser = argparse.ArgumentParser(prog='demo', description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=20.0, help='sim time [s]')
    parser.add_argument('--name', default='demo', help='run name: runs/<name>.mcap')
    parser.add_argument('--runs-dir', type=pathlib.Path, default=pathlib.Path('runs'))
    parser.add_argument('--reports-dir', type=pathlib.Path, default=pathlib.Path('reports'))
    parser.add_argument('--pacing', default='realtime', choices=('realtime', 'max', 'lockstep'))
    parser.add_argument(
        '--gif-seconds', type=float, default=8.0, help='sim time in demo.gif (0: no GIF) [s]'
    )
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)

    bag = args.runs_dir / f'{args.name}.mcap'
    kept = keep_previous(bag)
    if kept is not None:
        print(f'demo: the previous {bag} is kept as {kept}')
    code = stack.main(
        [
            '--duration', str(args.duration),
            '--pacing', args.pacing,
            '--name', args.name,
            '--runs-dir', str(args.runs_dir),
            '--record', str(bag),
        ]
    )  # fmt: skip
    if code != 0:
        print(
            f'demo: the stack run failed (exit code {code}); see {args.runs_dir}/{args.name}.logs'
        )
        return code
    out = args.reports_dir / args.name
    try:
        analyze = stack.resolve_executable('robbit_analysis', 'analyze')
    except stack.StackError as exc:
        print(f'demo: {exc}')
        return 1
    result = subprocess.run([str(analyze), str(bag), '--out', str(out)], check=False)
    if result.returncode != 0:
        print(f'demo: analysis of {bag} failed (exit code {result.returncode})')
        return result.returncode
    gif = None
    if args.gif_seconds > 0:
        gif = out / 'demo.gif'
        animate = stack.resolve_executable('robbit_analysis', 'animate')
        start = max(0.0, args.duration - args.gif_seconds)
        cmd = [
            str(animate), str(bag), '--out', str(gif),
            '--start', str(start), '--end', str(args.duration), '--fps', '15',
        ]  # fmt: skip
        result = subprocess.run(cmd, check=False)
        if result.returncode != 0:
            print(f'demo: animation of {bag} failed (exit code {result.returncode})')
            return result.returncode
    print(f'demo: bag    {bag}')
    print(f'demo: report {out / "report.json"} (and report.csv)')
    print(f'demo: plots  {", ".join(str(p) for p in sorted(out.glob("*.png")))}')
    if gif is not None:
        print(f'demo: replay {gif}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
