"""Parameter sweep: many controls run from rest in the batch time-stepper (paper Fig 7).

Every control beta = (T, dzeta_lim) drives one robot of a robbit_sim `Simulator` batch with the
stack's own control cycle, robbit_control.msi.MsiCycle (the brake_trigger node runs the same
class with n = 1), under ideal sensing: the cycle sees the exact relative flywheel speed at
every physics step. After `duration` seconds the last `window` seconds give (docs/analysis.md,
"Definitions"): speed = dx/dt of the CoM, impulse_per_distance = sum of brake dzeta / dx,
hop_frequency = brakes per second, period = mean brake-to-brake stride, gait = period-1 /
period-2 / irregular from the last strides (2 % tolerance), first_brake_time, and
flight_fraction = share of the window's steps without ground contact.

Scale: controls are cut into chunks (`chunk_size` robots per Simulator batch); chunks run on
local processes, or on an existing Dask distributed cluster with `--scheduler tcp://HOST:PORT`.
Both run the same function on the same chunks, so the results are identical. Each finished
chunk is written to DIR/chunks/ at once; a re-run with the same configuration skips the
chunks already there (resume after an interruption).

    robbit-sweep --torque 0.1:0.3:9 --impulse-limit 0.04:0.07:7 --duration 20 --out DIR
    robbit-sweep --from-fixed-points FP_DIR/fixed_points.csv --every 5 --duration 20 --out DIR
"""

import argparse
import csv
import hashlib
import json
import math
import os
from pathlib import Path
import sys
import threading
import time

import numpy as np

from robbit_analysis.metrics import window_figures
from robbit_analysis.theory.cube import cube_lever, cube_speed

# side of the gear the sweep's torques are given on (as robbit_control.motor)
TORQUE_REFERENCES = ('flywheel', 'motor')

SWEEP_COLUMNS = (
    'torque',
    'impulse_limit',
    'speed',
    'impulse_per_distance',
    'hop_frequency',
    'period',
    'first_brake_time',
    'gait',
    'flight_fraction',
)


def add_mass_model_argument(parser) -> None:
    """--mass-model, shared by robbit-sweep and robbit-fixed-points."""
    parser.add_argument(
        '--mass-model',
        choices=('total', 'body'),
        default='total',
        help="translational mass: 'total' m_S + m_R (default), 'body' m_S",
    )


def parse_range(text, name):
    """'A' or 'A:B:N' (N >= 1 evenly spaced values from A to B) -> 1-D array."""
    parts = str(text).split(':')
    try:
        if len(parts) == 1:
            values = np.array([float(parts[0])])
        elif len(parts) == 3:
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
            if count < 1:
                raise ValueError
            values = np.linspace(start, stop, count)
        else:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(
            f'{name}: expected A or A:B:N (N a positive integer), got {text!r}'
        ) from None
    if not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f'{name}: values must be finite, got {text!r}')
    return values


def shape_spec(text):
    """argparse type of --shape: 'disc' or 'ellipse:A:B' (semi-axes in m, > 0)."""
    from robbit_sim.physics.shape import check_shape_spec

    try:
        check_shape_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text.strip()


def add_shape_argument(parser):
    """--shape disc|ellipse:A:B of robbit-sweep and robbit-fixed-points."""
    parser.add_argument(
        '--shape',
        type=shape_spec,
        default='disc',
        help="foot: 'disc' (default, R = 0.2 m) or 'ellipse:A:B' (semi-axes [m], A along "
        'the body x axis, horizontal at rest, B along the body y axis; the CoM sits '
        'eccentricity 0.1 m below the centre; ellipse:R:R is the disc)',
    )


def robot_or_error(parser, **fields):
    """RobotParams(**fields), or parser.error with the reason (e.g. an unstable ellipse)."""
    from robbit_sim.physics import RobotParams

    try:
        return RobotParams(**fields)
    except ValueError as exc:
        parser.error(str(exc))


def torque_scale(torque_reference, gear_ratio):
    """Flywheel torque per unit of commanded torque: gear_ratio for 'motor', 1 for 'flywheel'."""
    if torque_reference not in TORQUE_REFERENCES:
        raise ValueError(
            f'torque_reference must be one of {TORQUE_REFERENCES}, got {torque_reference!r}'
        )
    return float(gear_ratio) if torque_reference == 'motor' else 1.0


def simulate_chunk(
    torque,
    impulse_limit,
    duration,
    window,
    robot=None,
    hold_time=0.1,
    release_delay=0.05,
    return_events=False,
    backend='numba',
    torque_reference='motor',
    torque_gain=1.0,
):
    """Run one batch of controls from rest; returns a list of row dicts (SWEEP_COLUMNS).

    torque [N*m] on the side of torque_reference ('motor', the default: the flywheel gets
    gear_ratio * T, as robbit_control.motor converts it; or 'flywheel'), impulse_limit
    [N*m*s]: equal-length 1-D arrays; duration, window [s]; robot: RobotParams field dict;
    torque_gain: the drive's torque over the nominal one (an identified robot's
    epos2.torque_constant over the default: docs/identification.md). With return_events,
    also the brake (time, x, dzeta) lists per robot. backend 'numba' (default) runs the
    whole chunk, physics and the MSI cycle, in one compiled call
    (robbit_sim.physics.compiled.msi_chunk); 'numpy' is the reference: the numpy Simulator
    stepped with robbit_control.msi.MsiCycle. Both give the same rows.
    """
    from robbit_sim.physics import RobotParams

    params = RobotParams.from_dict(robot or {})
    torque = np.ascontiguousarray(torque, dtype=float)
    limit = np.ascontiguousarray(impulse_limit, dtype=float)
    steps = round(duration / params.dt)
    window_start = steps - round(min(window, duration) / params.dt)
    flywheel_torque = torque * torque_scale(torque_reference, params.gear_ratio) * torque_gain
    settings = (params, flywheel_torque, limit, hold_time, release_delay, steps, window_start)
    if backend == 'numba':
        events, x_start, x_end, airborne = _chunk_compiled(*settings)
    elif backend == 'numpy':
        events, x_start, x_end, airborne = _chunk_reference(*settings)
    else:
        raise ValueError(f"backend must be 'numba' or 'numpy', got {backend!r}")
    t_window = (steps - window_start) * params.dt
    t_from = window_start * params.dt
    rows = []
    for j in range(torque.size):
        ev = np.array(events[j]).reshape(-1, 3)
        in_window = ev[ev[:, 0] >= t_from - 1e-12]
        dx = float(x_end[j] - x_start[j])
        core = window_figures(dx, t_window, in_window[:, 2], np.diff(in_window[:, 0]))
        rows.append(
            dict(
                torque=float(torque[j]),
                impulse_limit=float(limit[j]),
                speed=core.speed,
                # Fig 7's axis: undefined for a control that does not go forward
                impulse_per_distance=core.impulse_per_distance if dx > 0 else math.nan,
                hop_frequency=core.hop_frequency,
                period=core.period,
                first_brake_time=float(ev[0, 0]) if len(ev) else math.nan,
                gait=core.gait,
                flight_fraction=float(airborne[j]) / (steps - window_start),
            )
        )
    if return_events:
        return rows, events
    return rows


def _msi_params(params, torque, limit, hold_time, release_delay):
    """The cycle's MsiParams (validated) for the robot ``params`` and one control per robot."""
    from robbit_control.msi import MsiParams

    return MsiParams(
        torque=torque,
        impulse_limit=limit,
        hold_time=hold_time,
        release_delay=release_delay,
        impulse_gain=params.impulse_gain,
    )


def _chunk_reference(params, torque, limit, hold_time, release_delay, steps, window_start):
    """numpy Simulator + MsiCycle, one step at a time: (events, x_start, x_end, airborne)."""
    from robbit_control.msi import MsiCycle
    from robbit_sim.physics import Simulator

    n = torque.size
    sim = Simulator(params, n, backend='numpy')
    cycle = MsiCycle(_msi_params(params, torque, limit, hold_time, release_delay), n)
    events = [[] for _ in range(n)]
    airborne = np.zeros(n)
    x_start = np.zeros(n)
    for k in range(steps):
        if k == window_start:
            x_start = sim.q[:, 0].copy()
        out = cycle.update(sim.t, sim.u[:, 3])
        if out.triggered.any():
            t = sim.t
            x = sim.q[:, 0]
            for j in np.flatnonzero(out.triggered):
                events[j].append((t, float(x[j]), float(out.impulse[j])))
        info = sim.step(out.torque, out.brake)
        if k >= window_start:
            airborne += ~info.in_contact
    return events, x_start, sim.q[:, 0], airborne


def _chunk_compiled(params, torque, limit, hold_time, release_delay, steps, window_start):
    """The same run in one call of compiled.msi_chunk: (events, x_start, x_end, airborne)."""
    from robbit_sim.physics import Simulator, compiled

    # the reference validates the control the same way (MsiCycle takes MsiParams)
    _msi_params(params, torque, limit, hold_time, release_delay)
    n = torque.size
    if limit.shape != (n,):
        limit = np.ascontiguousarray(np.broadcast_to(limit, (n,)))
    # a trigger needs the hold time to pass before the next: at most duration/hold + 1
    # (a subnormal hold time makes the quotient infinite: then steps is the bound)
    bound = steps * params.dt / hold_time if hold_time > 0.0 else math.inf
    cap = steps if not bound < steps else min(steps, int(bound) + 2)
    while True:
        sim = Simulator(params, n, backend='numba')
        buf = np.zeros((n, max(cap, 1), 3))
        counts = np.zeros(n, dtype=np.int64)
        x_start, airborne, _ = compiled.msi_chunk(
            sim._state,
            sim._pp,
            torque,
            limit,
            params.impulse_gain,
            float(hold_time),
            float(release_delay),
            steps,
            window_start,
            buf,
            counts,
        )
        if counts.max(initial=0) <= cap:
            break
        cap = int(counts.max())
    events = [[tuple(e) for e in buf[j, : counts[j]].tolist()] for j in range(n)]
    return events, x_start, sim._state[0].copy(), airborne


def _run_chunk(task):
    """Picklable entry point: task = (chunk index, torques, limits, settings dict, backend)."""
    index, torque, limit, settings, backend = task
    rows = simulate_chunk(torque, limit, **settings, backend=backend)
    return index, rows


class ChunkStore:
    """DIR/chunks/: one CSV per finished chunk plus the configuration they belong to."""

    def __init__(self, out_dir, config):
        self.dir = Path(out_dir) / 'chunks'
        self.dir.mkdir(parents=True, exist_ok=True)
        self.config = config
        digest = hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()
        manifest = self.dir / 'manifest.json'
        if manifest.exists():
            old = json.loads(manifest.read_text())
            if old.get('digest') != digest:
                raise SystemExit(
                    f'{self.dir} holds chunks of a different sweep configuration; use another '
                    '--out directory or delete it'
                )
        else:
            _atomic_write(
                manifest,
                json.dumps({'digest': digest, 'config': config}, indent=1, sort_keys=True),
            )

    def path(self, index):
        return self.dir / f'chunk-{index:05d}.csv'

    def done(self, index):
        return self.path(index).exists()

    def write(self, index, rows, columns):
        text = _rows_to_csv(rows, columns)
        _atomic_write(self.path(index), text)

    def read(self, index):
        with open(self.path(index), newline='') as f:
            return list(csv.DictReader(f))


def _atomic_write(path, text):
    tmp = Path(f'{path}.tmp-{os.getpid()}')
    tmp.write_text(text)
    os.replace(tmp, path)


def _rows_to_csv(rows, columns):
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(
        buf, fieldnames=list(columns), extrasaction='ignore', lineterminator='\n'
    )
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    return buf.getvalue()


def run_sweep(
    torque,
    impulse_limit,
    duration,
    out_dir,
    window=10.0,
    robot=None,
    chunk_size=64,
    workers=None,
    scheduler=None,
    progress=True,
    extra=None,
    hold_time=0.1,
    release_delay=0.05,
    backend='numba',
    torque_reference='motor',
    torque_gain=1.0,
):
    """Simulate every control (paired 1-D arrays) and write DIR/sweep.csv; returns
    (rows, computed chunk indices). extra: dict of per-control columns carried along
    (e.g. eig_max_abs, takeoff_angle of fixed-point actuations).

    backend 'numba' (default): local workers are threads of this process (the compiled chunk
    releases the GIL, so there is no process start or re-import); 'numpy': spawned processes.
    Both backends give the same rows, so chunks of either are reused on a re-run."""
    torque = np.asarray(torque, dtype=float).ravel()
    limit = np.asarray(impulse_limit, dtype=float).ravel()
    if torque.shape != limit.shape:
        raise ValueError('torque and impulse_limit must pair up')
    settings = dict(
        duration=float(duration),
        window=float(window),
        robot=dict(robot or {}),
        hold_time=float(hold_time),
        release_delay=float(release_delay),
        torque_reference=str(torque_reference),
    )
    if torque_gain != 1.0:  # (chunks of earlier sweeps without it stay reusable)
        settings['torque_gain'] = float(torque_gain)
    torque_scale(torque_reference, 1.0)  # reject a bad name before any chunk runs
    config = dict(
        settings, torque=torque.tolist(), impulse_limit=limit.tolist(), chunk_size=int(chunk_size)
    )
    store = ChunkStore(out_dir, config)
    n_chunks = math.ceil(torque.size / chunk_size)
    tasks = [
        (
            i,
            torque[i * chunk_size : (i + 1) * chunk_size],
            limit[i * chunk_size : (i + 1) * chunk_size],
            settings,
            backend,
        )
        for i in range(n_chunks)
        if not store.done(i)
    ]
    computed = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=n_chunks,
            initial=n_chunks - len(tasks),
            desc='sweep chunks',
            unit='chunk',
            file=sys.stderr,
        )

    def finished(index, rows):
        store.write(index, rows, SWEEP_COLUMNS)
        computed.append(index)
        if bar:
            bar.update()

    if tasks and scheduler:
        from distributed import Client, as_completed

        with Client(scheduler) as client:
            futures = client.map(_run_chunk, tasks, pure=False)
            for future in as_completed(futures):
                finished(*future.result())
    elif tasks:
        workers = workers or min(len(tasks), os.cpu_count() or 1)
        if workers > 1 and len(tasks) > 1 and backend == 'numba':
            from concurrent.futures import ThreadPoolExecutor
            from concurrent.futures import as_completed as futures_completed

            with ThreadPoolExecutor(workers) as pool:
                for future in futures_completed([pool.submit(_run_chunk, t) for t in tasks]):
                    finished(*future.result())
        elif workers > 1 and len(tasks) > 1:
            import multiprocessing

            with multiprocessing.get_context('spawn').Pool(workers) as pool:
                for index, rows in pool.imap_unordered(_run_chunk, tasks):
                    finished(index, rows)
        else:
            for task in tasks:
                finished(*_run_chunk(task))
    if bar:
        bar.close()
    rows = []
    for i in range(n_chunks):
        rows.extend(store.read(i))
    extra = extra or {}
    columns = list(SWEEP_COLUMNS) + [k for k in extra if k not in SWEEP_COLUMNS]
    for k, row in enumerate(rows):
        for name, values in extra.items():
            row[name] = values[k]
    _atomic_write(Path(out_dir) / 'sweep.csv', _rows_to_csv(rows, columns))
    return rows, sorted(computed)


def _pyplot():
    """matplotlib.pyplot on the Agg backend (imported on first use: ~0.5 s)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def prefetch_pyplot() -> threading.Thread:
    """Import pyplot in a thread while the sweep computes: the compiled chunks release the GIL,
    so the import's ~0.5 s overlaps them instead of adding to the CLI's wall time."""
    thread = threading.Thread(target=_pyplot, name='prefetch-pyplot', daemon=True)
    thread.start()
    return thread


def plot_sweep(rows, path, robot=None, title=None):
    """Fig 7 analogue: speed over impulse per distance, |lambda|max as brightness when the
    rows carry eig_max_abs, and the cube lines of eq 21 (epsilon = 0 and 0.87)."""
    plt = _pyplot()

    from robbit_sim.physics import RobotParams

    params = RobotParams.from_dict(robot or {})
    speed = np.array([float(r['speed']) for r in rows])
    ipd = np.array([float(r['impulse_per_distance']) for r in rows])
    ok = np.isfinite(speed) & np.isfinite(ipd) & (speed > 0) & (ipd > 0)
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    colorbar = None
    if rows and 'eig_max_abs' in rows[0]:
        eig = np.array([float(r['eig_max_abs']) for r in rows])
        sc = ax.scatter(
            ipd[ok],
            speed[ok],
            c=np.clip(eig[ok], 0.7, 1.5),
            cmap='cividis',
            s=18,
            edgecolors='k',
            linewidths=0.3,
            vmin=0.7,
            vmax=1.5,
        )
        colorbar = fig.colorbar(sc, ax=ax, label='|λ|max of the fixed point (dark = stable)')
    else:
        gait = np.array([r['gait'] for r in rows])
        for name, colour in (
            ('period-1', 'tab:blue'),
            ('period-2', 'tab:orange'),
            ('irregular', 'tab:gray'),
            ('none', 'k'),
        ):
            sel = ok & (gait == name)
            if sel.any():
                ax.scatter(ipd[sel], speed[sel], s=14, color=colour, label=name)
    lever = cube_lever(params.radius, params.eccentricity)
    x = np.geomspace(max(0.05, np.nanmin(ipd[ok]) / 2) if ok.any() else 0.1, 20.0, 200)
    for eps, style in ((0.0, '-'), (0.87, '--')):
        ax.plot(
            x,
            cube_speed(
                x,
                lever=lever,
                mass=params.mass,
                inertia=params.body_inertia,
                gravity=params.gravity,
                restitution=eps,
            ),
            style,
            color='tab:blue',
            label=f'cube, eq 21, ε = {eps:g}',
        )
    ax.set_xscale('log')
    top = np.nanmax(speed[ok]) if ok.any() else 1.0
    ax.set_ylim(0, 1.3 * top)
    ax.set_xlabel('impulse per distance dζ/x [N·m·s/m]')
    ax.set_ylabel('speed over the last window [m/s]')
    ax.set_title(title or 'Sweep from rest (robbit_sim + MsiCycle)')
    ax.legend(fontsize=8, loc='upper right')
    ax.grid(True, which='both', alpha=0.3)
    # fixed margins for these labels: tight_layout measured every tick label (0.2 s of ~0.25)
    fig.subplots_adjust(left=0.11, right=0.97 if colorbar is None else 1.0, bottom=0.12, top=0.93)
    fig.savefig(path)
    plt.close(fig)


def _read_fixed_points(path, every, statuses):
    with open(path, newline='') as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f'{path}: no rows')
    angles = sorted({float(r['takeoff_angle']) for r in rows})
    energies = sorted({float(r['takeoff_energy']) for r in rows})
    keep_a = set(angles[::every])
    keep_e = set(energies[::every])
    chosen = [
        r
        for r in rows
        if float(r['takeoff_angle']) in keep_a
        and float(r['takeoff_energy']) in keep_e
        and r['status'] in statuses
    ]
    return chosen


def build_parser():
    parser = argparse.ArgumentParser(
        prog='sweep',
        description='Run many controls from rest in the batch time-stepper '
        "(robbit_sim + the stack's MsiCycle, ideal sensing) and write DIR/sweep.csv and "
        'DIR/sweep.png (paper Fig 7).',
    )
    parser.add_argument('--torque', help='torque T [N*m], A or A:B:N')
    parser.add_argument('--impulse-limit', help='impulse limit dzeta_lim [N*m*s], A or A:B:N')
    parser.add_argument(
        '--from-fixed-points',
        metavar='CSV',
        help='use the fixed-point actuations of a fixed_points.csv instead '
        '(adds eig_max_abs brightness to the plot)',
    )
    parser.add_argument(
        '--every',
        type=int,
        default=1,
        help='with --from-fixed-points: every k-th angle and energy',
    )
    parser.add_argument('--duration', type=float, required=True, help='simulated time [s]')
    parser.add_argument(
        '--window',
        type=float,
        default=10.0,
        help='evaluation window at the end of the run [s] (default 10)',
    )
    parser.add_argument('--out', required=True, help='output directory')
    parser.add_argument('--scheduler', help='Dask scheduler address tcp://HOST:PORT')
    parser.add_argument('--workers', type=int, help='local processes (default: all cores)')
    parser.add_argument(
        '--chunk-size',
        type=int,
        default=64,
        help='robots per Simulator batch and per result chunk (default 64)',
    )
    parser.add_argument('--brake-model', choices=('ideal', 'servo'), default='ideal')
    parser.add_argument(
        '--config',
        type=Path,
        help="the robot of a parameter file's sim_node section (e.g. robbit-identify's "
        'identified.yaml): its physics.* values and its torque constant as a torque gain; '
        '--brake-model and --mass-model still apply',
    )
    add_shape_argument(parser)
    add_mass_model_argument(parser)
    parser.add_argument(
        '--torque-reference',
        choices=TORQUE_REFERENCES,
        default='motor',
        help="side of the gear --torque is given on: 'motor' (default, the flywheel gets "
        "gear_ratio x T; docs/fidelity.md) or 'flywheel'",
    )
    parser.add_argument(
        '--backend',
        choices=('numba', 'numpy'),
        default='numba',
        help='time-stepper: compiled (default) or the numpy reference',
    )
    parser.add_argument('--no-plot', action='store_true')
    parser.add_argument('--no-progress', action='store_true')
    parser.add_argument(
        '--yes',
        action='store_true',
        help=f'run a sweep estimated to take longer than {MAX_MINUTES:g} min without asking',
    )
    return parser


# Robot-steps per second of one worker, measured on the 2-core development host (docs/sim.md,
# "Compiled physics": 28-29 M per thread compiled; the numpy batch path about 1/20 of it): for
# the estimate a sweep prints before it starts.
STEPS_PER_SECOND = {'numba': 25e6, 'numpy': 1.2e6}
MAX_MINUTES = 15.0  # a longer estimate needs --yes


def estimate(controls: int, duration: float, dt: float, backend: str, workers: int) -> tuple:
    """(robot-steps, estimated wall seconds) of a sweep on this host."""
    steps = controls * math.ceil(duration / dt)
    return steps, steps / (STEPS_PER_SECOND[backend] * max(1, workers))


def check_scheduler(address: str, timeout: float = 5.0) -> str:
    """'' when something listens at a tcp:// Dask scheduler address, else why not (one line,
    before the sweep starts: the client itself waits 30 s and ends in a traceback)."""
    import socket
    from urllib.parse import urlsplit

    if not address.startswith('tcp://'):
        return ''  # tls / inproc: the client says it
    where = urlsplit(address)
    try:
        host, port = where.hostname, where.port
    except ValueError as error:
        return f'{address}: {error}'
    if not host or port is None:
        return f'{address}: expected tcp://HOST:PORT'
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return ''
    except OSError as error:
        return f'no Dask scheduler at {address} ({error.strerror or error})'


def config_robot(parser, path: Path) -> tuple[dict, float]:
    """(RobotParams fields, torque gain) of a parameter file's sim_node section; parser.error
    naming the problem."""
    import yaml

    from robbit_common import robot as constants
    from robbit_sim.sim_params import SIM_SPECS, defaults, robot_params_from

    try:
        config = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as error:
        parser.error(f'--config {path}: {error}')
    node = (
        config.get('/robbit/sim_node', config.get('sim_node'))
        if isinstance(config, dict)
        else None
    )
    section = node.get('ros__parameters') if isinstance(node, dict) else None
    if not isinstance(section, dict):
        parser.error(f'--config {path}: no /robbit/sim_node ros__parameters section')
    values = defaults(SIM_SPECS)

    def flatten(prefix, value):
        if isinstance(value, dict):
            for key, inner in value.items():
                flatten(f'{prefix}{key}.', inner)
        else:
            values[prefix[:-1]] = value

    flatten('', section)
    try:
        fields = robot_params_from(values).to_dict()
    except ValueError as error:
        parser.error(f'--config {path}: {error}')
    for name in ('dt', 'brake_model', 'mass_model'):  # the sweep's own choices
        fields.pop(name, None)
    return fields, float(values['epos2.torque_constant']) / constants.TORQUE_CONSTANT


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.duration <= 0 or args.window <= 0:
        parser.error('--duration and --window must be > 0 s')
    if args.chunk_size < 1 or (args.workers is not None and args.workers < 1):
        parser.error('--chunk-size and --workers must be >= 1')
    if args.every < 1:
        parser.error('--every must be >= 1')
    if args.scheduler and not args.scheduler.startswith(('tcp://', 'tls://', 'inproc://')):
        parser.error(f'--scheduler: expected tcp://HOST:PORT, got {args.scheduler!r}')
    extra = None
    if args.from_fixed_points:
        if args.torque or args.impulse_limit:
            parser.error('--from-fixed-points replaces --torque/--impulse-limit')
        chosen = _read_fixed_points(args.from_fixed_points, args.every, ('stable', 'unstable'))
        if not chosen:
            parser.error(f'{args.from_fixed_points}: no stable or unstable fixed points')
        torque = np.array([float(r['torque']) for r in chosen])
        limit = np.array([float(r['impulse_limit']) for r in chosen])
        extra = {
            k: [r[k] for r in chosen]
            for k in ('takeoff_angle', 'takeoff_energy', 'eig_max_abs', 'status')
        }
    else:
        if not (args.torque and args.impulse_limit):
            parser.error('give --torque and --impulse-limit (or --from-fixed-points)')
        try:
            t_values = parse_range(args.torque, '--torque')
            d_values = parse_range(args.impulse_limit, '--impulse-limit')
        except argparse.ArgumentTypeError as exc:
            parser.error(str(exc))
        if np.any(t_values <= 0) or np.any(d_values <= 0):
            parser.error('torque and impulse limit must be > 0')
        tt, dd = np.meshgrid(t_values, d_values, indexing='ij')
        torque, limit = tt.ravel(), dd.ravel()
    robot, torque_gain = {}, 1.0
    if args.config is not None:
        robot, torque_gain = config_robot(parser, args.config)
    robot.update(brake_model=args.brake_model, mass_model=args.mass_model)
    if args.shape != 'disc':
        robot['shape'] = args.shape  # (the disc's chunk keys stay as they were)
    params = robot_or_error(parser, **robot)
    if args.scheduler:
        problem = check_scheduler(args.scheduler)
        if problem:
            parser.exit(
                1, f'sweep: error: {problem}: start it (dask scheduler) or drop --scheduler\n'
            )
    workers = args.workers or (1 if args.scheduler else os.cpu_count() or 1)
    steps, seconds = estimate(torque.size, args.duration, params.dt, args.backend, workers)
    print(
        f'sweep: {torque.size} controls x {args.duration:g} s = {steps:.3g} robot-steps, '
        f'estimated {_duration_text(seconds)} on {workers} worker(s)'
        + (' (on the cluster: less)' if args.scheduler else ''),
        flush=True,
    )
    if seconds > MAX_MINUTES * 60.0 and not args.yes:
        parser.exit(
            1,
            f'sweep: error: refused: estimated {_duration_text(seconds)}, more than '
            f'{MAX_MINUTES:g} min; a coarser grid (--torque A:B:N with a smaller N) or a shorter '
            '--duration, or --yes to run it as it is\n',
        )
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        parser.exit(1, f'sweep: error: --out {out}: {error.strerror or error}\n')
    prefetch = None if args.no_plot else prefetch_pyplot()
    start = time.perf_counter()
    rows, computed = run_sweep(
        torque,
        limit,
        args.duration,
        out,
        window=args.window,
        robot=robot,
        chunk_size=args.chunk_size,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
        extra=extra,
        backend=args.backend,
        torque_reference=args.torque_reference,
        torque_gain=torque_gain,
    )
    wall = time.perf_counter() - start
    print(
        f'sweep: {len(rows)} controls, {len(computed)} chunk(s) computed, '
        f'{math.ceil(len(rows) / args.chunk_size) - len(computed)} reused, {wall:.1f} s '
        f'-> {out / "sweep.csv"}'
    )
    if prefetch is not None:
        prefetch.join()
        title = None if args.shape == 'disc' else f'Sweep from rest, foot {args.shape}'
        plot_sweep(rows, out / 'sweep.png', robot=robot, title=title)
        print(f'plot -> {out / "sweep.png"}')
    return 0


def _duration_text(seconds: float) -> str:
    if seconds < 1.0:
        return 'under a second'
    if seconds < 120.0:
        return f'{seconds:.0f} s'
    if seconds < 7200.0:
        return f'{seconds / 60.0:.0f} min'
    return f'{seconds / 3600.0:.1f} h'


if __name__ == '__main__':
    sys.exit(main())
