"""An installed copy starts in seconds: ``setup.py install`` (what ``colcon build`` runs for an
ament_python package) compiles the installed kernels into numba's cache
(``tools/warm_up.py``), and the installed observer then opens its endpoints within 10 s."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time

import pytest
from nodes_util import ros_env, start, stop

from adhesion_sensor.core.paths import SOURCE_ROOT

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: what the package's install needs of the source tree
SOURCES = ("adhesion_sensor", "adhesion_sim", "config", "launch", "resource", "setup.py",
           "setup.cfg", "package.xml", "pyproject.toml")
#: the first start of an installed observer, to its endpoints [s] (issue bar)
START_BAR = 10.0


def test_an_installed_observer_starts_within_seconds(tmp_path):
    source = tmp_path / "src"
    source.mkdir()
    for name in SOURCES:
        path = SOURCE_ROOT / name
        if path.is_dir():
            shutil.copytree(path, source / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(path, source / name)
    prefix, build = tmp_path / "install", tmp_path / "build"
    build.mkdir()
    env = ros_env()
    env.pop("PYTHONPATH", None)
    done = subprocess.run(
        [sys.executable, "setup.py", "egg_info", "--egg-base", str(build), "build",
         "--build-base", str(build / "build"), "install", "--prefix", str(prefix),
         "--record", str(tmp_path / "record.txt"), "--single-version-externally-managed"],
        cwd=source, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    packages = next(prefix.glob("lib/python*/site-packages"))
    assert f"kernels of {packages / 'adhesion_sensor'}" in done.stdout, done.stdout[-2000:]
    assert list((packages / "adhesion_sensor" / "core" / "kernels").glob("__pycache__/*.nbi"))
    env["PYTHONPATH"] = str(packages)
    log = tmp_path / "observer.log"
    t0 = time.monotonic()
    proc = start([str(prefix / "lib" / "adhesion_sensor" / "adhesion_observer"), "--ros-args",
                  "--params-file", str(prefix / "share/adhesion_sensor/config/observer.yaml")],
                 log, env)
    try:
        while "observing" not in log.read_text() and proc.poll() is None and \
                time.monotonic() - t0 < 120.0:
            time.sleep(0.05)
        elapsed = time.monotonic() - t0
        assert "observing" in log.read_text(), log.read_text()[-3000:]
        assert str(packages) in subprocess.run(
            [sys.executable, "-c", "import adhesion_sensor; print(adhesion_sensor.__file__)"],
            env=env, capture_output=True, text=True, cwd=tmp_path).stdout
        assert elapsed < START_BAR, f"first start took {elapsed:.1f} s"
    finally:
        stop(proc)
