"""What every benchmark section shares: the machine line and the default settings."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np

from adhesion_sensor.core.parameters import config_path, load_params_file, settings_from


def machine() -> str:
    """One line describing this machine."""
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{platform.node()}: {os.cpu_count()} cores, {cpu}, Python "
            f"{platform.python_version()}, numpy {np.__version__}, numba "
            f"{_version('numba')}, {platform.platform()}")


def _version(package: str) -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version(package)
    except PackageNotFoundError:
        return "absent"


def settings_for(estimator: str):
    params = load_params_file(config_path("observer.yaml"))
    params["estimator"] = estimator
    return settings_from(params)
