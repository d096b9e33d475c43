"""The CDR codec of the messages the sensor reads and writes, with numpy: fixed layouts of
AdhesionEstimate, JointState and PlantState filled in bulk, and JointState decoded one by one or
as blocks of one layout."""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from adhesion_sensor.core.interfaces import (
    ESTIMATE_BOOLS,
    ESTIMATE_FLOATS,
    PLANT_STATE_ARRAYS,
)

if TYPE_CHECKING:   # annotations only (rosbags messages are typed by the typestore: object)
    pass
from adhesion_sensor.io.bagio.messages import (
    ESTIMATE,
    JOINT_STATE,
    PLANT_STATE,
    header,
    typestore,
)


def _cdr_string_end(pos: int, text: str) -> int:
    """End of a CDR string that starts (before alignment) at data offset ``pos``."""
    pos += -pos % 4
    return pos + 4 + len(text.encode()) + 1


def _cdr_offsets(frame_id: str, fields: list[tuple[str, str, object]]) -> tuple[dict, int]:
    """Byte offsets (from the buffer start, after the 4-byte encapsulation header) of a
    little-endian CDR message made of a std_msgs/Header and then ``fields`` in order, each
    (name, kind, value): kind 'strings' (a string sequence: value the strings), 'float64s' or
    'bools' (a sequence: value its length), 'float64' (a scalar). 'stamp' is the header's
    (sec, nanosec); each sequence's offset is that of its data. Returns (offsets, size)."""
    offsets = {"stamp": 4}
    data = _cdr_string_end(8, frame_id)
    for name, kind, value in fields:
        if kind == "float64":
            data += -data % 8
            offsets[name] = 4 + data
            data += 8
            continue
        data += -data % 4
        data += 4                                       # sequence length
        if kind == "strings":
            for text in value:
                data = _cdr_string_end(data, text)
        elif kind == "float64s":
            if value:
                data += -data % 8
            offsets[name] = 4 + data
            data += 8 * value
        else:                                           # bools
            offsets[name] = 4 + data
            data += value
    return offsets, 4 + data


def _template(msgtype: str, message: object, offsets_size: tuple[dict, int]
              ) -> tuple[bytes, dict]:
    """rosbags' CDR bytes of ``message`` with the layout ``_cdr_offsets`` computed for it."""
    template = bytes(typestore().serialize_cdr(message, msgtype))
    offsets, size = offsets_size
    if size != len(template):
        raise AssertionError(f"{msgtype} layout {size} != {len(template)} bytes")
    return template, offsets


@lru_cache(maxsize=64)
def estimate_layout(joints: tuple[str, ...], frame_id: str = "") -> tuple[bytes, dict]:
    """A little-endian CDR AdhesionEstimate of ``joints`` with zero values (serialised by
    rosbags) and the byte offset in it of the stamp ('stamp': sec, nanosec) and of the data
    of every float64 and bool sequence (each of length len(joints))."""
    n = len(joints)
    zeros = np.zeros(n)
    t = typestore().types
    empty = t[ESTIMATE](header=header(0.0, frame_id), joint_names=list(joints),
                        **{f: zeros for f in ESTIMATE_FLOATS},
                        **{f: np.zeros(n, bool) for f in ESTIMATE_BOOLS})
    fields = [("joint_names", "strings", joints)]
    fields += [(f, "float64s", n) for f in ESTIMATE_FLOATS]
    fields += [(f, "bools", n) for f in ESTIMATE_BOOLS]
    return _template(ESTIMATE, empty, _cdr_offsets(frame_id, fields))


@lru_cache(maxsize=16)
def joint_state_layout(joints: tuple[str, ...], frame_id: str = "") -> tuple[bytes, dict]:
    """``estimate_layout`` for a sensor_msgs/JointState with position and effort of
    ``joints`` and an empty velocity."""
    n = len(joints)
    empty = typestore().types[JOINT_STATE](header=header(0.0, frame_id), name=list(joints),
                                           position=np.zeros(n), velocity=np.zeros(0),
                                           effort=np.zeros(n))
    return _template(JOINT_STATE, empty, _cdr_offsets(frame_id, [
        ("name", "strings", joints), ("position", "float64s", n), ("velocity", "float64s", 0),
        ("effort", "float64s", n)]))


@lru_cache(maxsize=64)
def plant_state_layout(joints: tuple[str, ...], rail: tuple[str, ...]) -> tuple[bytes, dict]:
    """``estimate_layout`` for an adhesion_msgs/PlantState of ``joints`` whose
    rail_condition is ``rail`` (its strings fix the layout)."""
    n = len(joints)
    fields = {f: np.zeros(n) for f in PLANT_STATE_ARRAYS}
    empty = typestore().types[PLANT_STATE](header=header(0.0), joint_names=list(joints),
                                           rail_condition=list(rail), train_speed=0.0,
                                           **fields)
    return _template(PLANT_STATE, empty, _cdr_offsets("", [
        ("joint_names", "strings", joints), *((f, "float64s", n) for f in PLANT_STATE_ARRAYS),
        ("rail_condition", "strings", rail), ("train_speed", "float64", None)]))


def _fill(template: bytes, offsets: dict, stamp_ns: np.ndarray,
          values: dict[str, np.ndarray]) -> np.ndarray:
    """m copies of ``template`` (uint8 table (m, size)) with the stamps and ``values``
    (arrays (m, count) or (m,), float64 or bool) written at their offsets."""
    m = len(stamp_ns)
    table = np.empty((m, len(template)), np.uint8)
    table[:] = np.frombuffer(template, np.uint8)
    stamp_ns = np.asarray(stamp_ns, np.int64)
    stamps = np.empty((m, 2), "<u4")
    stamps[:, 0] = (stamp_ns // 1_000_000_000).astype("<i4").view("<u4")
    stamps[:, 1] = stamp_ns % 1_000_000_000
    table[:, 4:12] = stamps.view(np.uint8).reshape(m, 8)
    for name, value in values.items():
        o = offsets[name]
        value = np.asarray(value)
        raw = np.ascontiguousarray(value, bool if value.dtype == bool else "<f8") \
            .reshape(m, -1).view(np.uint8)
        table[:, o:o + raw.shape[1]] = raw
    return table


def encode_estimates(stamp_ns: np.ndarray, joints: list[str], values: dict[str, np.ndarray],
                     frame_id: str = "") -> tuple[np.ndarray, int]:
    """m AdhesionEstimate messages of the same ``joints`` serialised at once with numpy:
    ``values`` holds every field of ESTIMATE_FLOATS and ESTIMATE_BOOLS as arrays (m, n).
    Returns a (m, size) uint8 table, row k the CDR bytes of message k (the same bytes as
    rosbags' serialiser gives), and size."""
    template, offsets = estimate_layout(tuple(joints), frame_id)
    table = _fill(template, offsets, stamp_ns,
                  {name: values[name] for name in ESTIMATE_FLOATS + ESTIMATE_BOOLS})
    return table, len(template)


def encode_joint_states(stamp_ns: np.ndarray, joints: list[str], position: np.ndarray,
                        effort: np.ndarray, frame_id: str = "") -> np.ndarray:
    """m sensor_msgs/JointState (position, effort (m, n); velocity empty) as a (m, size)
    uint8 table of CDR bytes, those of rosbags' serialiser."""
    template, offsets = joint_state_layout(tuple(joints), frame_id)
    return _fill(template, offsets, stamp_ns, {"position": position, "effort": effort})


def encode_plant_states(stamp_ns: np.ndarray, joints: list[str], arrays: dict[str, np.ndarray],
                        rail: tuple[str, ...], train_speed: np.ndarray) -> np.ndarray:
    """m adhesion_msgs/PlantState with the same rail conditions ``rail``: ``arrays`` holds
    every PLANT_STATE_ARRAYS field (m, n), train_speed (m,); a (m, size) uint8 table of CDR
    bytes, those of rosbags' serialiser."""
    template, offsets = plant_state_layout(tuple(joints), tuple(rail))
    values = {name: arrays[name] for name in PLANT_STATE_ARRAYS}
    values["train_speed"] = train_speed
    return _fill(template, offsets, stamp_ns, values)


def encode_clock(stamp_ns: int) -> bytes:
    """A rosgraph_msgs/Clock as CDR bytes."""
    return struct.pack("<4siI", b"\x00\x01\x00\x00", stamp_ns // 1_000_000_000,
                       stamp_ns % 1_000_000_000)


def encode_estimate(sec: int, nanosec: int, joints: list[str], values: dict[str, np.ndarray],
                    frame_id: str = "") -> bytes:
    """One AdhesionEstimate as CDR bytes (``values``: every field of ESTIMATE_FLOATS and
    ESTIMATE_BOOLS, arrays (n,)): the bytes of ``encode_estimates`` for one message, written
    into the layout's template without numpy's per-block work (the node's path)."""
    template, offsets = estimate_layout(tuple(joints), frame_id)
    n = len(joints)
    buffer = bytearray(template)
    struct.pack_into("<iI", buffer, 4, sec, nanosec)
    for name in ESTIMATE_FLOATS:
        o = offsets[name]
        buffer[o:o + 8 * n] = np.asarray(values[name], "<f8").tobytes()
    for name in ESTIMATE_BOOLS:
        o = offsets[name]
        buffer[o:o + n] = np.asarray(values[name], bool).tobytes()
    return bytes(buffer)


@dataclass
class JointSample:
    """The fields of a sensor_msgs/JointState the sensor uses."""

    stamp: float
    name: list[str]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    sec: int = 0              # header.stamp exactly
    nanosec: int = 0
    frame_id: str = ""


def joint_state_offsets(raw: bytes | memoryview
                        ) -> tuple[int, int, str, list[str], list[tuple]]:
    """(sec, nanosec, frame_id, names, [(offset, count)] of position, velocity, effort) of a
    little-endian CDR sensor_msgs/JointState (fixed layout: header, name sequence, three float64
    sequences); offsets in bytes from the start of ``raw``. ValueError if truncated/malformed."""
    buf = memoryview(raw)
    if len(buf) < 4 or buf[1] != 1:
        raise ValueError("not a little-endian CDR buffer")
    data = buf[4:]
    unpack = struct.unpack_from
    try:
        sec, nanosec, size = unpack("<iII", data, 0)
        frame_id = bytes(data[12:11 + size]).decode()
        pos = 12 + size
        pos += -pos % 4
        (count,) = unpack("<I", data, pos)
        pos += 4
        names = []
        for _ in range(count):
            pos += -pos % 4
            (size,) = unpack("<I", data, pos)
            names.append(bytes(data[pos + 4:pos + 3 + size]).decode())
            pos += 4 + size
        arrays = []
        for _ in range(3):
            pos += -pos % 4
            (count,) = unpack("<I", data, pos)
            pos += 4
            if count:
                pos += -pos % 8
            end = pos + 8 * count
            if end > len(data):
                raise ValueError("truncated JointState")
            arrays.append((4 + pos, count))
            pos = end
    except struct.error as exc:
        raise ValueError(f"truncated JointState: {exc}") from exc
    return sec, nanosec, frame_id, names, arrays


def decode_joint_state(raw: bytes | memoryview) -> JointSample:
    """Decode a CDR sensor_msgs/JointState directly, several times faster than the generic
    deserialiser. Raises ValueError on a truncated or malformed buffer."""
    sec, nanosec, frame_id, names, arrays = joint_state_offsets(raw)
    return JointSample(sec + nanosec * 1e-9, names,
                       *(np.frombuffer(raw, "<f8", count, offset) for offset, count in arrays),
                       sec, nanosec, frame_id)


@dataclass
class JointBlock:
    """Consecutive JointState messages with the same joints and layout, as arrays (m, n)."""

    stamp: np.ndarray
    name: list[str]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def samples(self) -> Iterator[JointSample]:
        """The messages one by one."""
        for k in range(len(self.stamp)):
            yield JointSample(float(self.stamp[k]), self.name, self.position[k],
                              self.velocity[k], self.effort[k])


def decode_joint_state_block(raws: list) -> JointBlock | None:
    """Decode many JointState buffers at once with numpy when they share one layout (same size,
    same bytes outside the stamp and the float64 data: same frame_id and joint names); None
    when they do not (decode them one by one)."""
    size = len(raws[0])
    if any(len(r) != size for r in raws):
        return None
    _, _, _, names, arrays = joint_state_offsets(raws[0])
    table = np.frombuffer(b"".join(raws), np.uint8).reshape(len(raws), size)
    fixed = np.ones(size, bool)
    fixed[4:12] = False                                  # header.stamp
    for offset, count in arrays:
        fixed[offset:offset + 8 * count] = False
    if not (table[:, fixed] == table[0, fixed]).all():
        return None
    sec = table[:, 4:8].copy().view("<i4")[:, 0].astype(float)
    nanosec = table[:, 8:12].copy().view("<u4")[:, 0].astype(float)
    values = [table[:, offset:offset + 8 * count].copy().view("<f8")
              for offset, count in arrays]
    return JointBlock(sec + nanosec * 1e-9, names, *values)
