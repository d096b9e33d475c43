"""The fleet survey's outputs from the bags' results: the summary and events tables, the
low-adhesion spots (GeoJSON) and the map."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from adhesion_sensor.core.survey_events import (
    EVENT_COLUMNS,
    cluster_spots,
)

SUMMARY_COLUMNS = ("bag", "status", "reason", "path", "messages", "duration", "rejections",
                   "rejection_detail", "joints", "flagged_time", "min_mu", "mean_mu", "events",
                   "short_events", "positions", "reused", "seconds")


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
