"""Peak memory of `robbit-analyze` on long bags: streamed columns against the whole-bag reader.

`python bench/bench_long_analysis.py [--minutes 5 60]` builds each bag with the analysis
tests' factory (real CDR through the recorder's writer: sim/state 1 kHz, mocap/pose 500 Hz,
motor/state 200 Hz, brakes every 0.25 s), then runs `analyze BAG --out DIR --no-plots` in a
child process and prints its peak RSS (getrusage of the child) and wall time, for the
streaming reader (the default for finished bags) and for the whole-bag reader (--salvage
reads every message's bytes, as analysis did before).

Measured (2-core host shared with other work): 5 min (18 MB bag) streamed 67 MB / 0.4 s,
whole-bag 357 MB / 3.4 s; 1 h (223 MB bag) streamed 434 MB / 3.5 s, whole-bag 3983 MB / 55 s.
Before bag.read_columns walked the chunk index itself (mcap's iter_messages queued every
message first): streamed 323 MB for 5 min, 3062 MB for 1 h.
"""

import argparse
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]


def build(path, seconds):
    from robbit_analysis import synthetic as factory

    factory.write_run_bag(
        path,
        brake_times=factory.periodic_brakes(strides=(0.25,), duration=seconds),
        duration=seconds,
        rate=1000.0,
        mocap=True,
        clock=False,
    )


def peak_rss(cmd) -> tuple[float, float]:
    """(peak RSS [MB], wall [s]) of one child process run alone."""
    code = (
        'import resource, subprocess, sys, time; t = time.monotonic(); '
        'subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL); '
        'print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, time.monotonic() - t)'
    )
    out = subprocess.run([sys.executable, '-c', code, *cmd], capture_output=True, text=True)
    if out.returncode:
        raise RuntimeError(out.stderr[-2000:])
    kb, wall = out.stdout.split()
    return int(kb) / 1024, float(wall)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, nargs='+', default=[5.0])
    args = parser.parse_args(argv)
    analyze = [sys.executable, '-m', 'robbit_analysis.analyze']
    with tempfile.TemporaryDirectory() as tmp:
        for minutes in args.minutes:
            bag = pathlib.Path(tmp, f'run{minutes:g}min.mcap')
            t = time.monotonic()
            build(bag, 60.0 * minutes)
            size = bag.stat().st_size / 1e6
            print(f'{minutes:g} min bag: {size:.0f} MB, built in {time.monotonic() - t:.0f} s')
            for label, extra in (('streamed', []), ('whole-bag (--salvage)', ['--salvage'])):
                rss, wall = peak_rss([*analyze, str(bag), '--out', tmp, '--no-plots', *extra])
                print(f'    {label:22s} peak RSS {rss:6.0f} MB, {wall:5.1f} s')
            bag.unlink()


if __name__ == '__main__':
    main()
