"""Reading rosbag2 files: rosbags' reader (sqlite3, mcap) or the sqlite3 file directly,
messages decoded by the fast CDR codec (JointState, alone or in blocks) or rosbags'
deserialiser; a missing or corrupt bag is a BagError naming it."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rosbags.highlevel import AnyReader

if TYPE_CHECKING:   # annotations only (rosbags messages are typed by the typestore: object)
    pass
from adhesion_sensor.io.bagio.codec import (
    decode_joint_state,
    decode_joint_state_block,
)
from adhesion_sensor.io.bagio.messages import (
    BagError,
    typestore,
)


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
