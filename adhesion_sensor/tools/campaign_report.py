"""The campaign's figures: per-estimator summaries against the bars, the markdown report, the
comparison table and the CSV of every run."""

from __future__ import annotations

import math

import numpy as np

from adhesion_sensor.core.metrics import STEP_HOLD, STEP_MIN, STEP_TIME
from adhesion_sensor.tools.campaign_draw import (
    CURVES,
    DURATION,
    KINDS,
    NO_OVERRIDES,
    STARTS,
    Overrides,
)

#: Bars for the default estimator (fractions, seconds): the flag's and mu's of issue #10, the
#: transients' of issue #31, mu's under weight transfer of issue #30.
BARS = {
    "stable_flagged_share p95": 0.01, "stable_flagged_share worst": 0.05,
    "detection_delay p95 (traction)": 0.1, "detection_delay p95 (braking)": 0.1,
    "missed": 0, "steady pull rises": 0, "mu_rmse p95": 0.005,
    "mu_rmse p95 (weight transfer)": 0.005,
    "step overshoot p95": 0.10, "step settling p95": 0.06,
    "clear_delay p95": 0.05, "clear_delay worst": 0.1,
}
#: Lists of one value per event in every run record (joined by ';' in the CSV).
EVENT_LISTS = ("detection_delays", "clear_delays", "step_overshoots", "step_settlings")



def _stats(values: list[float]) -> tuple[float, float, float]:
    values = [v for v in values if v is not None and np.isfinite(v)]
    if not values:
        return math.nan, math.nan, math.nan
    return (float(np.median(values)), float(np.percentile(values, 95)), float(max(values)))


def summarise(records: list[dict], estimator: str) -> dict:
    """Median, p95 and worst of every figure of one estimator, the worst runs by name, and
    the bars (for the record)."""
    rs = [r for r in records if r["estimator"] == estimator]
    out: dict = {"runs": len(rs)}
    for key in ("mu_rmse", "mu_rmse_all", "mu_dot_mae", "stable_flagged_share", "dropped_time",
                "valid_after"):
        median, p95, worst = _stats([r[key] for r in rs])
        worst_run = max(rs, key=lambda r: r[key] if np.isfinite(r[key]) else -1)["run"] \
            if rs else None
        out[key] = {"median": median, "p95": p95, "worst": worst, "worst_run": worst_run}
    for label, braking in (("traction", False), ("braking", True)):
        delays = [(d, r["run"]) for r in rs if (r["kind"] == "braking") == braking
                  for d in r["detection_delays"]]
        median, p95, worst = _stats([d for d, _ in delays])
        out[f"detection_delay ({label})"] = {
            "median": median, "p95": p95, "worst": worst, "episodes": len(delays),
            "worst_run": max(delays)[1] if delays else None}
    clears = [(d, r["run"]) for r in rs for d in r["clear_delays"]]
    median, p95, worst = _stats([d for d, _ in clears])
    out["clear_delay"] = {"median": median, "p95": p95, "worst": worst,
                          "worst_run": max(clears)[1] if clears else None}
    for key, values in (("step_overshoot", "step_overshoots"),
                        ("step_settling", "step_settlings")):
        events = [(d, r["run"]) for r in rs for d in r[values]]
        median, p95, worst = _stats([d for d, _ in events])
        out[key] = {"median": median, "p95": p95, "worst": worst, "steps": len(events),
                    "worst_run": max(events)[1] if events else None}
    for key in ("episodes", "missed", "never_cleared", "rises", "false_rises"):
        out[key] = sum(r[key] for r in rs)
    out["missed_runs"] = [r["run"] for r in rs if r["missed"]]
    moved = [r for r in rs if r["axles"] > 1]      # campaign_draw.load_transfer
    median, p95, worst = _stats([r["mu_rmse"] for r in moved])
    out["mu_rmse (weight transfer)"] = {"median": median, "p95": p95, "worst": worst,
                                        "runs": len(moved)}
    steady = [r for r in rs if r["kind"] == "constant" and r["rail_changes"] == 0]
    out["steady pull runs"] = len(steady)
    out["steady pull rises"] = sum(r["rises"] for r in steady)
    measured = {
        "stable_flagged_share p95": out["stable_flagged_share"]["p95"],
        "stable_flagged_share worst": out["stable_flagged_share"]["worst"],
        "detection_delay p95 (traction)": out["detection_delay (traction)"]["p95"],
        "detection_delay p95 (braking)": out["detection_delay (braking)"]["p95"],
        "missed": out["missed"], "steady pull rises": out["steady pull rises"],
        "mu_rmse p95": out["mu_rmse"]["p95"],
        "mu_rmse p95 (weight transfer)": out["mu_rmse (weight transfer)"]["p95"],
        "step overshoot p95": out["step_overshoot"]["p95"],
        "step settling p95": out["step_settling"]["p95"],
        "clear_delay p95": out["clear_delay"]["p95"],
        "clear_delay worst": out["clear_delay"]["worst"]}
    out["bars"] = {k: {"bar": BARS[k], "measured": v,
                       "met": (None if not np.isfinite(v) else bool(v <= BARS[k]))
                       if isinstance(v, float) else v <= BARS[k]}
                   for k, v in measured.items()}
    return out


# ------------------------------------------------------------------------------ report

def _ms(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{1000 * value:.0f} ms"


def _pct(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{100 * value:.2f} %"


def _num(value: float) -> str:
    return "-" if not np.isfinite(value) else f"{value:.4f}"


def report_markdown(records: list[dict], estimators: tuple[str, ...], seed: int,
                    header: str, overrides: Overrides = NO_OVERRIDES) -> str:
    """results/campaign.md: ranges (``overrides`` in place), per-estimator median / p95 /
    worst with the worst runs named, and the bars of the default estimator."""
    runs = len({r["index"] for r in records})
    ranges = overrides.ranges()
    lines = [header, "", f"{runs} runs drawn with seed {seed} from these ranges "
             "(`adhesion_sensor/tools/campaign.py`, `RANGES`, `draw_scenario`): "
             + ", ".join(f"{k} {v}" for k, v in ranges.items())
             + f"; curves {', '.join(CURVES)}; torque profiles {', '.join(KINDS)}; starts "
             f"{', '.join(STARTS)}; {DURATION:.0f} s published per run; rail changes dry/wet/"
             "leaves, abrupt (0.5 m) or gradual (5-40 m); weight transfer on every multi-axle "
             "run. Observer settings: the four physical parameters of the run (and its weight "
             "transfer coefficients), everything else default.", "",
             "A run is named `campaign_<seed>_<index>_<kind>_<curve>`; replay one with "
             "`adhesion-benchmark campaign --seed S --only INDEX --write-bags DIR` and "
             "`adhesion-replay DIR/<name> ...`.", ""]
    lines += [*comparison_table(records, estimators), ""]
    for name in estimators:
        s = summarise(records, name)
        lines += [f"## Estimator `{name}`", "",
                  "| figure | median | p95 | worst | worst run |", "|---|---|---|---|---|"]
        for key, label, fmt in (("mu_rmse", "μ RMSE (valid, without 0.2 s after abrupt "
                                 "changes)", _num),
                                ("mu_rmse_all", "μ RMSE (every valid sample)", _num),
                                ("mu_dot_mae", "dμ/dt mean abs error [1/s]", _num),
                                ("stable_flagged_share", "flagged share of stable time", _pct),
                                ("detection_delay (traction)", "detection delay, traction", _ms),
                                ("detection_delay (braking)", "detection delay, braking", _ms),
                                ("clear_delay", "clear delay after re-adhesion", _ms),
                                ("step_overshoot", "step overshoot (share of the step)", _pct),
                                ("step_settling", "step settling to within 5 %", _ms),
                                ("dropped_time", "flag down past the peak after detection "
                                 "(per run)", _ms),
                                ("valid_after", "valid after start", _ms)):
            v = s[key]
            lines.append(f"| {label} | {fmt(v['median'])} | {fmt(v['p95'])} | "
                         f"{fmt(v['worst'])} | {v['worst_run'] or '-'} |")
        ep_t = s["detection_delay (traction)"]["episodes"]
        ep_b = s["detection_delay (braking)"]["episodes"]
        lines += ["", f"Slip episodes (past the peak by > 0.2 m/s of creep): {s['episodes']} "
                  f"({ep_t} detected in traction, {ep_b} in braking), missed {s['missed']}"
                  + (f" (runs: {', '.join(sorted(set(s['missed_runs'])))})"
                     if s["missed_runs"] else "")
                  + f"; never cleared after re-adhesion {s['never_cleared']}; flag rises "
                  f"{s['rises']}, of which at a stable sample {s['false_rises']}; steady pulls "
                  f"at constant torque without rail change: {s['steady pull runs']} runs, "
                  f"{s['steady pull rises']} rises. Abrupt steps of the true μ (≥ "
                  f"{STEP_MIN} within {1000 * STEP_TIME:.0f} ms, then level for "
                  f"{1000 * STEP_HOLD:.0f} ms; `metrics.step_responses`): "
                  f"{s['step_overshoot']['steps']}. Weight transfer (every multi-axle run, "
                  "its coefficients given to the observer; `campaign_draw.load_transfer`): "
                  f"{s['mu_rmse (weight transfer)']['runs']} runs, worst axle's μ RMSE "
                  f"median {_num(s['mu_rmse (weight transfer)']['median'])}, p95 "
                  f"{_num(s['mu_rmse (weight transfer)']['p95'])}, worst "
                  f"{_num(s['mu_rmse (weight transfer)']['worst'])}.", ""]
        if name == estimators[0]:
            lines += ["| bar (issues #10, #30, #31) | bar | measured | met |", "|---|---|---|---|"]
            for key, bar in s["bars"].items():
                shown, limit = (_bar_value(key, bar[k]) for k in ("measured", "bar"))
                met = "n/a (no such episode)" if bar["met"] is None else (
                    "yes" if bar["met"] else "**no**")
                lines.append(f"| {key} | {limit} | {shown} | {met} |")
            lines.append("")
    worst = sorted((r for r in records if r["estimator"] == estimators[0]),
                   key=lambda r: -r["stable_flagged_share"])[:5]
    lines += [f"Worst runs by flagged stable time ({estimators[0]}): "
              + ", ".join(f"{r['run']} ({_pct(r['stable_flagged_share'])})" for r in worst),
              ""]
    return "\n".join(lines)


def _bar_value(key: str, value) -> str:
    if "share" in key or "overshoot" in key:
        return _pct(value)
    if "delay" in key or "settling" in key:
        return _ms(value)
    return _num(value) if "rmse" in key else str(value)


def comparison_table(records: list[dict], estimators: tuple[str, ...]) -> list[str]:
    """Markdown lines: every estimator (and parameter-error variant) side by side on the same
    runs, with its CPU time per axle-sample (estimation and scoring, this machine)."""
    lines = ["## Every estimator on the same runs", "",
             "| estimator | μ RMSE median / p95 | dμ/dt abs error p95 [1/s] | flagged stable "
             "time p95 / worst | detection p95 traction / braking | missed | rises at a "
             "stable sample | clear delay p95 / worst | step overshoot median / p95 | step "
             "settling p95 | CPU per axle-sample |", "|---|---|---|---|---|---|---|---|---|---|"
             "---|"]
    for name in estimators:
        s = summarise(records, name)
        rs = [r for r in records if r["estimator"] == name]
        work = sum(r["samples"] * r["axles"] for r in rs)
        cpu = sum(r["estimate_seconds"] for r in rs) / work if work else math.nan
        lines.append(
            f"| {name} | {_num(s['mu_rmse']['median'])} / {_num(s['mu_rmse']['p95'])} | "
            f"{_num(s['mu_dot_mae']['p95'])} | {_pct(s['stable_flagged_share']['p95'])} / "
            f"{_pct(s['stable_flagged_share']['worst'])} | "
            f"{_ms(s['detection_delay (traction)']['p95'])} / "
            f"{_ms(s['detection_delay (braking)']['p95'])} | {s['missed']} | "
            f"{s['false_rises']} | {_ms(s['clear_delay']['p95'])} / "
            f"{_ms(s['clear_delay']['worst'])} | {_pct(s['step_overshoot']['median'])} / "
            f"{_pct(s['step_overshoot']['p95'])} | {_ms(s['step_settling']['p95'])} | "
            f"{1e6 * cpu:.1f} µs |")
    return lines


def write_csv(records: list[dict], path) -> None:
    """One row per run and estimator (delays as ';'-joined lists)."""
    import csv
    keys = [k for k in records[0] if k not in EVENT_LISTS]
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow([*keys, *EVENT_LISTS])
        for r in records:
            writer.writerow([r[k] for k in keys]
                            + [";".join(f"{d:.4f}" for d in r[k]) for k in EVENT_LISTS])
