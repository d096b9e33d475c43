"""Test harness: DDS on loopback and a private domain for the whole run, shared fixtures.

ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and ROS_DOMAIN_ID are set here, before anything imports
rclpy, unless the user set them: no packet leaves the machine and parallel runs do not hear
each other.
"""

from __future__ import annotations

import itertools
import os

#: Each test that starts nodes gets its own domain (unless the user chose one), so a node that
#: is still shutting down, or a departed participant not yet forgotten by discovery, can never
#: talk to the next test. Ids: a block of 10 per run, chosen from the process id.
AUTO_DOMAIN = "ROS_DOMAIN_ID" not in os.environ or os.environ.get("ADHESION_AUTO_DOMAIN") == "1"
_BASE = 1 + (os.getpid() % 23) * 10
_DOMAINS = itertools.cycle(range(_BASE, _BASE + 10))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
if AUTO_DOMAIN:
    os.environ["ROS_DOMAIN_ID"] = str(_BASE)

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from adhesion_sensor.core.parameters import config_path, load_params_file, settings_from  # noqa: E402

DATA = Path(__file__).parent / "data"
BAGS = DATA / "bags"


@pytest.fixture(autouse=True)
def own_domain():
    """A fresh ROS_DOMAIN_ID for every test (read by rclpy contexts and child processes)."""
    if AUTO_DOMAIN:
        os.environ["ROS_DOMAIN_ID"] = str(next(_DOMAINS))
    yield


@pytest.fixture(scope="session")
def bags() -> Path:
    """The shipped scenario bags (regenerate with adhesion-make-bags)."""
    return BAGS


@pytest.fixture(scope="session")
def params_file() -> Path:
    """Observer parameters of the simulator's default vehicle (the four physical ones)."""
    return config_path("observer.yaml")


@pytest.fixture(scope="session")
def settings(params_file):
    return settings_from(load_params_file(params_file))


@pytest.fixture()
def rclpy_context():
    """An initialised rclpy context for in-process nodes, shut down afterwards."""
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)
