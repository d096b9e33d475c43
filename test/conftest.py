"""Test harness: DDS on loopback and a private domain for the whole run, shared fixtures.

ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and ROS_DOMAIN_ID are set here, before anything imports
rclpy, unless the user set them: no packet leaves the machine and parallel runs do not hear
each other.
"""

from __future__ import annotations

import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

from pathlib import Path

import pytest

from adhesion_sensor.parameters import config_path, load_params_file, settings_from

DATA = Path(__file__).parent / "data"
BAGS = DATA / "bags"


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
