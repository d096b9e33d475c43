"""Fleet survey: the sensor over many recorded bags on Dask, and where trains lose adhesion.

``adhesion-survey INPUT... --params-file P.yaml --out DIR [--scheduler ADDRESS] [--workers N]
[--topic T] [--position-topic T]``. Every bag runs through the replay's pipeline
(``replay_run.replay``: the same numbers as ``adhesion-replay``) as one task of a dask.distributed
cluster: a local one started here, or the one at ``--scheduler``, used unchanged. A worker
writes its bag's estimates straight into the Parquet dataset and returns the bag's summary,
events and GNSS track; this process writes the tables, the spots and the map. Outputs
(docs/replay.md "Fleet survey"):

* DIR/estimates/bag=<bag>/part-0.parquet: one row per input sample per joint;
* DIR/summary.csv: one row per bag, ``status`` ok or failed with its ``reason``;
* DIR/events.csv: flag episodes and low-mu spans (``survey_events``), with positions;
* DIR/low_adhesion.geojson and DIR/map.png when the bags carry positions;
* DIR/survey.json: totals and the settings used.

A bag already surveyed with the same content and settings is skipped (its stored result is
reused) unless ``--force``.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import logging
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from adhesion_sensor.core.parameters import load_params_file, settings_from
from adhesion_sensor.core.pipeline import BlockOutput, SensorOutput
from adhesion_sensor.core.survey_events import (
    EVENT_COLUMNS,
    EventSettings,
    EventTracker,
    cluster_spots,
    positions_at,
)
from adhesion_sensor.io.bagio import JOINT_STATES_TOPIC, POSITION_TOPIC, bag_topics, read_topics
from adhesion_sensor.io.bagio import stamp_seconds as _stamp
from adhesion_sensor.io.replay_outputs import block_values
from adhesion_sensor.tools.replay_run import replay

ROWS_PER_GROUP = 262_144      # Parquet row group; also what a worker holds at most
TRACK_PERIOD = 1.0            # [s] between the GNSS points kept for the map
MARKERS = ".survey"           # DIR/.survey/<bag>.json: stored result of each surveyed bag
SUMMARY_COLUMNS = ("bag", "status", "reason", "path", "messages", "duration", "rejections",
                   "rejection_detail", "joints", "flagged_time", "min_mu", "mean_mu", "events",
                   "short_events", "positions", "reused", "seconds")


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


def find_bags(inputs: list[str]) -> list[Path]:
    """Bag folders: each INPUT that is one (metadata.yaml, .db3 or .mcap inside), else every
    such folder below it. An INPUT that does not exist raises FileNotFoundError."""
    def is_bag(folder: Path) -> bool:
        return (folder / "metadata.yaml").exists() or any(
            f.suffix in (".db3", ".mcap") for f in folder.iterdir() if f.is_file())

    found: list[Path] = []
    for item in inputs:
        root = Path(item)
        if not root.is_dir():
            raise FileNotFoundError(f"{root}: no such folder")
        if is_bag(root):
            found.append(root)
            continue
        for folder in sorted(p for p in root.rglob("*") if p.is_dir()):
            if not folder.name.startswith(".") and is_bag(folder) \
                    and not any(folder.is_relative_to(b) for b in found):
                found.append(folder)
    return list(dict.fromkeys(p.resolve() for p in found))


def bag_keys(bags: list[Path]) -> list[str]:
    """Partition names: the shortest tail of each bag's path that no other bag shares, its
    parts joined by '_' (``loco1/input`` and ``loco2/input`` become ``loco1_input`` and
    ``loco2_input``; characters outside [A-Za-z0-9._-] as '_'); a short hash of the path only
    where two paths are the same."""
    def clean(name: str) -> str:
        return "".join(c if c.isalnum() or c in "._-" else "_" for c in name)

    parts = [Path(b).resolve().parts[1:] or (str(b),) for b in bags]

    def tail(k: int, i: int) -> str:
        return "_".join(clean(p) for p in parts[i][-k:])

    keys = []
    for i in range(len(bags)):
        for k in range(1, len(parts[i]) + 1):
            key = tail(k, i)
            if all(tail(k, j) != key for j in range(len(bags)) if j != i):
                break
        else:
            key = f"{tail(len(parts[i]), i)}-" \
                  f"{hashlib.blake2b(f'{bags[i]}#{i}'.encode(), digest_size=4).hexdigest()}"
        keys.append(key)
    return keys


class SurveyProgress:
    """Bags done, failed and messages/s on stderr: one updating line on a terminal, else a
    line per bag."""

    def __init__(self, total: int, stream=sys.stderr):
        self.total, self.stream, self.tty = total, stream, stream.isatty()
        self.done = self.failed = self.reused = self.messages = 0
        self.start = time.perf_counter()

    def update(self, record: dict) -> None:
        self.done += 1
        self.failed += record["status"] == "failed"
        self.reused += bool(record.get("reused"))
        if not record.get("reused"):
            self.messages += record.get("messages", 0)
        rate = self.messages / max(time.perf_counter() - self.start, 1e-9)
        line = (f"[survey] {self.done}/{self.total} bags, {self.failed} failed, "
                f"{self.reused} reused, {rate:,.0f} messages/s")
        if self.tty:
            self.stream.write("\r" + line + ("\n" if self.done == self.total else ""))
        else:
            self.stream.write(f"{line}  ({record['bag']}: {record['status']}"
                              f"{': ' + record['reason'] if record['reason'] else ''})\n")
        self.stream.flush()


def _joint_list(record: dict, field: str) -> str:
    """Per-joint values as 'joint=value;...' (magnitudes to 5 decimals, times to 3)."""
    joints = record.get("joints", {})
    digits = 3 if field == "flagged_time" else 5
    return ";".join(f"{j}={'' if s[field] is None else round(s[field], digits)}"
                    for j, s in joints.items())


def write_tables(out: Path, records: list[dict], radius: float) -> list:
    """summary.csv, events.csv, low_adhesion.geojson (when events have positions); returns
    the spots."""
    events = [(r["bag"], e) for r in records if r["status"] == "ok" for e in r["events"]]
    spots = cluster_spots([e["latitude"] for _, e in events], [e["longitude"] for _, e in events],
                          [e["mean_mu"] for _, e in events], [b for b, _ in events],
                          [e["kind"] for _, e in events], radius)
    spot_of = {int(i): k for k, s in enumerate(spots) for i in s.members}
    with (out / "summary.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(SUMMARY_COLUMNS)
        for r in records:
            ok = r["status"] == "ok"
            w.writerow([r["bag"], r["status"], r["reason"], r["path"],
                        r.get("messages", ""), round(r.get("duration", 0.0), 6) if ok else "",
                        r.get("rejections", ""),
                        json.dumps(r.get("rejection_detail", {}), sort_keys=True) if ok else "",
                        ";".join(r.get("joints", {})), _joint_list(r, "flagged_time"),
                        _joint_list(r, "min_mu"), _joint_list(r, "mean_mu"),
                        len(r.get("events", [])) if ok else "",
                        json.dumps(r["short_events"], sort_keys=True) if ok else "",
                        r.get("positions", ""),
                        int(bool(r.get("reused"))), round(r["seconds"], 3)])
    with (out / "events.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(EVENT_COLUMNS)
        for i, (bag, e) in enumerate(events):
            placed = np.isfinite(e["latitude"])
            w.writerow([bag, e["joint"], e["kind"], f"{e['start']:.6f}", f"{e['end']:.6f}",
                        f"{e['end'] - e['start']:.6f}", f"{e['min_mu']:.6f}",
                        f"{e['mean_mu']:.6f}",
                        f"{e['latitude']:.7f}" if placed else "",
                        f"{e['longitude']:.7f}" if placed else "", spot_of.get(i, "")])
    geojson = out / "low_adhesion.geojson"
    geojson.unlink(missing_ok=True)
    if spots:
        geojson.write_text(json.dumps({"type": "FeatureCollection", "features": [
            {"type": "Feature", "id": k,
             "geometry": {"type": "Point", "coordinates": [round(s.longitude, 7),
                                                           round(s.latitude, 7)]},
             "properties": {"spot": k, "events": s.events, "bags": s.bags,
                            "worst_mu": round(s.worst_mu, 5), "kinds": s.kinds}}
            for k, s in enumerate(spots)]}, indent=1))
    return spots


def plot_map(path: Path, records: list[dict], spots: list) -> None:
    """The bags' GNSS tracks, their events and the spots (size: events, colour: worst |mu|),
    in metres east/north of the first track point."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from adhesion_sensor.core.geodesy import to_local
    tracks = [np.array(r["track"]) for r in records if r["status"] == "ok" and r["track"]]
    origin = tuple(tracks[0][0])
    fig, ax = plt.subplots(figsize=(8, 6))
    for track in tracks:
        ax.plot(*to_local(track[:, 0], track[:, 1], origin), color="0.7", lw=0.8)
    placed = [e for r in records if r["status"] == "ok" for e in r["events"]
              if np.isfinite(e["latitude"])]
    if placed:
        ax.plot(*to_local([e["latitude"] for e in placed], [e["longitude"] for e in placed],
                          origin), "k.", ms=2, label="events")
    if spots:
        x, y = to_local([s.latitude for s in spots], [s.longitude for s in spots], origin)
        sc = ax.scatter(x, y, s=[30 + 12 * s.events for s in spots],
                        c=[s.worst_mu for s in spots], cmap="autumn", vmin=0.0, vmax=0.15,
                        edgecolors="k", zorder=3, label="low-adhesion spots")
        for k, (a, b) in enumerate(zip(x, y)):
            ax.annotate(f"{k}: {spots[k].events} ev, mu {spots[k].worst_mu:.3f}", (a, b),
                        textcoords="offset points", xytext=(6, 6), fontsize=7)
        fig.colorbar(sc, ax=ax, label="worst |mu| at the spot")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"east of {origin[0]:.5f}, {origin[1]:.5f} [m]")
    ax.set_ylabel("north [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"fleet survey: {len(tracks)} bags, {len(spots)} low-adhesion spots")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def start_client(scheduler: str | None, workers: int):
    """A dask.distributed Client: of the cluster at ``scheduler``, or of a local cluster of
    ``workers`` single-threaded processes bound to 127.0.0.1 (no dashboard)."""
    from dask.distributed import Client, LocalCluster
    if scheduler:
        return Client(scheduler), None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_survey(inputs: list[str], params_file: str | Path, out_dir: str | Path,
               scheduler: str | None = None, workers: int | None = None,
               options: SurveyOptions | None = None, radius: float = 20.0, plot: bool = True,
               progress=None) -> dict:
    """The whole tool; returns the totals written to DIR/survey.json.

    Raises:
        FileNotFoundError: an INPUT does not exist, or none holds a bag.
        ValueError: bad parameters.
    """
    from dask.distributed import as_completed
    params = load_params_file(params_file)
    settings_from(params)      # bad parameters fail here, before any cluster starts
    options = options or SurveyOptions(params, events=event_settings(params))
    if options.params != params:
        raise ValueError("options.params differ from the parameters file")
    bags = find_bags(inputs)
    if not bags:
        raise FileNotFoundError(f"no bag under {', '.join(map(str, inputs))}")
    out = Path(out_dir)
    (out / "estimates").mkdir(parents=True, exist_ok=True)
    keys = bag_keys(bags)
    t0 = time.perf_counter()
    client, cluster = start_client(scheduler, workers or min(os.cpu_count() or 1, len(bags)))
    bar = progress if progress is not None else SurveyProgress(len(bags))
    records: dict[str, dict] = {}
    try:
        futures = {client.submit(survey_bag, str(b), k, str(out.resolve()), options,
                                 key=f"survey-{k}-{time.time_ns()}", pure=False): k
                   for b, k in zip(bags, keys)}
        for future in as_completed(futures):
            key = futures[future]
            try:
                record = future.result()
            except Exception as exc:   # the worker died (memory, signal): the others go on
                record = {"bag": key, "path": str(bags[keys.index(key)]), "status": "failed",
                          "reason": f"worker lost: {type(exc).__name__}: {exc}",
                          "seconds": 0.0, "reused": False}
            records[key] = record
            bar.update(record)
        workers_used = len(client.scheduler_info()["workers"])
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    ordered = [records[k] for k in keys]
    spots = write_tables(out, ordered, radius)
    map_path = out / "map.png"
    map_path.unlink(missing_ok=True)
    if plot and any(r["status"] == "ok" and r["track"] for r in ordered):
        plot_map(map_path, ordered, spots)
    seconds = time.perf_counter() - t0
    computed = [r for r in ordered if not r.get("reused") and r["status"] == "ok"]
    totals = {
        "bags": len(ordered), "ok": sum(r["status"] == "ok" for r in ordered),
        "failed": sum(r["status"] == "failed" for r in ordered),
        "reused": sum(bool(r.get("reused")) for r in ordered),
        "messages": sum(r.get("messages", 0) for r in computed),
        "events": sum(len(r.get("events", [])) for r in ordered), "spots": len(spots),
        "seconds": round(seconds, 3), "workers": workers_used,
        "scheduler": scheduler or "local",
        "messages_per_second": round(sum(r.get("messages", 0) for r in computed) / seconds, 1),
        "settings": {"topic": options.topic, "position_topic": options.position_topic,
                     "spot_radius": radius, **asdict(options.events)}}
    (out / "survey.json").write_text(json.dumps(totals, indent=2))
    return totals


def event_settings(params: dict, low_mu: float = EventSettings.low_mu) -> EventSettings:
    """Event thresholds, with mu per motor acceleration from the physical parameters."""
    axle = settings_from(params).estimator.axle
    return EventSettings(low_mu=low_mu,
                         accel_to_mu=axle.mu_per_load_torque * axle.motor_inertia)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="adhesion-survey", description=__doc__.split("\n")[0])
    parser.add_argument("inputs", nargs="+", metavar="INPUT",
                        help="bag folders, or folders searched for bags")
    parser.add_argument("--params-file", required=True,
                        help="ROS 2 parameter YAML with an adhesion_observer section")
    parser.add_argument("--out", required=True, help="output folder (reused by reruns)")
    parser.add_argument("--scheduler", default=None,
                        help="address of a running Dask scheduler (default: a local cluster)")
    parser.add_argument("--workers", type=int, default=None,
                        help="local cluster size (default: CPUs, at most one per bag)")
    parser.add_argument("--topic", default=JOINT_STATES_TOPIC, help="JointState topic")
    parser.add_argument("--position-topic", default=POSITION_TOPIC, help="NavSatFix topic")
    parser.add_argument("--low-mu", type=float, default=EventSettings.low_mu,
                        help="|mu| below which a span where more was demanded is an event")
    parser.add_argument("--spot-radius", type=float, default=20.0,
                        help="[m] events closer than this form one spot")
    parser.add_argument("--force", action="store_true", help="survey bags already done again")
    parser.add_argument("--no-map", action="store_true", help="skip map.png")
    args = parser.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        parser.error("--workers must be >= 1")
    if not (0.0 < args.low_mu < 1.0) or not args.spot_radius > 0.0:
        parser.error("--low-mu must be in (0, 1) and --spot-radius > 0")
    try:
        params = load_params_file(args.params_file)
        options = SurveyOptions(params, args.topic, args.position_topic,
                                event_settings(params, args.low_mu), args.force)
        totals = run_survey(args.inputs, args.params_file, args.out, args.scheduler,
                            args.workers, options, args.spot_radius, not args.no_map)
    except (ValueError, OSError) as exc:
        print(f"adhesion-survey: error: {exc}", file=sys.stderr)
        return 2
    print(f"{totals['bags']} bags ({totals['ok']} ok, {totals['failed']} failed, "
          f"{totals['reused']} reused), {totals['messages']} messages in {totals['seconds']} s "
          f"({totals['messages_per_second']:,.0f} messages/s, {totals['workers']} workers), "
          f"{totals['events']} events, {totals['spots']} spots -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
