"""What every benchmark section shares: the machine line and the default settings."""

from __future__ import annotations

import hashlib
import json
import os
import platform
from pathlib import Path

import numpy as np

from adhesion_sensor.core.parameters import (
    ObserverSettings,
    config_path,
    load_params_file,
    settings_from,
)


def scenario_key(data: dict) -> str:
    """A name for the drawn scenario ``data`` that changes with any of its values (12 hex
    digits of a SHA-256 of its sorted JSON): the benchmarks' caches keep runs under it."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()[:12]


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


#: Observer parameter errors of the benchmarks: (label, J_m factor, W factor) against the
#: simulated vehicle's.
PARAMETER_ERRORS = [("J_m -20 %", 0.8, 1.0), ("J_m +20 %", 1.2, 1.0), ("W -10 %", 1.0, 0.9),
                    ("W +10 %", 1.0, 1.1)]


def settings_for(estimator: str, inertia_factor: float = 1.0, load_factor: float = 1.0,
                 **given) -> ObserverSettings:
    """The shipped observer parameters (config/observer.yaml) with ``estimator``; the factors
    scale the observer's J_m and W away from the simulated vehicle's (a user who does not know
    them exactly); ``given`` adds parameters by name (joints and load_transfer of a vehicle
    with weight transfer)."""
    params = load_params_file(config_path("observer.yaml"))
    params["estimator"] = estimator
    params["motor_inertia"] *= inertia_factor
    params["axle_load"] *= load_factor
    return settings_from({**params, **given})
