"""rosbag2 reading and writing with the pure-Python ``rosbags`` library (no rclpy).

The custom message types are registered from the ``adhesion_msgs`` .msg files, found in the
installed share directory (venv or ROS prefix) or, in a source tree, in ``msg_defs/msg``.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from adhesion_sensor.core.interfaces import (
    ESTIMATE_BOOLS,
    ESTIMATE_FLOATS,
    PLANT_STATE_ARRAYS,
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


class BagWriter:
    """Writes a rosbag2 directory; ``storage`` is 'sqlite3' or 'mcap'."""

    def __init__(self, path: str | Path, storage: str = "sqlite3"):
        if storage not in STORAGES:
            raise ValueError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        self.path = Path(path)
        self._writer = Writer(self.path, version=8, storage_plugin=STORAGES[storage])
        self._connections: dict[str, object] = {}
        self.store = typestore()

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self._writer.close()

    def write(self, topic: str, msgtype: str, message: object, log_time_ns: int) -> None:
        """Serialise and write one message at log time ``log_time_ns``."""
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                                   typestore=self.store)
        self.write_raw(topic, self.store.serialize_cdr(message, msgtype), log_time_ns)

    def write_raw(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Write already serialised CDR bytes on a topic opened by ``write`` or ``open``."""
        self._writer.write(self._connections[topic], log_time_ns, data)

    def write_block(self, topic: str, data: bytes, size: int, log_time_ns: np.ndarray) -> None:
        """Write len(log_time_ns) messages of ``size`` bytes each, concatenated in ``data``
        (``encode_estimates``), on a topic opened by ``write`` or ``open``: in one sqlite
        ``executemany`` where ``_bulk_sqlite_insert`` can, else message by message (the same
        bag either way; a test compares the bytes)."""
        view = memoryview(data)
        stamps = log_time_ns.tolist()
        connection = self._connections[topic]
        rows = ((t, view[k * size:(k + 1) * size]) for k, t in enumerate(stamps))
        if not _bulk_sqlite_insert(self._writer, connection, stamps, rows):
            write = self._writer.write
            for k, stamp in enumerate(stamps):
                write(connection, stamp, view[k * size:(k + 1) * size])

    def open(self, topic: str, msgtype: str) -> None:
        """Declare a topic before writing raw bytes to it."""
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(topic, msgtype,
                                                                   typestore=self.store)


#: rosbags versions whose Writer internals ``_bulk_sqlite_insert`` was checked against
BULK_SQLITE_VERSIONS = ("0.11.",)
#: rows of one INSERT statement (3 parameters each: under SQLite's oldest limit of 999)
ROWS_PER_INSERT = 256
_INSERT_ONE = "INSERT INTO messages (topic_id, timestamp, data) VALUES(?, ?, ?)"
_INSERT_MANY = ("INSERT INTO messages (topic_id, timestamp, data) VALUES"
                + ",".join(["(?, ?, ?)"] * ROWS_PER_INSERT))


@lru_cache(maxsize=1)
def _rosbags_version() -> str:
    from importlib.metadata import version
    return version("rosbags")


def _bulk_sqlite_insert(writer: Writer, connection, stamps: list[int], rows) -> bool:
    """Insert (log time, data) ``rows`` of ``connection`` in order, ROWS_PER_INSERT per
    statement, as rosbags' sqlite3 storage inserts them one by one, and keep the writer's
    counts and time range. Only for the rosbags versions in BULK_SQLITE_VERSIONS, an
    uncompressed sqlite3 bag and the attributes found there; False (nothing written)
    otherwise."""
    from rosbags.rosbag2.enums import CompressionMode
    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
    storage = getattr(writer, "storage", None)
    if not (_rosbags_version().startswith(BULK_SQLITE_VERSIONS) and stamps
            and isinstance(storage, Sqlite3Writer) and hasattr(storage, "cursor")
            and getattr(writer, "compression_mode", None) == CompressionMode.NONE
            and all(hasattr(writer, a) for a in ("counts", "min_timestamp", "max_timestamp"))):
        return False
    # many rows per statement: a quarter less time per row than one row per statement
    values = [v for t, data in rows for v in (connection.id, t, data)]
    width = 3 * ROWS_PER_INSERT
    full = len(values) // width * width
    storage.cursor.executemany(_INSERT_MANY, (values[k:k + width] for k in range(0, full, width)))
    storage.cursor.executemany(_INSERT_ONE, (values[k:k + 3] for k in range(full, len(values), 3)))
    writer.counts[connection.id] += len(stamps)
    writer.min_timestamp = min(min(stamps), writer.min_timestamp)
    writer.max_timestamp = max(max(stamps), writer.max_timestamp)
    return True


def joint_state_message(seconds: float, names: Sequence[str], position: ArrayLike,
                        effort: ArrayLike) -> object:
    """sensor_msgs/JointState with position and effort, velocity empty."""
    t = typestore().types
    return t[JOINT_STATE](header=header(seconds), name=list(names),
                          position=np.asarray(position, float),
                          velocity=np.zeros(0), effort=np.asarray(effort, float))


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
class BagMessage:
    """One decoded message with its topic and log time."""

    topic: str
    log_time_ns: int
    message: object


def open_reader(path: str | Path) -> AnyReader:
    """An opened AnyReader, or BagError naming the file and what is wrong."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    try:
        reader = AnyReader([path], default_typestore=typestore())
        reader.open()
    except Exception as exc:  # rosbags raises several types for damaged files
        raise BagError(f"{path}: cannot open bag ({type(exc).__name__}: {exc})") from exc
    return reader


def read_topics(path: str | Path, topics: list[str]) -> Iterator[BagMessage]:
    """Decoded messages of ``topics`` in log-time order; BagError if a topic is absent or the
    bag is corrupt (naming the file and listing the topics that exist)."""
    return _messages(path, topics, {})


def _raw_messages(path: str | Path, topics: list[str]) -> Iterator[tuple]:
    """(topic, log time [ns], raw CDR bytes, deserialise) of ``topics`` in log-time order,
    ``deserialise(raw)`` being rosbags' for that topic; BagError if a topic is absent or the
    bag is corrupt (naming the file and listing the topics that exist)."""
    for rows, decoders in _raw_chunks(path, topics):
        for topic, timestamp, raw in rows:
            yield topic, timestamp, raw, decoders[topic]


def _raw_chunks(path: str | Path, topics: list[str]) -> Iterator[tuple[list, dict]]:
    """``_raw_messages`` in chunks: (rows of (topic, log time [ns], raw CDR), deserialisers by
    topic); straight from the sqlite3 file of a plain sqlite3 bag (``_plain_sqlite``), else
    from rosbags' reader one message per chunk."""
    plain = _plain_sqlite(path)
    reader = None if plain is not None else open_reader(path)
    try:
        if plain is not None:
            db, available = plain
            _check_topics(path, topics, available)
            store = typestore()
            decoders = {t: _decoding(path, lambda raw, m=available[t][0]:
                                     store.deserialize_cdr(raw, m)) for t in topics}
            chunks = _sqlite_chunks(db, topics)
        else:
            _check_topics(path, topics, {c.topic for c in reader.connections})
            connections = [c for c in reader.connections if c.topic in topics]
            decoders = {c.topic: _decoding(path, lambda raw, t=c.msgtype:
                                           reader.deserialize(raw, t)) for c in connections}
            chunks = ([(c.topic, t, raw)] for c, t, raw in
                      reader.messages(connections=connections))
        try:
            for rows in chunks:
                yield rows, decoders
        except BagError:
            raise
        except Exception as exc:
            raise _corrupt(path, exc) from exc
    finally:
        if reader is not None:
            reader.close()


def _plain_sqlite(path: str | Path) -> tuple[Path, dict[str, tuple[str, int]]] | None:
    """(its sqlite3 file, {topic: (type, message count)}) of a bag that is one uncompressed
    sqlite3 file (rosbag2 metadata versions 4-9: the messages and topics tables every rosbag2
    sqlite3 schema has), from metadata.yaml alone; None for any other bag (read through
    rosbags, which also names what is wrong with a damaged one)."""
    import yaml
    try:
        info = yaml.safe_load((Path(path) / "metadata.yaml").read_text())
        info = info["rosbag2_bagfile_information"]
        files = info["relative_file_paths"]
        if not (info["storage_identifier"] == "sqlite3" and len(files) == 1
                and not info.get("compression_mode") and 4 <= int(info["version"]) <= 9):
            return None
        topics = {t["topic_metadata"]["name"]: (t["topic_metadata"]["type"],
                                                int(t["message_count"]))
                  for t in info["topics_with_message_count"]}
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):
        return None
    db = Path(path) / files[0]
    return (db, topics) if db.is_file() else None


def _sqlite_chunks(db: Path, topics: list[str], chunk: int = 8192
                   ) -> Iterator[list[tuple[str, int, bytes]]]:
    """(topic, log time [ns], raw CDR) rows of ``topics`` in log-time order, fetched from the
    bag's sqlite3 file ``chunk`` rows at a time (the query rosbags' reader runs, without its
    per-message generator layers and the whole-table counts it makes on opening)."""
    import sqlite3
    connection = sqlite3.connect(f"file:{db}?immutable=1", uri=True)
    try:
        names = dict(connection.execute("SELECT id, name FROM topics"))
        ids = [i for i, name in names.items() if name in topics]
        cursor = connection.execute(
            "SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN "
            f"({','.join('?' * len(ids))}) ORDER BY timestamp, id", ids)
        while rows := cursor.fetchmany(chunk):
            yield [(names[i], t, data) for i, t, data in rows]
    finally:
        connection.close()


def _check_topics(path: str | Path, topics: list[str], available) -> None:
    """BagError naming the first of ``topics`` not in ``available`` and listing those."""
    missing = [t for t in topics if t not in available]
    if missing:
        raise BagError(f"{path}: topic {missing[0]} not in bag; topics: "
                       f"{', '.join(sorted(available)) or '(none)'}")


def _corrupt(path: str | Path, exc: Exception) -> BagError:
    return BagError(f"{path}: corrupt or truncated bag ({type(exc).__name__}: {exc})")


def _decoding(path: str | Path, decode):
    """``decode`` raising BagError (naming the bag) instead of whatever it raises."""
    def checked(raw):
        try:
            return decode(raw)
        except BagError:
            raise
        except Exception as exc:
            raise _corrupt(path, exc) from exc
    return checked


def _messages(path: str | Path, topics: list[str], decoders: dict) -> Iterator[BagMessage]:
    """Messages of ``topics``; a topic in ``decoders`` is decoded by that function of the raw
    CDR bytes, the others by rosbags' deserialiser."""
    checked = {topic: _decoding(path, decode) for topic, decode in decoders.items()}
    for topic, timestamp, raw, deserialise in _raw_messages(path, topics):
        yield BagMessage(topic, timestamp, checked.get(topic, deserialise)(raw))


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


def read_joint_states(path: str | Path, topic: str, extra_topics: list[str] = ()
                      ) -> Iterator[BagMessage]:
    """Like ``read_topics`` but the JointState ``topic`` is decoded by ``decode_joint_state``
    (its messages are JointSample); ``extra_topics`` use the generic deserialiser."""
    return _messages(path, [topic, *extra_topics], {topic: decode_joint_state})


def read_joint_state_blocks(path: str | Path, topic: str, extra_topics: list[str] = (),
                            block: int = 4096) -> Iterator[BagMessage]:
    """Like ``read_joint_states``, but runs of up to ``block`` JointState messages of one
    layout come as one ``JointBlock`` (log time of its first message); the others as
    JointSample. Messages of ``extra_topics`` are yielded as they are read."""
    times: list[int] = []
    raws: list = []

    def flush(count: int):
        """The first ``count`` pending JointState messages, decoded."""
        head_times, head_raws = times[:count], raws[:count]
        del times[:count], raws[:count]
        try:
            decoded = decode_joint_state_block(head_raws)
            return [BagMessage(topic, head_times[0], decoded)] if decoded is not None else \
                [BagMessage(topic, t, decode_joint_state(raw))
                 for t, raw in zip(head_times, head_raws)]
        except ValueError as exc:
            raise _corrupt(path, exc) from exc

    for rows, decoders in _raw_chunks(path, [topic, *extra_topics]):
        if all(row[0] == topic for row in rows):         # the usual chunk: joint states only
            times.extend(row[1] for row in rows)
            raws.extend(row[2] for row in rows)
        else:
            for name, timestamp, raw in rows:
                if name != topic:
                    yield BagMessage(name, timestamp, decoders[name](raw))
                    continue
                times.append(timestamp)
                raws.append(raw)
                if len(raws) >= block:
                    yield from flush(block)
        while len(raws) >= block:
            yield from flush(block)
    if raws:
        yield from flush(len(raws))


def bag_topics(path: str | Path) -> dict[str, int]:
    """Topic name -> message count (of a plain sqlite3 bag from its metadata.yaml)."""
    plain = _plain_sqlite(path)
    if plain is not None:
        return {topic: count for topic, (_, count) in plain[1].items()}
    reader = open_reader(path)
    try:
        return {c.topic: c.msgcount for c in reader.connections}
    finally:
        reader.close()
