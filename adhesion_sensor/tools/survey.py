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
import hashlib
import json
import logging
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from adhesion_sensor.core.parameters import load_params_file, settings_from
from adhesion_sensor.core.survey_events import (
    EventSettings,
)
from adhesion_sensor.io.bagio import JOINT_STATES_TOPIC, POSITION_TOPIC
from adhesion_sensor.tools.survey_bag import SurveyOptions, survey_bag
from adhesion_sensor.tools.survey_outputs import plot_map, write_tables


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
    settings = settings_from(params)
    axle = settings.estimator.axle
    ratio = axle.mu_per_load_torque * axle.motor_inertia
    if np.ndim(ratio):
        return EventSettings(low_mu=low_mu, accel_to_mu=float(np.max(ratio)),
                             joint_accel_to_mu=dict(zip(settings.joints, map(float, ratio))))
    return EventSettings(low_mu=low_mu, accel_to_mu=ratio)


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
