"""Message types and constructors for bags (rosbags' typestore, no rclpy): the type and topic
names, the typestore with the ``adhesion_msgs`` .msg files registered (from the installed share
directory, venv or ROS prefix, or in a source tree ``msg_defs/msg``), stamps, messages."""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from rosbags.rosbag2 import StoragePlugin
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from adhesion_sensor.core.interfaces import (
    TruthLike,
    estimate_fields,
    plant_state_fields,
)
from adhesion_sensor.core.paths import SOURCE_ROOT, share_candidates

if TYPE_CHECKING:   # annotations only (rosbags messages are typed by the typestore: object)
    from adhesion_sensor.core.estimator import AxleOutput



JOINT_STATE = "sensor_msgs/msg/JointState"
ESTIMATE = "adhesion_msgs/msg/AdhesionEstimate"
PLANT_STATE = "adhesion_msgs/msg/PlantState"
NAVSATFIX = "sensor_msgs/msg/NavSatFix"
STORAGES = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}

#: Default topics (absolute, as recorded).
JOINT_STATES_TOPIC = "/joint_states"
TRUTH_TOPIC = "/plant/truth"
ESTIMATE_TOPIC = "/adhesion/estimate"
POSITION_TOPIC = "/gnss/fix"
GNSS_FRAME = "gnss_link"


class BagError(RuntimeError):
    """A bag that cannot be read as asked (missing, corrupt, topic absent)."""


def _msg_dirs() -> list[Path]:
    return [*share_candidates("adhesion_msgs", "msg"), SOURCE_ROOT / "msg_defs" / "msg"]


@lru_cache(maxsize=1)
@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The ROS 2 Jazzy typestore plus AdhesionEstimate and PlantState (built once: about
    0.1 s)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for directory in _msg_dirs():
        files = [directory / "AdhesionEstimate.msg", directory / "PlantState.msg"]
        if all(f.exists() for f in files):
            types = {}
            for f in files:
                types.update(get_types_from_msg(f.read_text(), f"adhesion_msgs/msg/{f.stem}"))
            store.register(types)
            return store
    raise BagError("adhesion_msgs .msg files not found in: "
                   + ", ".join(str(d) for d in _msg_dirs()))


def to_ros_time(seconds: float) -> object:
    """builtin_interfaces/Time for a time in seconds (rounded to the nanosecond)."""
    ns = round(seconds * 1e9)
    return typestore().types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000,
                                                            nanosec=ns % 1_000_000_000)


def header(seconds: float, frame_id: str = "") -> object:
    """std_msgs/Header stamped at ``seconds``."""
    return typestore().types["std_msgs/msg/Header"](stamp=to_ros_time(seconds),
                                                   frame_id=frame_id)


def stamp_seconds(stamp: object) -> float:
    """Seconds of a builtin_interfaces/Time-like object."""
    return stamp.sec + stamp.nanosec * 1e-9


def joint_state_message(seconds: float, names: Sequence[str], position: ArrayLike,
                        effort: ArrayLike) -> object:
    """sensor_msgs/JointState with position and effort, velocity empty."""
    t = typestore().types
    return t[JOINT_STATE](header=header(seconds), name=list(names),
                          position=np.ascontiguousarray(position, float),
                          velocity=np.zeros(0), effort=np.ascontiguousarray(effort, float))


def plant_state_message(seconds: float, names: Sequence[str], truth: TruthLike) -> object:
    """adhesion_msgs/PlantState from a ``TruthLike`` (the simulator's ``PlantTruth``)."""
    return typestore().types[PLANT_STATE](header=header(seconds), joint_names=list(names),
                                          **plant_state_fields(truth))


def estimate_message(seconds: float, names: Sequence[str], out: AxleOutput) -> object:
    """adhesion_msgs/AdhesionEstimate from an ``AxleOutput`` (selected axles)."""
    return typestore().types[ESTIMATE](header=header(seconds), joint_names=list(names),
                                       **estimate_fields(out))


def navsatfix_message(seconds: float, latitude: float, longitude: float, altitude: float,
                      noise: float = 0.0, frame_id: str = GNSS_FRAME) -> object:
    """sensor_msgs/NavSatFix of a GPS fix; ``noise`` [m] is the RMS horizontal error, given as
    a diagonal covariance (COVARIANCE_TYPE_DIAGONAL_KNOWN when > 0, else UNKNOWN)."""
    t = typestore().types
    fix, status = t[NAVSATFIX], t["sensor_msgs/msg/NavSatStatus"]
    variance = noise * noise
    return fix(header=header(seconds, frame_id),
               status=status(status=status.STATUS_FIX, service=status.SERVICE_GPS),
               latitude=float(latitude), longitude=float(longitude), altitude=float(altitude),
               position_covariance=np.array([variance, 0, 0, 0, variance, 0, 0, 0,
                                             variance], float),
               position_covariance_type=fix.COVARIANCE_TYPE_DIAGONAL_KNOWN if noise
               else fix.COVARIANCE_TYPE_UNKNOWN)
