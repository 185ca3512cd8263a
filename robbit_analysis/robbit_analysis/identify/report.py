"""What robbit-identify writes: identification.json, identified.yaml, plots, the screen summary.

ROS-free (matplotlib with the Agg backend for the plots).
"""

from __future__ import annotations

import copy
import datetime
import json
import math
import pathlib

import numpy as np
import yaml

from .brake_delay import TRAVEL
from .fit import Result
from .model import LATENCY, N_LOCAL

# robbit_common.robot's motor-side torque constant is what motor_driver converts torque with
# (its declared default); the torque gain relates the fitted one to it (docs/fidelity.md).


def torque_gain(result: Result, recs) -> dict | None:
    """Flywheel torque per unit of brake_trigger's ``torque`` [1]: k_T(fit) · gear / k_T(driver)
    for torque_reference 'motor' (the driver sends torque / k_T(driver)), k_T(fit) / k_T(driver)
    for 'flywheel'; 1 and 2.4 are the two readings of docs/fidelity.md."""
    e = result.parameters.get('epos2.torque_constant')
    if e is None or e.ci95 is None:
        return None
    from robbit_common import robot

    from .recording import node_parameters

    config = recs[0].config
    driver = node_parameters(config, 'motor_driver')
    trigger = node_parameters(config, 'brake_trigger')
    kt_driver = float(driver.get('torque_constant', robot.TORQUE_CONSTANT))
    gear = float(driver.get('gear_ratio', robot.GEAR_RATIO))
    reference = trigger.get('torque_reference', driver.get('torque_reference', 'motor'))
    factor = gear / kt_driver if reference == 'motor' else 1.0 / kt_driver
    return {
        'estimate': e.estimate * factor,
        'ci95': [e.ci95[0] * factor, e.ci95[1] * factor],
        'torque_reference': reference,
        'meaning': 'flywheel torque per unit of the torque brake_trigger commands: 2.4 is the '
        'motor-side reading (docs/fidelity.md), 1 the flywheel-side one',
    }


def _jsonable(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.floating | np.integer):
        return _jsonable(value.item())
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    return value


def report_dict(result: Result, recs, command: str = '') -> dict:
    """identification.json's content (docs/identification.md, "Reading the report")."""
    params = {}
    for name, e in result.parameters.items():
        params[name] = {
            'estimate': e.estimate,
            'ci95': list(e.ci95) if e.ci95 is not None else None,
            'identifiable': e.identifiable,
            'fixed': e.fixed,
            'start': e.start,
            'unit': e.unit,
        }
        if e.ci95_classic is not None:
            params[name]['ci95_white_noise'] = list(e.ci95_classic)
        if e.note:
            params[name]['note'] = e.note
    derived = {}
    if result.brake is not None:
        b = result.brake
        derived['servo_travel_time'] = {
            'estimate': b.travel,
            'ci95': list(b.ci95),
            'unit': 's',
            'method': b.method,
            'brakes': b.brakes,
            'link_delay_assumed': b.apply,
            'frame_period': b.frame_period,
            'frame_phase': b.frame_phase,
        }
    gain = torque_gain(result, recs)
    if gain is not None:
        derived['torque_gain'] = gain
    corr = result.correlation
    return _jsonable(
        {
            'parameters': params,
            'residual_rms': {
                'x': result.residual_rms['x'],
                'y': result.residual_rms['y'],
                'phi': result.residual_rms['phi'],
                'theta': result.residual_rms['theta'],
                'units': {'x': 'm', 'y': 'm', 'phi': 'rad', 'theta': 'rad'},
            },
            'hops_used': result.hops_used,
            'bags': [r.source for r in recs],
            'derived': derived,
            'not_identifiable': [
                {k: c[k] for k in ('parameters', 'direction', 'held', 'text')}
                for c in result.combinations
            ],
            'correlation': {
                'parameters': result.correlated,
                'matrix': corr.tolist() if corr is not None else [],
            },
            'fit': {
                'hops_found': result.hops_found,
                'segments': result.segments_used,
                'segments_left_out': result.segments_left_out,
                'seconds': result.seconds,
                'residual_dof': result.dof,
                's2': result.s2,
                'friction_demand': result.friction_demand,
                'slipping_pieces': result.slip_pieces,
                'inputs': result.model.seg.input_source,
                'poses': [r.pose_source for r in recs],
                'mocap_offset': [r.mocap_offset for r in recs],
                'stages': result.stages,
            },
            'command': command,
            'created': datetime.datetime.now(datetime.UTC).isoformat(timespec='seconds'),
        }
    )


def identified_config(result: Result, base: dict) -> dict:
    """A parameter file for robbit-stack --config / robbit-sweep --config: ``base`` with
    sim_node's fitted estimates (and mocap_node's stamp latency when it is not ~0)."""
    config = copy.deepcopy(base)
    sim = config.setdefault('/robbit/sim_node', {}).setdefault('ros__parameters', {})
    for name, e in result.parameters.items():
        if e.fixed or not e.identifiable or e.ci95 is None or name == LATENCY:
            continue
        section, key = name.split('.', 1)
        sim.setdefault(section, {})[key] = float(e.estimate)
    lat = result.parameters.get(LATENCY)
    if lat is not None and lat.ci95 is not None and lat.ci95[0] > 0.0005:
        mocap = config.setdefault('/robbit/mocap_node', {}).setdefault('ros__parameters', {})
        mocap['stamp'] = 'publication'
        mocap['latency'] = float(lat.estimate)
    return config


def write_yaml(path: pathlib.Path, config: dict, result: Result, recs) -> None:
    lines = [
        '# Written by robbit-identify: sim_node (and mocap_node) parameters fitted to',
        *(f'#   {r.source}' for r in recs),
        '# The rest is the configuration the fit started from. Run the fitted robot with',
        f'#   robbit-stack --config {path}',
        '# Estimates (95 % interval):',
    ]
    for name, e in result.parameters.items():
        if e.ci95 is not None and not e.fixed:
            lines.append(f'#   {name} = {e.estimate:.6g} [{e.ci95[0]:.6g}, {e.ci95[1]:.6g}]')
    path.write_text('\n'.join(lines) + '\n' + yaml.safe_dump(config, sort_keys=False))


def summary_lines(result: Result, recs) -> list[str]:
    """The table printed on screen."""
    out = [
        f'identified from {result.hops_used} hops ({result.segments_used} segments, '
        f'{result.segments_left_out} left out) of {", ".join(r.name for r in recs)} in '
        f'{result.seconds:.1f} s; residual RMS x {result.residual_rms["x"] * 1e3:.3f} mm, '
        f'y {result.residual_rms["y"] * 1e3:.3f} mm, phi {result.residual_rms["phi"] * 1e3:.2f} '
        f'mrad, theta {result.residual_rms["theta"] * 1e3:.2f} mrad',
        f'  {"parameter":28s} {"start":>11s} {"estimate":>11s} {"95 % interval":>25s}  change',
    ]
    for name, e in result.parameters.items():
        if e.fixed:
            continue
        if e.ci95 is None:
            out.append(
                f'  {name:28s} {e.start:11.5g} {"-":>11s} {"not identifiable":>25s}  {e.note}'
            )
            continue
        if name == LATENCY:
            change = f'{(e.estimate - e.start) * 1e3:+.2f} ms'
        else:
            change = f'{100 * (e.estimate / e.start - 1):+.2f} %' if e.start else ''
        ci = f'[{e.ci95[0]:.5g}, {e.ci95[1]:.5g}]'
        out.append(f'  {name:28s} {e.start:11.5g} {e.estimate:11.5g} {ci:>25s}  {change}')
    if result.brake is not None:
        b = result.brake
        out.append(
            f'  servo travel time {b.travel * 1e3:.2f} ms [{b.ci95[0] * 1e3:.2f}, '
            f'{b.ci95[1] * 1e3:.2f}] from {b.brakes} brakes ({b.method})'
        )
    gain = torque_gain(result, recs)
    if gain is not None:
        out.append(
            f'  torque gain {gain["estimate"]:.3f} [{gain["ci95"][0]:.3f}, {gain["ci95"][1]:.3f}] '
            f'flywheel N*m per commanded N*m (2.4: motor-side reading, 1: flywheel-side)'
        )
    fixed = [n for n, e in result.parameters.items() if e.fixed]
    if fixed:
        out.append('  held at the configuration: ' + ', '.join(fixed))
    return out


# -- plots -----------------------------------------------------------------------------------


def _window(model, start_local, seconds: float = 1.0):
    """Segments of the first `seconds` of the best-covered stretch (consecutive segments)."""
    seg = model.seg
    t0 = seg.t0
    first = int(np.argmin(np.abs(t0 - (t0[0] + 0.3 * (t0[-1] - t0[0])))))
    pick = [k for k in range(first, seg.n) if t0[k] < t0[first] + seconds]
    return pick


def plot_hops(path: pathlib.Path, result: Result, before: tuple) -> None:
    """Measured vs simulated x, φ and ω_rel over about a second of hops, before and after."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    model = result.model
    seg = model.seg
    pick = _window(model, result.start_local)
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    after = model.simulate(result.values, result.local)
    for label, (pose, enc, _info), style in (
        ('before the fit (configuration)', before, dict(color='0.55', ls='--', lw=1.0)),
        ('after the fit', after, dict(color='C3', lw=1.3)),
    ):
        for i, k in enumerate(pick):
            sl = seg.pose_slice(k)
            t = seg.t0[k] + seg.pose_t[sl]
            kw = dict(style, label=label if i == 0 else None)
            axes[0].plot(t, pose[0, sl], **kw)
            axes[1].plot(t, pose[2, sl], **kw)
            es = seg.enc_slice(k)
            te = seg.t0[k] + seg.enc_step[es] * model.dt
            if len(te) > 2:
                w = np.diff(enc[es]) / np.diff(te)
                axes[2].plot(0.5 * (te[1:] + te[:-1]), w, **kw)
    for i, k in enumerate(pick):
        sl = seg.pose_slice(k)
        t = seg.t0[k] + seg.pose_t[sl]
        kw = dict(color='k', s=4, label='measured (mocap / encoder)' if i == 0 else None)
        axes[0].scatter(t, seg.pose[0, sl], **kw)
        axes[1].scatter(t, seg.pose[2, sl], **kw)
        es = seg.enc_slice(k)
        te = seg.t0[k] + seg.enc_step[es] * model.dt
        if len(te) > 2:
            w = np.diff(seg.enc_theta[es]) / np.diff(te)
            axes[2].scatter(0.5 * (te[1:] + te[:-1]), w, **kw)
        for ax in axes:
            ax.axvline(seg.t0[k], color='0.85', lw=0.6, zorder=0)
    axes[0].set_ylabel('x [m]')
    axes[1].set_ylabel('φ [rad]')
    axes[2].set_ylabel('ω_rel [rad/s]')
    axes[2].set_xlabel('time [s] (grey lines: segment starts; each starts from its own state)')
    axes[0].legend(loc='upper left', fontsize=8)
    axes[0].set_title('Hops re-simulated segment by segment: measured vs model')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_residuals(path: pathlib.Path, result: Result, before_r: np.ndarray) -> None:
    """Residuals per channel after the fit (and their spread before), over time and as
    histograms."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    model = result.model
    r_after = model.residual(result.values, result.local) * model.sigma[model.channel]
    r_before = before_r * model.sigma[model.channel]
    seg = model.seg
    times = np.concatenate(
        [
            np.concatenate(
                (
                    np.repeat(seg.t0[k] + seg.pose_t[seg.pose_slice(k)], 3),
                    seg.t0[k] + seg.enc_step[seg.enc_slice(k)] * model.dt,
                )
            )[model._layout(np.array([k]))['perm']]
            for k in range(seg.n)
        ]
    )
    names = (('x', 1e3, 'mm'), ('y', 1e3, 'mm'), ('φ', 1e3, 'mrad'), ('θ (encoder)', 1e3, 'mrad'))
    fig, axes = plt.subplots(4, 2, figsize=(11, 9), gridspec_kw={'width_ratios': (3, 1)})
    for c, (name, scale, unit) in enumerate(names):
        sel = model.channel == c
        axes[c, 0].plot(times[sel], r_after[sel] * scale, '.', ms=1.5, color='C0')
        axes[c, 0].set_ylabel(f'{name} [{unit}]')
        lim = np.percentile(np.abs(r_before[sel] * scale), 99) if sel.any() else 1.0
        bins = np.linspace(-lim, lim, 60)
        axes[c, 1].hist(r_before[sel] * scale, bins, color='0.7', label='before')
        axes[c, 1].hist(r_after[sel] * scale, bins, color='C0', alpha=0.8, label='after')
        rms = np.sqrt(np.mean(r_after[sel] ** 2)) * scale if sel.any() else 0.0
        axes[c, 1].set_title(f'RMS after {rms:.3g} {unit}', fontsize=8)
    axes[0, 1].legend(fontsize=7)
    axes[3, 0].set_xlabel('time [s]')
    fig.suptitle('Residuals after the fit (model − measured); histograms before and after')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_correlation(path: pathlib.Path, result: Result) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    corr = result.correlation
    names = result.correlated
    if corr is None or not len(names):
        return
    fig, ax = plt.subplots(figsize=(1.2 * len(names) + 3, 1.0 * len(names) + 2))
    im = ax.imshow(corr, vmin=-1, vmax=1, cmap='RdBu_r')
    ax.set_xticks(range(len(names)), [n.split('.', 1)[-1] for n in names], rotation=40, ha='right')
    ax.set_yticks(range(len(names)), [n.split('.', 1)[-1] for n in names])
    for i in range(len(names)):
        for j in range(len(names)):
            ax.text(j, i, f'{corr[i, j]:.2f}', ha='center', va='center', fontsize=8)
    fig.colorbar(im, ax=ax, shrink=0.8)
    ax.set_title('Correlation of the estimates')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_all(out: pathlib.Path, result: Result, recs, base_config: dict, before, before_r,
              plots: bool = True, command: str = '') -> list[pathlib.Path]:  # fmt: skip
    """Every output file; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    files = [out / 'identification.json', out / 'identified.yaml']
    files[0].write_text(json.dumps(report_dict(result, recs, command), indent=2))
    write_yaml(files[1], identified_config(result, base_config), result, recs)
    if plots:
        for name, fn in (
            ('hops.png', lambda p: plot_hops(p, result, before)),
            ('residuals.png', lambda p: plot_residuals(p, result, before_r)),
            ('correlation.png', lambda p: plot_correlation(p, result)),
        ):
            fn(out / name)
            if (out / name).exists():
                files.append(out / name)
    _ = (TRAVEL, N_LOCAL)
    return files
