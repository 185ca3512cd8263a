"""``robbit-identify BAG [BAG ...] --out DIR``: fit the sim's physical parameters to recorded runs.

(also ``ros2 run robbit_analysis identify``.) Writes DIR/identification.json (estimates with
95 % intervals, what is not identifiable and why, residuals, correlations), DIR/identified.yaml
(a ``--config`` for robbit-stack / robbit-sweep that runs the fitted robot) and plots
(hops.png: measured vs model before and after; residuals.png; correlation.png), and prints a
summary. docs/identification.md says what is fitted from what, how to record a run that
identifies well and how to read the report.

Exit status: 0 identified; 1 a recording cannot be identified from (the line says what it
lacks); 2 usage errors.
"""

from __future__ import annotations

import argparse
import pathlib
import shlex
import sys
import time

FIT_HELP = (
    'parameters to fit, comma-separated (default: physics.body_inertia, '
    'physics.flywheel_inertia, physics.eccentricity, physics.friction, '
    'epos2.torque_constant, mocap_node.latency, servo.speed_deg_per_s); also physics.radius, '
    'physics.body_mass, physics.flywheel_mass, physics.gravity; aliases servo_travel_time, '
    'mocap_latency. The others stay at their --config values and are reported as fixed.'
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='robbit-identify',
        description="Fit the sim's physical parameters to recorded runs (hop by hop, multiple "
        'shooting) and write the estimates with 95 % intervals, a --config of the fitted '
        'robot and plots. Uses what a robot records (mocap/pose, encoder, hw/motor/feedback, '
        'the commands), never sim/state.',
    )
    parser.add_argument(
        'bags',
        nargs='+',
        metavar='BAG',
        help='recorded runs (.mcap files or rosbag2 bag directories)',
    )
    parser.add_argument('--out', required=True, type=pathlib.Path, help='output directory')
    parser.add_argument('--fit', help=FIT_HELP)
    parser.add_argument(
        '--config',
        type=pathlib.Path,
        help='parameter file of the robot the fit starts from (its sim_node section: the '
        "model's structure and starting values; default: sim_node's defaults). Never the "
        "bag's own record: a sim run's bag holds the sim's true parameters",
    )
    parser.add_argument(
        '--mocap-csv',
        type=pathlib.Path,
        metavar='FILE',
        help="Motive CSV export whose rigid body replaces the bag's mocap/pose (one bag "
        'only); its clock offset to the bag is found from the hops',
    )
    parser.add_argument(
        '--rigid-body', default='', help='rigid body of --mocap-csv (default: the first)'
    )
    parser.add_argument(
        '--csv-up-axis', choices=('y_up', 'z_up'), default='y_up', help='up axis of --mocap-csv'
    )
    parser.add_argument(
        '--servo-frame-phase',
        default='0',
        metavar='S|auto',
        help="where the servo's 20 ms frames start on the bag's clock [s] (0: the sim's, "
        'which start with its clock; auto: unknown, from the spread of brake delays alone)',
    )
    parser.add_argument('--no-plots', action='store_true', help='skip the PNGs')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    return parser


def _progress(enabled: bool):
    """A tqdm bar over the fit's stages (stderr), or a no-op."""
    if not enabled:
        return (lambda stage, cost: None), (lambda: None)
    from tqdm import tqdm

    bar = tqdm(total=8, desc='identify', unit='stage', file=sys.stderr, leave=False)
    start = time.perf_counter()

    def update(stage: str, cost: float) -> None:
        bar.set_description(
            f'{stage} (cost/noise {cost:.3f}, {time.perf_counter() - start:.0f} s)'
        )
        bar.update(1)

    return update, bar.close


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from .fit import canonical

    try:
        fit = canonical(args.fit.split(',')) if args.fit else None
    except ValueError as error:
        parser.error(str(error))
    if args.mocap_csv and len(args.bags) != 1:
        parser.error('--mocap-csv replaces the poses of one bag: give exactly one BAG')
    if args.servo_frame_phase == 'auto':
        phase = None
    else:
        try:
            phase = float(args.servo_frame_phase)
        except ValueError:
            parser.error(
                f'--servo-frame-phase: a number of seconds or auto, got {args.servo_frame_phase!r}'
            )
    import yaml

    base = {}
    if args.config is not None:
        try:
            base = yaml.safe_load(args.config.read_text()) or {}
        except (OSError, yaml.YAMLError) as error:
            print(f'robbit-identify: --config {args.config}: {error}', file=sys.stderr)
            return 2
    from .fit import identify
    from .recording import RecordingError, read_recording
    from .report import summary_lines, write_all

    try:
        recs = [read_recording(bag, model=base) for bag in args.bags]
        if args.mocap_csv:
            from .align import with_csv_poses

            recs[0] = with_csv_poses(
                recs[0], args.mocap_csv, float(recs[0].sim['physics.dt']),
                rigid_body=args.rigid_body, up_axis=args.csv_up_axis,
            )  # fmt: skip
            print(f'poses: {recs[0].pose_source}')
        update, close = _progress(not args.no_progress and sys.stderr.isatty())
        try:
            result = identify(recs, fit, frame_phase=phase, progress=update)
        finally:
            close()
    except (RecordingError, ValueError) as error:
        print(f'robbit-identify: {error}', file=sys.stderr)
        return 1
    if not base:
        base = _default_config()
    model = result.model
    before = model.simulate(result.start_values, result.before_local)
    before_r = model.residual(result.start_values, result.before_local)
    files = write_all(
        args.out, result, recs, base, before, before_r, plots=not args.no_plots,
        command='robbit-identify ' + ' '.join(shlex.quote(a) for a in (argv or sys.argv[1:])),
    )  # fmt: skip
    model.close()
    for line in summary_lines(result, recs):
        print(line)
    print('wrote ' + ', '.join(str(f) for f in files))
    print(f'run the fitted robot: robbit-stack --config {args.out / "identified.yaml"}')
    return 0


def _default_config() -> dict:
    """The stack's installed parameter file (robbit_bringup/config/robbit.yaml)."""
    import yaml

    try:
        from ament_index_python.packages import get_package_share_directory

        path = pathlib.Path(get_package_share_directory('robbit_bringup'), 'config', 'robbit.yaml')
        return yaml.safe_load(path.read_text()) or {}
    except (LookupError, OSError, ImportError):
        return {}


if __name__ == '__main__':
    sys.exit(main())
