"""One bag of the fleet survey, as a Dask worker runs it: the replay's pipeline over the bag,
its estimates written straight into the Parquet dataset, its summary, events and GNSS track
returned (``survey_bag``); a stored result is reused when the bag's content and the settings
are unchanged (``bag_digest``)."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from adhesion_sensor.core.parameters import settings_from
from adhesion_sensor.core.pipeline import BlockOutput, SensorOutput
from adhesion_sensor.core.survey_events import (
    EventSettings,
    EventTracker,
    positions_at,
)
from adhesion_sensor.io.bagio import JOINT_STATES_TOPIC, POSITION_TOPIC, bag_topics, read_topics
from adhesion_sensor.io.bagio import stamp_seconds as _stamp
from adhesion_sensor.io.replay_outputs import block_values
from adhesion_sensor.tools.replay_run import replay

ROWS_PER_GROUP = 262_144      # Parquet row group; also what a worker holds at most


TRACK_PERIOD = 1.0            # [s] between the GNSS points kept for the map


MARKERS = ".survey"           # DIR/.survey/<bag>.json: stored result of each surveyed bag


@dataclass(frozen=True)
class SurveyOptions:
    """What a bag's task needs besides the bag (all picklable for the workers)."""

    params: dict
    topic: str = JOINT_STATES_TOPIC
    position_topic: str = POSITION_TOPIC
    events: EventSettings = field(default_factory=EventSettings)
    force: bool = False


class ParquetSink:
    """An ``EstimateSink``: estimates to one Parquet file in row groups, events to the
    tracker."""

    def __init__(self, path: Path, tracker: EventTracker):
        import pyarrow as pa
        import pyarrow.parquet as pq
        self.pa = pa
        self.schema = pa.schema([("joint", pa.string()), ("stamp", pa.float64()),
                                 ("mu", pa.float64()), ("mu_dot", pa.float64()),
                                 ("peak", pa.bool_()), ("valid", pa.bool_())])
        self.writer = pq.ParquetWriter(path, self.schema, compression="zstd")
        self.tracker = tracker
        self.pending: list[SensorOutput] = []
        self.rows = 0

    def __call__(self, out: SensorOutput) -> None:
        """One message's estimate (a message that advanced only some joints)."""
        self.pending.append(out)
        if len(self.pending) >= 4096:
            self._flush_pending()

    def _flush_pending(self) -> None:
        if not self.pending:
            return
        pending, self.pending = self.pending, []
        joints = [j for out in pending for j in out.joints]
        column = {name: np.concatenate([getattr(out.output.estimate, name) for out in pending])
                  for name in ("mu", "mu_dot", "motor_accel")}
        peak = np.concatenate([out.output.peak for out in pending])
        valid = np.concatenate([out.output.valid for out in pending])
        stamp = np.array([out.stamp for out in pending for _ in out.joints])
        self._write(joints, stamp, column["mu"], column["mu_dot"], peak, valid)
        names = np.array(joints)
        for joint in dict.fromkeys(joints):
            k = names == joint
            self.tracker.feed(joint, stamp[k], column["mu"][k], peak[k], valid[k],
                              column["motor_accel"][k])

    def block(self, block: BlockOutput) -> None:
        """m messages that advanced every joint of ``block.joints``."""
        self._flush_pending()
        v, m, n = block_values(block), len(block.stamp), len(block.joints)
        for start in range(0, m, max(1, ROWS_PER_GROUP // n)):
            end = min(m, start + max(1, ROWS_PER_GROUP // n))
            self._write(block.joints * (end - start), np.repeat(block.stamp[start:end], n),
                        v["mu"][start:end].ravel(), v["mu_dot"][start:end].ravel(),
                        v["peak"][start:end].ravel(), v["valid"][start:end].ravel())
        for i, joint in enumerate(block.joints):
            self.tracker.feed(joint, block.stamp, v["mu"][:, i], v["peak"][:, i],
                              v["valid"][:, i], v["motor_accel"][:, i])

    def _write(self, joints, stamp, mu, mu_dot, peak, valid) -> None:
        pa = self.pa
        self.writer.write_table(pa.Table.from_arrays(
            [pa.array(joints, pa.string()), pa.array(stamp), pa.array(mu), pa.array(mu_dot),
             pa.array(peak), pa.array(valid)], schema=self.schema))
        self.rows += len(stamp)

    def close(self, abort: bool = False) -> None:
        if not abort:
            self._flush_pending()
        self.writer.close()


def bag_digest(path: Path, options: SurveyOptions) -> str:
    """blake2b of the bag's files (names and bytes) and of the settings that shape results."""
    h = hashlib.blake2b(digest_size=16)
    h.update(json.dumps([options.params, options.topic, options.position_topic,
                         asdict(options.events)], sort_keys=True, default=str).encode())
    for f in sorted(p for p in path.rglob("*") if p.is_file()):
        h.update(str(f.relative_to(path)).encode())
        with f.open("rb") as stream:
            while chunk := stream.read(1 << 22):
                h.update(chunk)
    return h.hexdigest()


def read_positions(path: Path, topic: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stamps [s], latitudes and longitudes [deg] of the bag's NavSatFix messages with a fix
    (status >= STATUS_FIX and finite coordinates); empty arrays without the topic."""
    if topic not in bag_topics(path):
        return np.zeros(0), np.zeros(0), np.zeros(0)
    rows = [(_stamp(m.message.header.stamp), m.message.latitude, m.message.longitude)
            for m in read_topics(path, [topic]) if m.message.status.status >= 0]
    t, lat, lon = (np.array(c, float) for c in zip(*rows)) if rows else (np.zeros(0),) * 3
    ok = np.isfinite(lat) & np.isfinite(lon)
    order = np.argsort(t[ok], kind="stable")
    return t[ok][order], lat[ok][order], lon[ok][order]


def survey_bag(path: str, key: str, out_dir: str, options: SurveyOptions) -> dict:
    """The task of one bag (runs on a worker): replay it into DIR/estimates/bag=<key>/, find
    its events, store the result in DIR/.survey/<key>.json and return it. Never raises: a bag
    that cannot be surveyed is returned with status 'failed' and the reason."""
    t0 = time.perf_counter()
    bag, out = Path(path), Path(out_dir)
    marker = out / MARKERS / f"{key}.json"
    partition = out / "estimates" / f"bag={key}"
    staging = out / "estimates" / f".bag={key}.partial.{os.getpid()}"
    base = {"bag": key, "path": str(bag)}
    try:
        digest = bag_digest(bag, options)
        if not options.force and marker.exists():
            stored = json.loads(marker.read_text())
            if stored.get("digest") == digest and partition.exists():
                return {**stored, "reused": True}
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
        tracker = EventTracker(options.events)
        sink = ParquetSink(staging / "part-0.parquet", tracker)
        try:
            result = replay(bag, settings_from(options.params), options.topic, truth_topic="",
                            keep_outputs=False, sink=sink)
        finally:
            sink.close()
        fix_t, fix_lat, fix_lon = read_positions(bag, options.position_topic)
        events = tracker.finish()
        lat, lon = positions_at(np.array([e.start for e in events]), fix_t, fix_lat, fix_lon)
        keep = np.unique(np.floor((fix_t - fix_t[0]) / TRACK_PERIOD), return_index=True)[1] \
            if len(fix_t) else np.zeros(0, int)
        durations = [s.stamp[-1] - s.stamp[0] for s in result.series.values() if s.stamp]
        record = {
            **base, "status": "ok", "reason": "", "digest": digest,
            "messages": result.messages, "duration": max(durations, default=0.0),
            "rejections": int(sum(result.pipeline.counts.values())),
            "rejection_detail": dict(result.pipeline.counts),
            "joints": tracker.statistics(), "short_events": dict(tracker.short),
            "events": [{**asdict(e), "latitude": float(a), "longitude": float(b)}
                       for e, a, b in zip(events, lat, lon)],
            "positions": len(fix_t),
            "track": np.column_stack([fix_lat[keep], fix_lon[keep]]).tolist(),
            "seconds": time.perf_counter() - t0}
        shutil.rmtree(partition, ignore_errors=True)
        staging.rename(partition)
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text(json.dumps(record, default=float))
        return {**record, "reused": False}
    except Exception as exc:   # a bad bag is a failed row, never the end of the survey
        shutil.rmtree(staging, ignore_errors=True)
        shutil.rmtree(partition, ignore_errors=True)
        marker.unlink(missing_ok=True)
        return {**base, "status": "failed", "reason": f"{type(exc).__name__}: {exc}",
                "seconds": time.perf_counter() - t0, "reused": False}
