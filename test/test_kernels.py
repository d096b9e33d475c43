"""The compiled kernels (issue #5): the same results as their plain-Python source, and the
per-sample path (node) equal to the block path (replay, sweeps)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from adhesion_sensor.core import kernels as kn
from adhesion_sensor.core.estimator import AdhesionEstimator
from adhesion_sensor.io.bagio import JOINT_STATES_TOPIC, read_joint_states

SCENARIO = "ramp_past_peak"


def bag_arrays(bag, seconds=11.0):
    """(theta, torque, dt) of shape (m, n) from the first ``seconds`` of a shipped bag."""
    stamps, theta, torque = [], [], []
    for item in read_joint_states(bag, JOINT_STATES_TOPIC):
        msg = item.message
        if stamps and msg.stamp - stamps[0] > seconds:
            break
        stamps.append(msg.stamp)
        theta.append(np.asarray(msg.position, float))
        torque.append(np.asarray(msg.effort, float))
    theta, torque = np.array(theta), np.array(torque)
    dt = np.diff(np.array(stamps), prepend=stamps[0] - 1e-3)[:, None] * np.ones(theta.shape[1])
    return theta, torque, dt


def run_block(settings, bag) -> np.ndarray:
    theta, torque, dt = bag_arrays(bag)
    est = AdhesionEstimator(settings.estimator, theta.shape[1], settings.nominal_period)
    return est.run(theta, torque, dt)


@pytest.mark.ros
@pytest.mark.skipif(not kn.COMPILED, reason="numba not installed: nothing to compare")
@pytest.mark.parametrize("name", ["smo", "smo_implicit"])
def test_compiled_equals_plain_python(bags, settings, params_file, tmp_path, name):
    from dataclasses import replace
    settings = replace(settings, estimator=replace(settings.estimator, estimator=name))
    compiled = run_block(settings, bags / SCENARIO)
    assert compiled[:, kn.PEAK].any(), "the comparison covers a raised flag"
    code = ("import sys, numpy as np; sys.path.insert(0, sys.argv[1]); "
            "from test_kernels import run_block; from adhesion_sensor.core import kernels; "
            "from adhesion_sensor.core.parameters import load_params_file, settings_from; "
            "assert not kernels.COMPILED; "
            "p = load_params_file(sys.argv[2]); p['estimator'] = sys.argv[5]; "
            "np.save(sys.argv[4], run_block(settings_from(p), sys.argv[3]))")
    out = tmp_path / "python.npy"
    subprocess.run([sys.executable, "-c", code, str(bags.parent.parent), str(params_file),
                    str(bags / SCENARIO), str(out), name], check=True,
                   env={**os.environ, "ADHESION_NO_JIT": "1"})
    python = np.load(out)
    np.testing.assert_allclose(compiled, python, rtol=1e-12, atol=1e-12)
    assert np.array_equal(compiled[:, kn.PEAK], python[:, kn.PEAK])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["smo", "smo_implicit", "kalman"])
def test_step_equals_block(bags, settings, name):
    """Sample for sample, with a stuck encoder from 9.5 s on (divergence reset) as well."""
    from dataclasses import replace
    config = replace(settings.estimator, estimator=name)
    theta, torque, dt = bag_arrays(bags / SCENARIO)
    theta[9500:] = theta[9500] + 50.0

    def estimator():
        return AdhesionEstimator(config, theta.shape[1], settings.nominal_period, 50)

    block = estimator().run(theta, torque, dt)
    assert block[:, kn.PEAK].any()
    assert block[9500:, kn.DIVERGED].sum() >= 1 and not block[:9500, kn.DIVERGED].any()
    single = estimator()
    for k in range(len(theta)):
        out = single.step(theta[k], torque[k], dt[k])
        assert np.array_equal(out.estimate.mu, block[k, kn.MU])
        assert np.array_equal(out.estimate.mu_dot, block[k, kn.MU_DOT])
        assert np.array_equal(out.peak, block[k, kn.PEAK] == 1.0)
        assert np.array_equal(out.valid, block[k, kn.CONVERGED] == 1.0)
        assert np.array_equal(out.diverged, block[k, kn.DIVERGED] == 1.0)


CALLEE = "from adhesion_sensor.core.kernels import jit\n\n\n@jit\ndef value():\n    return {}\n"
CALLER = """import callee
from adhesion_sensor.core.kernels import jit, jit_calling  # noqa: F401


@{decorator}
def twice():
    return 2.0 * callee.value()
"""


def cached_twice(folder, callee_value: float, decorator: str) -> str:
    """Write callee.py returning ``callee_value`` (caller.py once), run caller.twice() in a
    fresh process with numba's cache in ``folder``; its output."""
    (folder / "callee.py").write_text(CALLEE.format(callee_value))
    if not (folder / "caller.py").exists():
        (folder / "caller.py").write_text(CALLER.format(decorator=decorator))
    env = dict(os.environ, PYTHONPATH=f"{folder}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
               NUMBA_CACHE_DIR=str(folder / "cache"))
    return subprocess.run([sys.executable, "-c", "import caller; print(caller.twice())"],
                          env=env, capture_output=True, text=True, check=True).stdout.strip()


@pytest.mark.ros
@pytest.mark.skipif(not kn.COMPILED, reason="numba not installed or ADHESION_NO_JIT set")
def test_a_cached_caller_runs_its_callees_as_they_are_now(tmp_path):
    """numba keys a cache by the caller's own file: a plain ``jit`` caller keeps the callee it
    was compiled with after the callee's file changes; ``jit_calling`` (the node's message
    lane, the plant kernels) compiles it again."""
    plain, fresh = tmp_path / "plain", tmp_path / "fresh"
    for folder in (plain, fresh):
        folder.mkdir()
    assert cached_twice(plain, 1.0, "jit") == "2.0"
    assert cached_twice(plain, 3.0, "jit") == "2.0", "numba no longer serves a stale caller"
    caller = "jit_calling(callee)"
    assert cached_twice(fresh, 1.0, caller) == "2.0"
    assert cached_twice(fresh, 3.0, caller) == "6.0"
    assert cached_twice(fresh, 3.0, caller) == "6.0"
