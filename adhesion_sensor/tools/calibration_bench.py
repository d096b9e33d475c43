"""``adhesion-benchmark calibration``: adhesion-calibrate on commissioning runs of the
campaign's vehicles (issue #30).

Each run takes vehicle ``index`` of campaign ``seed`` (``campaign_draw``: its vehicle without
weight transfer, axles, curve family, encoder, torque noise, stamp jitter; recorded at its rate
up to MAX_RATE) and drives the commissioning run of ``commissioning_run``
(``adhesion_sim.commissioning``): COAST seconds
coasting from 30 m/s with GNSS (2 m RMS per axis at 10 Hz), then a slip test on a wet section:
the torque 15 % above the wet peak (at 15 m/s, and with the torque that accelerates the train
with the wheel), twelve 20 % torque cuts of 0.25 s every 0.5 s while the wheels slip, eased
off. The observer starts from a datasheet off by J_m x U(0.7, 1.3) and r x U(0.96, 1.04); the
report gives each calibrated value's error and whether its 95 % interval holds the plant's
value.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from adhesion_sensor.tools.bench_common import machine, scenario_key
from adhesion_sensor.tools.calibrate import calibrate
from adhesion_sensor.tools.campaign_draw import draw_scenario
from adhesion_sim.commissioning import commissioning

MAX_RATE = 1000.0   # [Hz] commissioning recordings are made at most this fast
ERRORS = {"motor_inertia": (0.7, 1.3), "wheel_radius": (0.96, 1.04)}
BARS = {"motor_inertia": 0.05, "wheel_radius": 0.005}


def commissioning_run(seed: int, index: int) -> dict:
    """The commissioning scenario of campaign vehicle (seed, index) (module docstring)."""
    drawn = draw_scenario(seed, index)
    # without the run's weight transfer: the fits take T_L from the data, not the load
    drawn["vehicle"].pop("load_transfer", None)
    rate = min(drawn["publish_rate"], MAX_RATE)
    return {**drawn, **commissioning(drawn["vehicle"], drawn["adhesion_model"], seed=index),
            "name": f"commissioning_{seed}_{index}",
            "description": f"commissioning run of campaign vehicle {seed}/{index}",
            "publish_rate": rate,
            "sensors": {**drawn["sensors"],
                        "stamp_jitter": drawn["sensors"]["stamp_jitter"]
                        * drawn["publish_rate"] / rate}}


def datasheet(vehicle: dict, seed: int, index: int) -> dict[str, float]:
    """The observer's J_m and r before calibration for campaign vehicle (seed, index): the
    plant's, off by the factors ERRORS draws."""
    rng = np.random.default_rng([seed, index, 30])
    return {name: vehicle[name] * float(rng.uniform(*ERRORS[name])) for name in ERRORS}


def cached_bag_path(data: dict, folder: Path) -> Path:
    """Where ``commissioning_bag`` keeps the bag of scenario ``data`` in ``folder``."""
    return folder / f"{data['name']}_{scenario_key(data)}"


def commissioning_bag(data: dict, folder: Path) -> Path:
    """The bag of commissioning scenario ``data`` in ``folder``, written unless a bag of the
    same scenario is there (named by a hash of ``data``; the simulator's code is not part of
    the name: empty the folder after changing it)."""
    from adhesion_sim.offline import write_scenario_bag
    from adhesion_sim.scenario import parse_scenario
    bag = cached_bag_path(data, folder)
    if not bag.exists():
        partial = folder / f"{bag.name}.partial"
        shutil.rmtree(partial, ignore_errors=True)
        folder.mkdir(parents=True, exist_ok=True)
        write_scenario_bag(parse_scenario(data, data["name"]), partial, truth=False)
        partial.replace(bag)
    return bag


def run_one(seed: int, index: int, cache: Path | None = None) -> list[dict]:
    """Simulate, calibrate and score vehicle (seed, index): one row per axle and value.
    ``cache``: keep the commissioning bag in this folder and reuse it (``commissioning_bag``)."""
    data = commissioning_run(seed, index)
    vehicle = data["vehicle"]
    datasheet_values = datasheet(vehicle, seed, index)
    with tempfile.TemporaryDirectory() as tmp:
        bag = commissioning_bag(data, Path(tmp) if cache is None else Path(cache))
        result = calibrate([bag], {**datasheet_values, "gear_ratio": vehicle["gear_ratio"],
                                   "axle_load": vehicle["axle_load"],
                                   "expected_rate": data["publish_rate"]})
    rows = []
    for joint, axle in result["axles"].items():
        for name, entry in axle.items():
            true = vehicle[name]
            value = entry.get("value", float("nan"))
            rows.append({"index": index, "joint": joint, "value_name": name, "true": true,
                         "datasheet": datasheet_values[name],
                         "calibrated": entry["calibrated"],
                         "value": value, "error": value / true - 1.0,
                         "ci95": entry.get("ci95", float("nan")),
                         "covered": abs(value - true) <= entry.get("ci95", float("nan")),
                         "rate": data["publish_rate"],
                         "counts": data["sensors"]["encoder_counts"],
                         "noise": data["sensors"]["torque_noise_relative"],
                         "findings": len(result["findings"])})
    return rows


def run_calibration(out: Path, runs: int, seed: int, workers: int,
                    cache: Path | None = None) -> None:
    """Run ``runs`` commissioning vehicles on ``workers`` processes (``cache``: ``run_one``);
    writes ``out``/calibration.md and .csv."""
    import csv
    t0 = time.perf_counter()
    reused = 0 if cache is None else sum(
        cached_bag_path(commissioning_run(seed, i), Path(cache)).exists() for i in range(runs))
    rows: list[dict] = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for done, part in enumerate(pool.map(run_one, [seed] * runs, range(runs),
                                                      [cache] * runs), 1):
            rows += part
            if done % 10 == 0:
                print(f"  {done}/{runs} vehicles ({time.perf_counter() - t0:.0f} s)", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "calibration.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    text = report(rows, f"`adhesion-benchmark calibration --runs {runs} --seed {seed}` on "
                        f"{machine()}, {time.strftime('%Y-%m-%d')}, "
                        f"{time.perf_counter() - t0:.0f} s (simulation and bag writing of "
                        f"{runs - reused} runs, {reused} bags read from --cache; calibration "
                        f"of every run, {workers} processes).")
    (out / "calibration.md").write_text(text)
    print(text)


def report(rows: list[dict], header: str) -> str:
    """calibration.md of the benchmark's rows (as run, or read back from calibration.csv)."""
    return "\n".join(["# Commissioning: adhesion-calibrate on the campaign's vehicles\n",
                      header + "\n", __doc__.split("\n\n", 1)[1].strip(), "",
                      *summary_lines(rows)]) + "\n"


def summary_lines(rows: list[dict]) -> list[str]:
    """Markdown lines of the benchmark's rows: per value the errors against the bars, what
    was not calibrated, the worst five."""
    def flag(r, key):
        return r[key] in (True, "True")

    lines = ["| value | axles | calibrated | abs(error) median | p95 | worst | within bar | "
             "95 % interval holds the plant's value | vehicles with every axle within bar |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, bar in BARS.items():
        sel = [r for r in rows if r["value_name"] == name]
        ok = [r for r in sel if flag(r, "calibrated")]
        err = np.abs([float(r["error"]) for r in ok])
        vehicles: dict = {}
        for r in sel:
            vehicles.setdefault(r["index"], []).append(
                flag(r, "calibrated") and abs(float(r["error"])) <= bar)
        good = sum(all(v) for v in vehicles.values())
        share = f"{good} of {len(vehicles)} ({100 * good / len(vehicles):.1f} %)"
        lines.append(
            f"| {name} | {len(sel)} | {len(ok)} | {100 * np.median(err):.2f} % | "
            f"{100 * np.quantile(err, 0.95):.2f} % | {100 * err.max():.2f} % | "
            f"{100 * np.mean(err <= bar):.1f} % of the calibrated (bar {100 * bar:g} %) | "
            f"{100 * np.mean([flag(r, 'covered') for r in ok]):.1f} % | {share} |" if ok else
            f"| {name} | {len(sel)} | 0 | - | - | - | - | - | 0 |")
    missed = [r for r in rows if not flag(r, "calibrated")]
    if missed:
        by_value: dict = {}
        for r in missed:
            by_value.setdefault(r["value_name"], set()).add(int(r["index"]))
        lines += ["", "Not calibrated (the datasheet value kept, with the reason in the report): "
                  + "; ".join(f"{name}: {sum(r['value_name'] == name for r in missed)} axles "
                              f"of {len(runs)} vehicles" for name, runs in by_value.items())
                  + " (calibration.csv lists them)."]
    worst = sorted((r for r in rows if flag(r, "calibrated")),
                   key=lambda r: -abs(float(r["error"])))[:5]
    lines += ["", "Worst five: " + "; ".join(
        f"vehicle {r['index']} {r['joint']} {r['value_name']} {100 * float(r['error']):+.2f} % "
        f"({float(r['rate']):g} Hz, {r['counts']} counts, torque noise "
        f"{100 * float(r['noise']):.1f} %)" for r in worst) + "."]
    return lines
