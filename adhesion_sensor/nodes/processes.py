"""Starting and stopping node processes on a private, loopback-only DDS domain.

Used by the demo, the benchmarks and the tests: every run gets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and its own ROS_DOMAIN_ID unless the user set them.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path


def private_domain_id() -> int:
    """A domain id in 1..100 derived from this process id (parallel runs differ)."""
    return 1 + os.getpid() % 100


def ros_env(base: dict | None = None) -> dict:
    """The environment with DDS kept on loopback and a private domain, user values kept."""
    env = dict(os.environ if base is None else base)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("ROS_DOMAIN_ID", str(private_domain_id()))
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def executable(name: str) -> str:
    """Path of a console script of this environment (beside the interpreter)."""
    candidate = Path(sys.executable).parent / name
    return str(candidate) if candidate.exists() else name


def start(args: list[str], log: Path, env: dict | None = None,
          cwd: Path | None = None) -> subprocess.Popen:
    """Start a process in its own process group (in ``cwd``), output to ``log``."""
    handle = log.open("w")
    return subprocess.Popen(args, stdout=handle, stderr=subprocess.STDOUT,
                            env=env or ros_env(), start_new_session=True, cwd=cwd)


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT the process group, then SIGKILL if it does not end; returns the exit code."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return proc.wait()
