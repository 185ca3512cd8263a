"""The compiled time-stepper against the numpy reference, and its cache in a read-only install.

test_physics.py runs the physics tests on both backends; here random controls (torque and
brake sequences, random states, both brake models) must give the same brake steps and contact
steps and the same states to round-off, step by step and through `run`.
"""

import os
from pathlib import Path
import shutil
import stat
import subprocess
import sys

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

import robbit_sim
from robbit_sim.physics import RobotParams, Simulator

controls = st.lists(
    st.tuples(st.floats(-0.4, 0.4), st.booleans(), st.integers(1, 400)), min_size=1, max_size=12
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    brake_model=st.sampled_from(['ideal', 'servo']),
    friction=st.sampled_from([0.0, 0.3, 1.0, 4.0]),
    travel=st.sampled_from([0.0, 0.004, 0.057]),
    seed=st.integers(0, 2**31),
    script=controls,
)
def test_random_controls_give_the_same_steps_and_states(
    brake_model, friction, travel, seed, script
):
    p = RobotParams(brake_model=brake_model, friction=friction, servo_travel_time=travel)
    n = 4
    rng = np.random.default_rng(seed)
    q = np.zeros((n, 4))
    q[:, 2] = rng.uniform(-2, 2, n)
    q[:, 1] = p.radius - p.eccentricity * np.cos(q[:, 2]) + rng.uniform(-1e-4, 0.05, n)
    u = rng.normal(0, 1, (n, 4)) * [1, 1, 4, 40]
    ref = Simulator(p, n, backend='numpy')
    fast = Simulator(p, n, backend='numba')
    held = Simulator(p, n, backend='numba')
    for sim in (ref, fast, held):
        sim.set_state(q, u)
    for torque, brake, steps in script:
        torques = torque * rng.uniform(0.5, 1.0, n)
        brakes = np.array([brake, not brake, brake, brake])
        for _ in range(steps):
            a = ref.step(torques, brakes)
            b = fast.step(torques, brakes)
            assert np.array_equal(a.brake_locked, b.brake_locked)
            assert np.array_equal(a.in_contact, b.in_contact)
            np.testing.assert_allclose(b.lock_impulse, a.lock_impulse, rtol=1e-9, atol=1e-12)
        held.run(steps, torques, brakes)
        np.testing.assert_allclose(fast.q, ref.q, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fast.u, ref.u, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(held.q, fast.q)
        np.testing.assert_array_equal(held.u, fast.u)
        np.testing.assert_array_equal(fast.plate_closed, ref.plate_closed)
    assert fast.t == ref.t == held.t
    assert fast.solver_fallbacks == ref.solver_fallbacks


def _read_only_runner(site):
    """argv prefix that runs a command with `site` read-only, or None if not possible here.

    As root, file modes do not stop writes, so a read-only bind mount in a private mount
    namespace (unshare -m) stands in for a read-only install; other users get chmod.
    """
    if os.geteuid() != 0:
        for root, dirs, files in os.walk(site):
            for name in dirs + files:
                path = Path(root) / name
                path.chmod(path.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
        site.chmod(0o555)
        return []
    unshare = shutil.which('unshare')
    if unshare is None:
        return None
    mount = f'mount --bind {site} {site} && mount -o remount,bind,ro {site} {site}'
    probe = subprocess.run(
        [unshare, '-m', 'sh', '-c', f'{mount} && ! touch {site}/probe 2>/dev/null'],
        capture_output=True,
    )
    if probe.returncode != 0:
        return None
    return [unshare, '-m', 'sh', '-c', f'{mount} && exec "$0" "$@"']


def test_cache_works_from_a_read_only_install(tmp_path):
    """A copy of robbit_sim in a read-only directory: the kernels cache under the user cache
    dir (XDG_CACHE_HOME/robbit/numba), and a second process loads them without compiling."""
    src = Path(robbit_sim.__file__).resolve().parent
    site = tmp_path / 'site'
    shutil.copytree(src, site / 'robbit_sim', ignore=shutil.ignore_patterns('__pycache__'))
    runner = _read_only_runner(site)
    if runner is None:
        pytest.skip('cannot make a read-only directory here (root without unshare -m)')
    cache_home = tmp_path / 'cache'
    env = {k: v for k, v in os.environ.items() if k != 'NUMBA_CACHE_DIR'}
    env['PYTHONPATH'] = f'{site}{os.pathsep}{env.get("PYTHONPATH", "")}'
    env['XDG_CACHE_HOME'] = str(cache_home)
    script = (
        'import os\n'
        'import robbit_sim\n'
        'from robbit_sim.physics import Simulator, RobotParams, compiled\n'
        f'assert robbit_sim.__file__.startswith({str(site)!r}), robbit_sim.__file__\n'
        'sim = Simulator(RobotParams(), 2)\n'
        'sim.run(100, 0.1, False)\n'
        'hits = sum(compiled.run_hold.stats.cache_hits.values())\n'
        'print(os.environ.get("NUMBA_CACHE_DIR"), hits)\n'
    )
    try:
        runs = [
            subprocess.run(
                [*runner, sys.executable, '-c', script],
                env=env,
                cwd=tmp_path,  # `cd robbit_sim && pytest test`: the source tree is in the cwd
                capture_output=True,
                text=True,
                check=True,
            ).stdout.split()
            for _ in range(2)
        ]
    finally:
        for root, dirs, _files in os.walk(site):
            for name in dirs:
                (Path(root) / name).chmod(0o755)
        site.chmod(0o755)
    expected_dir = str(cache_home / 'robbit' / 'numba')
    assert runs[0][0] == runs[1][0] == expected_dir
    assert list(Path(expected_dir).rglob('*.nbi')), 'no index written to the user cache'
    assert runs[0][1] == '0'  # the first start compiled
    assert runs[1][1] == '1'  # the second loaded it from the cache
    assert not list(site.rglob('*.nbi'))
