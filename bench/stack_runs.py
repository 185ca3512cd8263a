"""What the stack benches share (bench_hil, bench_lock_impulse): one `robbit-stack` run per row,
its bag analysed, the run summary's figures added, the rows written as JSON.

Not a benchmark itself; the benches import it from their own folder (``python bench/...``).
"""

from __future__ import annotations

from collections.abc import Callable
import json
import pathlib
import shutil
import subprocess
import sys

from robbit_common import robot

# I_S*I_R/(I_S+I_R) of the robot's inertias [kg*m^2]: the lock impulse per rad/s of omega_rel.
LOCK_GAIN = (
    robot.BODY_INERTIA * robot.FLYWHEEL_INERTIA / (robot.BODY_INERTIA + robot.FLYWHEEL_INERTIA)
)


def run_stack(out: pathlib.Path, name: str, duration: float, args: list[str], timeout: float):
    """One ``robbit-stack`` run of ``duration`` s into ``out/<name>.mcap``; its summary JSON.

    A run of an earlier bench under the same name is replaced (the recorder refuses to
    overwrite a bag, so a second `make bench` stopped here)."""
    for old in (out / f'{name}.mcap', out / f'{name}.json'):
        old.unlink(missing_ok=True)
    shutil.rmtree(out / f'{name}.logs', ignore_errors=True)
    cmd = [
        'robbit-stack',
        '--duration', str(duration),
        '--runs-dir', str(out),
        '--name', name,
        '--summary-json', str(out / f'{name}.json'),
        *args,
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        sys.exit(f'{name}: stack failed ({proc.returncode}):\n{proc.stdout[-3000:]}')
    return json.loads((out / f'{name}.json').read_text())


def stack_row(
    out: pathlib.Path,
    name: str,
    duration: float,
    args: list[str],
    timeout: float,
    analyse: Callable[[pathlib.Path], dict],
    **fields,
) -> dict:
    """Run the stack, ``analyse(bag)``, and add ``fields`` and the run summary's hops,
    distance [m], sim time [s] and real-time factor."""
    summary = run_stack(out, name, duration, args, timeout)
    row = analyse(out / f'{name}.mcap')
    row.update(
        fields,
        hops=summary['hops'],
        distance=summary['distance'],
        sim_time=summary['sim_time'],
        rtf=summary['realtime_factor'],
    )
    return row


def write_rows(out: pathlib.Path, bench: str, rows: list[dict]) -> None:
    path = out / f'{bench}.json'
    path.write_text(json.dumps(rows, indent=2))
    print(f'rows: {path}')
