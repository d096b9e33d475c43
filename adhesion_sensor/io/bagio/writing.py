"""Writing rosbag2 files with rosbags' Writer (sqlite3 or mcap), blocks of serialised
messages in bulk."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from rosbags.rosbag2 import Writer

if TYPE_CHECKING:   # annotations only (rosbags messages are typed by the typestore: object)
    pass
from adhesion_sensor.io.bagio.messages import (
    STORAGES,
    typestore,
)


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
