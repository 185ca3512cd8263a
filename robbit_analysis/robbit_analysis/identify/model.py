"""The fitted model: sim_node's physics re-run over every segment, residuals and Jacobian.

ROS-free. Global parameters are sim_node's own (``physics.body_inertia``,
``epos2.torque_constant``, ...) plus ``mocap_node.latency`` (how late the pose stamps are behind
the motion they show). Each segment has up to 10 local parameters: its initial state, the
shift of its lock instant from the encoder's estimate and the delay of its touchdown within
the physics step it falls in. A segment that starts in flight has the
whole state (x, y, φ, ẋ, ẏ, φ̇, θ, θ̇); one that starts on the ground rolls without slipping,
so its state is (x, φ, φ̇, θ, θ̇) and the depth of the contact below the rolling height (the
sim's stance sinks a few µm per step), ẋ and ẏ following from the rolling (σ_y φ̇, −σ_x φ̇): a
free ẋ there would start the segment sliding, a slide the data never showed. The first, rough
phase of a fit uses the whole state everywhere (`Model.use_rolling`).

One call of the compiled kernel (`robbit_sim.physics.compiled.shoot_segments`) runs every
segment; the Jacobian's columns come from one more call on a batch in which every robot is one
segment under one perturbation (forward differences), nseg × (1 + 10 + G) robots at most (a
segment's unused locals are left out), split over the cores by threads (the kernel releases
the GIL).

Residuals of a segment: its poses' (x, y, φ) interleaved, then the encoder's θ at each sample,
each divided by its channel's noise level (`Model.sigma`, re-estimated by the fit).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
import os

import numpy as np

from robbit_sim.physics import RobotParams
from robbit_sim.physics import compiled as k
from robbit_sim.sim_params import robot_params_from

from .hops import Segments

LATENCY = 'mocap_node.latency'
CHANNELS = ('x', 'y', 'phi', 'theta')
LOCAL_NAMES = (
    'x', 'y', 'phi', 'x_dot', 'y_dot', 'phi_dot', 'theta', 'theta_dot', 'lock_shift',
    'touchdown_delay',
)  # fmt: skip
N_LOCAL = len(LOCAL_NAMES)
STANCE_UNUSED = (3, 4)  # a rolling stance's ẋ, ẏ follow from its φ̇ ('y' is the contact depth)
LOCK_SHIFT = 8
TOUCHDOWN = 9
# Finite-difference steps of the local parameters [m, rad, m/s, rad/s, s, s].
LOCAL_STEP = np.array([2e-5, 2e-5, 2e-4, 2e-4, 2e-4, 2e-3, 2e-4, 2e-3, 2e-6, 2e-6])


@dataclass(frozen=True)
class ParamInfo:
    """How a fittable parameter enters the model."""

    name: str
    unit: str
    kind: str  # 'physics' (RobotParams field), 'epos2', 'latency'
    low: float
    high: float
    step: float  # finite-difference step: relative, or absolute for 'latency'
    text: str


FITTABLE = {
    p.name: p
    for p in (
        ParamInfo('physics.body_inertia', 'kg*m^2', 'physics', 1e-6, 1.0, 2e-4, 'body inertia'),
        ParamInfo(
            'physics.flywheel_inertia', 'kg*m^2', 'physics', 1e-6, 1.0, 2e-4, 'flywheel inertia'
        ),
        ParamInfo('physics.eccentricity', 'm', 'physics', 1e-3, 1.0, 2e-4, 'CoM eccentricity'),
        ParamInfo('physics.friction', '1', 'physics', 0.02, 5.0, 5e-3, 'friction coefficient'),
        ParamInfo('physics.radius', 'm', 'physics', 1e-2, 2.0, 2e-4, 'disc radius'),
        ParamInfo('physics.body_mass', 'kg', 'physics', 1e-2, 50.0, 2e-4, 'body mass'),
        ParamInfo('physics.flywheel_mass', 'kg', 'physics', 1e-2, 50.0, 2e-4, 'flywheel mass'),
        ParamInfo('physics.gravity', 'm/s^2', 'physics', 1.0, 30.0, 2e-4, 'gravity'),
        ParamInfo(
            'epos2.torque_constant', 'N*m/A', 'epos2', 1e-4, 10.0, 2e-4, 'motor torque constant'
        ),
        ParamInfo(LATENCY, 's', 'latency', -0.05, 0.1, 2e-4, 'mocap stamp latency'),
    )
}


@dataclass
class Blocks:
    """Residual r (all segments, concatenated) and its Jacobian in blocks: per segment k the
    rows res_off[k]:res_off[k+1], local columns JL[k] (m_k, 9) and global columns JG[k]."""

    r: np.ndarray
    JL: list
    JG: list
    info: np.ndarray  # the base run's kernel info (3, nseg)


def _ranges(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Concatenated arange(s, s + n) for each (s, n), without a Python loop."""
    total = int(lengths.sum())
    if not total:
        return np.zeros(0, np.int64)
    offsets = np.repeat(np.cumsum(lengths) - lengths, lengths)
    return np.repeat(starts, lengths) + np.arange(total) - offsets


class Model:
    """Segments + the run's configuration: simulate, weighted residuals, block Jacobian."""

    def __init__(self, segments: Segments, sim: dict, fitted: list[str], values: dict) -> None:
        self.seg = segments
        self.sim = dict(sim)
        self.fitted = list(fitted)
        self.values = dict(values)
        base = robot_params_from(sim)
        if base.brake_model != 'ideal':
            raise ValueError(
                "the identification models the ideal brake (physics.brake_model 'ideal'); "
                f'this run used {base.brake_model!r}'
            )
        self.dt = base.dt
        self.period = float(sim['control_period'])
        self.steps_per_period = round(self.period / self.dt)
        self.sigma = np.array([5e-4, 5e-4, 3e-3, 2e-3])  # x, y [m], φ, θ [rad]
        s = segments
        self.n_seg = s.n
        self.n_pose = np.diff(s.pose_off)
        self.n_enc = np.diff(s.enc_off)
        self.res_len = 3 * self.n_pose + self.n_enc
        self.res_off = np.concatenate(([0], np.cumsum(self.res_len))).astype(np.int64)
        self.n_res = int(self.res_off[-1])
        self.workers = max(1, min(2, os.cpu_count() or 1))
        self._pool = ThreadPoolExecutor(self.workers) if self.workers > 1 else None
        self._layouts: dict = {}
        lay = self._layout(np.arange(self.n_seg))
        self.channel = lay['channel']
        pose_t = s.pose_t[lay['pose_idx']]
        enc_t = s.enc_step[lay['enc_idx']] * self.dt
        ref = np.array([self.reference_time(kk) for kk in range(self.n_seg)])
        raw_t = np.concatenate((np.repeat(pose_t, 3), enc_t))[lay['perm']]
        self.res_after_lock = raw_t - np.repeat(ref, self.res_len)
        self._mask = None
        self.set_horizon(None)
        self.rolling = np.zeros(self.n_seg, bool)
        self.use_rolling(False)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    # -- layout -------------------------------------------------------------------------------
    def _layout(self, seg: np.ndarray) -> dict:
        """Gather indices and the permutation that turns the kernel's outputs for robots
        ``seg`` (robot order) into the residual layout (per robot: poses, then θ)."""
        key = np.asarray(seg, np.int64).tobytes()
        if key in self._layouts:
            return self._layouts[key]
        s = self.seg
        n_pose, n_enc = self.n_pose[seg], self.n_enc[seg]
        pose_idx = _ranges(s.pose_off[seg], n_pose)
        enc_idx = _ranges(s.enc_off[seg], n_enc)
        total_pose = 3 * int(n_pose.sum())
        # robot r's residuals: its 3·n_pose pose values (from the pose part), then its θ
        pose_start = np.cumsum(3 * n_pose) - 3 * n_pose
        enc_start = total_pose + np.cumsum(n_enc) - n_enc
        starts = np.ravel(np.column_stack((pose_start, enc_start)))
        lengths = np.ravel(np.column_stack((3 * n_pose, n_enc)))
        perm = _ranges(starts, lengths)
        channel = np.concatenate(
            (np.tile([0, 1, 2], int(n_pose.sum())), np.full(int(n_enc.sum()), 3))
        )
        layout = {
            'pose_idx': pose_idx,
            'enc_idx': enc_idx,
            'perm': perm,
            'channel': channel[perm],
            'robot_off': np.concatenate(([0], np.cumsum(3 * n_pose + n_enc))).astype(np.int64),
            'seg_rows': _ranges(self.res_off[seg], self.res_len[seg]),
        }
        self._layouts[key] = layout
        return layout

    def reference_time(self, kk: int) -> float:
        """A segment's lock instant, or its start if it holds no lock [s from its start]."""
        seg = self.seg
        return (
            float(seg.lock_t[seg.lock_off[kk]]) if seg.lock_off[kk + 1] > seg.lock_off[kk] else 0.0
        )

    def set_horizon(self, horizon: float | None) -> None:
        """Fit only the data up to ``horizon`` s after each segment's lock (None: all).

        A segment's initial state is found on a short horizon first and the horizon grown:
        a hop amplifies a small error of the state, so the whole segment at once has many
        local minima."""
        self.horizon = horizon
        seg = self.seg
        if horizon is None:
            self._mask = None
            self._steps = seg.steps
        else:
            self._mask = (self.res_after_lock <= horizon).astype(float)
            ref = np.array([self.reference_time(kk) for kk in range(self.n_seg)])
            # simulate only as far as the horizon (plus a step for the interpolation)
            self._steps = np.minimum(
                seg.steps, np.ceil((ref + horizon) / self.dt).astype(np.int64) + 2
            )

    def use_rolling(self, on: bool) -> None:
        """Stances as rolling states (on), or every segment with the whole state (off)."""
        self.rolling = self.seg.stance.copy() if on else np.zeros(self.n_seg, bool)
        self.local_mask = np.ones((self.n_seg, N_LOCAL), bool)
        self.local_mask[np.ix_(self.rolling, STANCE_UNUSED)] = False
        self.local_mask[np.diff(self.seg.lock_off) == 0, LOCK_SHIFT] = False
        self.local_mask[~self.seg.landing, TOUCHDOWN] = False

    def clip_locals(self, local: np.ndarray) -> np.ndarray:
        """Local parameters inside their ranges (the touchdown delay within one step)."""
        local[:, TOUCHDOWN] = np.clip(local[:, TOUCHDOWN], 0.0, self.dt)
        return local

    def convert_locals(self, local: np.ndarray, values: dict, to_rolling: bool) -> np.ndarray:
        """The same initial states in the other parametrisation of the stance segments."""
        out = np.array(local, float)
        pick = np.flatnonzero(self.seg.stance)
        phi = out[pick, 2]
        sx, sy = self.robot_params(values).foot().support(np.sin(phi), np.cos(phi))
        if to_rolling:
            out[pick, 1] = out[pick, 1] + sy
            out[pick, 3] = 0.0
            out[pick, 4] = 0.0
        else:
            out[pick, 1] = out[pick, 1] - sy
            out[pick, 3] = sy * out[pick, 5]
            out[pick, 4] = -sx * out[pick, 5]
        return out

    # -- parameters -------------------------------------------------------------------------
    def robot_params(self, values: dict | None = None) -> RobotParams:
        physics = {n: v for n, v in self.sim.items() if n.startswith('physics.')}
        for name, value in (self.values if values is None else values).items():
            if name.startswith('physics.'):
                physics[name] = value
        return robot_params_from(physics)

    def _columns(self, values: dict):
        """(physics vector, device vector) of one parameter set."""
        params = self.robot_params(values)
        pp = k.physics_vector(params, params.foot())
        kt = values.get('epos2.torque_constant', self.sim['epos2.torque_constant'])
        dev = np.zeros(k.N_SEGMENT_DEV)
        dev[k.G_TORQUE_PER_MA] = kt * params.gear_ratio * 1e-3
        dev[k.G_TAU] = self.sim['epos2.current_time_constant']
        dev[k.G_SLEW] = self.sim['epos2.current_slew_rate']
        dev[k.G_MAX_RPM] = self.sim['epos2.max_speed_rpm']
        dev[k.G_GEAR] = params.gear_ratio
        return pp, dev

    # -- simulation -------------------------------------------------------------------------
    def _states(self, local, sets, pset, seg) -> np.ndarray:
        """(N_ROWS, n) kernel states from the local parameters (stances roll: module doc)."""
        n = len(seg)
        S = np.zeros((k.N_ROWS, n))
        S[k.X], S[k.Y], S[k.PHI] = local[:, 0], local[:, 1], local[:, 2]
        S[k.XD], S[k.YD], S[k.PHID] = local[:, 3], local[:, 4], local[:, 5]
        S[k.TH], S[k.THD] = local[:, 6], local[:, 7]
        rolling = self.rolling[seg]
        if rolling.any():
            for index, values in enumerate(sets):
                pick = np.flatnonzero(rolling & (pset == index))
                if not len(pick):
                    continue
                phi = local[pick, 2]
                sx, sy = self.robot_params(values).foot().support(np.sin(phi), np.cos(phi))
                S[k.Y, pick] = local[pick, 1] - sy
                S[k.XD, pick] = sy * local[pick, 5]
                S[k.YD, pick] = -sx * local[pick, 5]
        return S

    def run(self, local, sets: list[dict], pset, seg, latency, steps=None, final=None):
        """Simulate robots: segment seg[i] from local[i] (n, 10) under parameter set pset[i]
        (``steps``: per segment, instead of the model's; ``final``: an (N_ROWS, n) array that
        receives the end states); returns (pose out (3, Σ), enc out, info (3, n))."""
        s = self.seg
        cols = [self._columns(v) for v in sets]
        pp = np.ascontiguousarray(np.stack([c[0] for c in cols], axis=1))
        dev = np.ascontiguousarray(np.stack([c[1] for c in cols], axis=1))
        n = len(seg)
        pset = np.asarray(pset, np.int64)
        seg = np.asarray(seg, np.int64)
        S = self._states(local, sets, pset, seg)
        shift = np.ascontiguousarray(local[:, LOCK_SHIFT])
        touch = np.ascontiguousarray(np.clip(local[:, TOUCHDOWN], 0.0, self.dt))
        pose_off = np.concatenate(([0], np.cumsum(self.n_pose[seg]))).astype(np.int64)
        enc_off = np.concatenate(([0], np.cumsum(self.n_enc[seg]))).astype(np.int64)
        out_pose = np.zeros((3, int(pose_off[-1])))
        out_enc = np.zeros(int(enc_off[-1]))
        info = np.zeros((k.N_SEGMENT_INFO, n))
        latency = np.asarray(latency, float)
        steps = self._steps if steps is None else np.asarray(steps, np.int64)

        def call(bounds):
            k.shoot_segments(
                S, pp, dev, pset, seg, latency, shift, touch, bounds[0], bounds[1],
                self.steps_per_period, steps, s.current0, s.sp_off, s.setpoint, s.lock_off,
                s.lock_t, s.pose_off, s.pose_t, s.enc_off, s.enc_step, pose_off, out_pose,
                enc_off, out_enc, info,
            )  # fmt: skip

        if self._pool is None or n < 64:
            call((0, n))
        else:  # split by work (steps), not by count
            work = np.cumsum(steps[seg])
            cut = int(np.searchsorted(work, work[-1] / 2))
            list(self._pool.map(call, [(0, cut), (cut, n)]))
        if final is not None:
            final[:] = S
        return out_pose, out_enc, info

    def chained(self, values: dict, local: np.ndarray) -> np.ndarray:
        """Each segment's locals as the end of the segment before it (where the two are
        consecutive), in this model's parametrisation; the others' unchanged. A segment
        fitted well hands the next one a starting state better than the poses give."""
        s = self.seg
        n = self.n_seg
        nxt = np.arange(1, n)
        prev = nxt - 1
        same = (s.recording[nxt] == s.recording[prev]) & (s.t0[nxt] > s.t0[prev])
        span = np.rint((s.t0[nxt] - s.t0[prev]) / self.dt).astype(np.int64)
        ok = same & (span <= s.steps[prev])
        steps = self._steps.copy()
        steps[prev[ok]] = span[ok]
        final = np.zeros((k.N_ROWS, n))
        lat = np.full(n, float(values.get(LATENCY, 0.0)))
        self.run(local, [values], np.zeros(n, np.int64), np.arange(n), lat, steps, final)
        out = np.array(local, float)
        to = nxt[ok]
        src = prev[ok]
        out[to, 0], out[to, 1], out[to, 2] = final[k.X, src], final[k.Y, src], final[k.PHI, src]
        out[to, 3], out[to, 4], out[to, 5] = final[k.XD, src], final[k.YD, src], final[k.PHID, src]
        out[to, 6], out[to, 7] = final[k.TH, src], final[k.THD, src]
        rolling = to[self.rolling[to]]
        if len(rolling):
            phi = out[rolling, 2]
            _sx, sy = self.robot_params(values).foot().support(np.sin(phi), np.cos(phi))
            out[rolling, 1] = out[rolling, 1] + sy
            out[rolling, 3] = 0.0
            out[rolling, 4] = 0.0
        return out

    def _weighted(self, out_pose, out_enc, seg) -> np.ndarray:
        """Weighted residuals of robots ``seg`` in the residual layout (robot order)."""
        lay = self._layout(seg)
        s = self.seg
        w = 1.0 / self.sigma
        pose = (out_pose - s.pose[:, lay['pose_idx']]) * w[:3, None]
        enc = (out_enc - s.enc_theta[lay['enc_idx']]) * w[3]
        r = np.concatenate((pose.T.ravel(), enc))[lay['perm']]
        if self._mask is not None:
            r *= self._mask[lay['seg_rows']]
        return r

    def simulate(self, values: dict, local: np.ndarray):
        """The model at (values, local): (pose (3, Σ), θ, info) in the data's layout."""
        n = self.n_seg
        lat = np.full(n, float(values.get(LATENCY, 0.0)))
        return self.run(local, [values], np.zeros(n), np.arange(n), lat)

    def residual(self, values: dict, local: np.ndarray) -> np.ndarray:
        seg = np.arange(self.n_seg)
        out_pose, out_enc, _ = self.simulate(values, local)
        return self._weighted(out_pose, out_enc, seg)

    def blocks(self, values: dict, local: np.ndarray, fitted: list[str] | None = None) -> Blocks:
        """Residual and block Jacobian (derivatives per unit of each parameter, unscaled):
        forward differences, one robot per segment and parameter it has (a segment's unused
        locals get a zero column), all in one kernel batch."""
        fitted = self.fitted if fitted is None else fitted
        G = len(fitted)
        n = self.n_seg
        L = N_LOCAL
        # global parameter sets: the base, then one perturbed set per physics/device global
        sets = [values]
        g_set = np.zeros(G, np.int64)
        g_step = np.zeros(G)
        g_latency = np.zeros(G, bool)
        for gi, name in enumerate(fitted):
            info = FITTABLE[name]
            if info.kind == 'latency':
                g_step[gi] = info.step
                g_latency[gi] = True
            else:
                g_step[gi] = info.step * max(abs(values[name]), 1e-9)
                plus = dict(values)
                plus[name] += g_step[gi]
                sets.append(plus)
                g_set[gi] = len(sets) - 1
        cols = [
            np.concatenate((np.flatnonzero(self.local_mask[kk]), L + np.arange(G)))
            for kk in range(n)
        ]
        per = np.array([1 + len(c) for c in cols])
        seg = np.repeat(np.arange(n), per)
        first = np.concatenate(([0], np.cumsum(per)[:-1]))
        loc = np.repeat(local, per, axis=0)
        pset = np.zeros(len(seg), np.int64)
        lat0 = float(values.get(LATENCY, 0.0))
        lat = np.full(len(seg), lat0)
        col_all = np.concatenate(cols)
        robot = np.concatenate(
            [f + 1 + np.arange(len(c)) for f, c in zip(first, cols, strict=True)]
        )
        is_local = col_all < L
        loc[robot[is_local], col_all[is_local]] += LOCAL_STEP[col_all[is_local]]
        gcol = col_all[~is_local] - L
        grob = robot[~is_local]
        lat[grob[g_latency[gcol]]] += g_step[gcol[g_latency[gcol]]]
        pset[grob[~g_latency[gcol]]] = g_set[gcol[~g_latency[gcol]]]
        out_pose, out_enc, info = self.run(loc, sets, pset, seg, lat)
        r_all = self._weighted(out_pose, out_enc, seg)
        off = self._layout(seg)['robot_off']
        steps = np.concatenate((LOCAL_STEP, g_step))
        JL, JG = [], []
        base_parts = []
        for kk in range(n):
            m = self.res_len[kk]
            a = off[first[kk]]
            block = r_all[a : a + per[kk] * m].reshape(per[kk], m)
            base = block[0]
            base_parts.append(base)
            diff = (block[1:] - base) / steps[cols[kk]][:, None]
            J = np.zeros((m, L + G))
            J[:, cols[kk]] = diff.T
            JL.append(J[:, :L])
            JG.append(J[:, L:])
        return Blocks(np.concatenate(base_parts), JL, JG, info[:, first])
