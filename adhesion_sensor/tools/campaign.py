"""Randomised flag-and-accuracy campaign (issue #10): scenarios drawn from documented ranges,
run offline through the simulator and the same ``AdhesionPipeline`` as the node, scored against
the truth with ``metrics.flag_metrics`` and the accuracy figures.

Every run is reproducible from (seed, index): ``draw_scenario(seed, index)`` returns the
scenario as the plain YAML mapping ``adhesion_sim.scenario.parse_scenario`` reads, so a worst
run can be written out and replayed (``--write-worst DIR``).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adhesion_sensor.core.metrics import flag_metrics
from adhesion_sensor.core.parameters import ObserverSettings, settings_from
from adhesion_sensor.core.pipeline import AdhesionPipeline
from adhesion_sensor.tools.bench_common import PARAMETER_ERRORS
from adhesion_sim.adhesion_curves import MODELS
from adhesion_sim.scenario import Scenario
from adhesion_sim.simulation import Simulation

#: Samples after the estimate turns valid, and after an abrupt change of the curve under the
#: wheel (the start of a rail blend, a re-adhesion: the end of a negative-slope run), that the
#: accuracy figures skip [s]; ``mu_rmse_all`` scores them too (the flag metrics score
#: everything after valid).
ACCURACY_SKIP = 0.5
RAIL_CHANGE_SETTLE = 0.2


@dataclass
class AxleRun:
    """Series of one axle of one run: truth and estimate per published sample."""

    stamp: np.ndarray
    mu: np.ndarray
    mu_dot: np.ndarray
    slope: np.ndarray
    mu_max: np.ndarray
    creep: np.ndarray
    blending: np.ndarray
    mu_est: np.ndarray
    mu_dot_est: np.ndarray
    peak: np.ndarray
    valid: np.ndarray


@dataclass
class Recording:
    """A simulated run as a sensor records it: stamps, angles and torques (samples x axles),
    and the truth of every axle (arrays of the same shape)."""

    joints: list[str]
    stamp: np.ndarray
    theta: np.ndarray
    torque: np.ndarray
    truth: dict[str, np.ndarray]
    blending: np.ndarray


def record(scenario: Scenario) -> Recording:
    """Simulate ``scenario`` (its published samples)."""
    samples = list(Simulation(scenario).run())
    truth = {name: np.array([getattr(s.truth, name) for s in samples])
             for name in ("mu", "mu_dot", "slope", "mu_max", "creep_speed")}
    return Recording(
        joints=list(scenario.joints), stamp=np.array([s.time for s in samples]),
        theta=np.array([s.motor_angle for s in samples]),
        torque=np.array([s.motor_torque for s in samples]), truth=truth,
        blending=np.array([["->" in c for c in s.truth.rail_condition] for s in samples]))


def cached_record(scenario: Scenario, data: dict, cache: Path | None) -> Recording:
    """``record(scenario)``, kept in the folder ``cache`` (None: not kept) under a name that
    changes with the drawn scenario ``data``. The simulator's code is not part of the name:
    empty the folder after changing it."""
    if cache is None:
        return record(scenario)
    key = hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()
    path = Path(cache) / f"{data['name']}_{key[:12]}.npz"
    if path.exists():
        with np.load(path) as f:
            return Recording(joints=list(f["joints"]), stamp=f["stamp"], theta=f["theta"],
                             torque=f["torque"], blending=f["blending"],
                             truth={k[6:]: f[k] for k in f.files if k.startswith("truth_")})
    rec = record(scenario)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(".partial.npz")
    np.savez(partial, joints=np.array(rec.joints), stamp=rec.stamp, theta=rec.theta,
             torque=rec.torque, blending=rec.blending,
             **{f"truth_{k}": v for k, v in rec.truth.items()})
    partial.replace(path)
    return rec


def estimate(rec: Recording, settings: ObserverSettings) -> list[AxleRun]:
    """Run the pipeline over a recording (one block, as the replay tool does; message by
    message where the gate refuses the block)."""
    stamp, theta, torque, joints = rec.stamp, rec.theta, rec.torque, rec.joints
    pipeline = AdhesionPipeline(settings)
    m, n = theta.shape
    rows = np.full((m, 4, n), np.nan)      # mu, mu_dot, peak, valid
    first = pipeline.process(stamp[0], joints, theta[0], torque[0])
    if first is not None:
        _fill(rows, 0, first.joints, joints, first.output)
    block = pipeline.process_block(stamp[1:], joints, theta[1:], torque[1:]) if m > 1 else None
    if block is not None:
        index = 1 + (np.arange(m - 1) if block.index is None else block.index)
        for r, name in enumerate(("mu", "mu_dot", "peak", "converged")):
            values = block.column(name).astype(float)
            rows[index, r] = values if block.active is None else \
                np.where(block.active, values, np.nan)
    else:
        for k in range(1, m):
            out = pipeline.process(stamp[k], joints, theta[k], torque[k])
            if out is not None:
                _fill(rows, k, out.joints, joints, out.output)
    t = rec.truth
    return [AxleRun(stamp=stamp, mu=t["mu"][:, i], mu_dot=t["mu_dot"][:, i],
                    slope=t["slope"][:, i], mu_max=t["mu_max"][:, i],
                    creep=t["creep_speed"][:, i], blending=rec.blending[:, i],
                    mu_est=rows[:, 0, i], mu_dot_est=rows[:, 1, i],
                    peak=np.nan_to_num(rows[:, 2, i]) == 1.0,
                    valid=np.nan_to_num(rows[:, 3, i]) == 1.0) for i in range(n)]


def _fill(rows, k, out_joints, joints, output) -> None:
    for j, name in enumerate(out_joints):
        i = joints.index(name)
        rows[k, :, i] = (output.estimate.mu[j], output.estimate.mu_dot[j], output.peak[j],
                         output.valid[j])


def accuracy_mask(run: AxleRun) -> np.ndarray:
    """Samples the accuracy figures score: valid, ``ACCURACY_SKIP`` after first turning valid,
    outside ``RAIL_CHANGE_SETTLE`` after the start of each rail blend and after each
    re-adhesion."""
    t = run.stamp
    if not run.valid.any():
        return np.zeros(t.size, bool)
    mask = run.valid & (t >= t[np.argmax(run.valid)] + ACCURACY_SKIP)
    before = np.concatenate([[False], run.blending[:-1]])
    negative = run.slope < 0
    readhered = ~negative & np.concatenate([[False], negative[:-1]])
    for k in np.flatnonzero((run.blending & ~before) | readhered):
        mask &= ~((t >= t[k]) & (t <= t[k] + RAIL_CHANGE_SETTLE))
    return mask


def score(run: AxleRun) -> dict:
    """Accuracy and flag figures of one axle run."""
    mask = accuracy_mask(run)
    err = run.mu_est[mask] - run.mu[mask]
    valid_err = run.mu_est[run.valid] - run.mu[run.valid]
    rate_err = run.mu_dot_est[mask] - run.mu_dot[mask]
    mean_rate = float(np.mean(np.abs(run.mu_dot[mask]))) if mask.any() else math.nan
    flag = flag_metrics(run.stamp, run.slope, run.mu, run.mu_max, run.creep, run.peak,
                        run.valid)
    valid_at = float(run.stamp[np.argmax(run.valid)] - run.stamp[0]) if run.valid.any() \
        else math.nan
    return {
        "mu_rmse": float(np.sqrt(np.mean(err ** 2))) if mask.any() else math.nan,
        "mu_rmse_all": float(np.sqrt(np.mean(valid_err ** 2))) if valid_err.size else math.nan,
        "mu_dot_mae": float(np.mean(np.abs(rate_err))) if mask.any() else math.nan,
        "mu_dot_relative": float(np.mean(np.abs(rate_err))) / mean_rate
        if mask.any() and mean_rate > 0 else math.nan,
        "valid_after": valid_at,
        **flag.as_dict(),
    }


#: Documented ranges of the campaign (docs/flag.md); uniform unless stated.
RANGES = {
    "axle_load": (16_000.0, 32_000.0),          # W [kg]
    "wheel_radius": (0.45, 0.65),               # r [m]
    "gear_ratio": (2.5, 7.0),                   # R_g [-]
    "motor_inertia": (5.0, 60.0),               # J_m [kg m^2], log-uniform
    "train_mass_per_axle": (None, 150_000.0),   # from a light engine (= W) up [kg]
    "gradient": (-0.02, 0.02),                  # [-]
    "publish_rate": (500.0, 20_000.0),          # [Hz], log-uniform
    "encoder_counts": (1024, 4096, 16384, 65536),
    "torque_noise_relative": (0.0, 0.03),       # RMS share of |T_m|
    "stamp_jitter": (0.0, 0.1),                 # RMS share of the period
    "initial_speed": (3.0, 30.0),               # [m/s] (standstill starts: 0.5 m/s)
}
KINDS = ("constant", "notches", "ramp_past_peak", "braking", "cut", "rail_change")
STARTS = ("standstill", "pulling", "moving")
DURATION = 8.0                                  # [s] published time of every run


def _peak_mu(model: str, condition: str, speed: float) -> float:
    from adhesion_sim.adhesion_curves import BlendedCurve, CurveParams
    params = CurveParams.for_conditions(model, [condition])
    return float(BlendedCurve(params, params, np.ones(1)).peak(max(speed, 1.0))[1][0])


def _stiffness(model: str, conditions: list[str], speed: float) -> float:
    """Largest slope d(mu)/dv_s [s/m] near zero creep of these conditions at ``speed``."""
    from adhesion_sim.adhesion_curves import BlendedCurve, CurveParams
    params = CurveParams.for_conditions(model, conditions)
    curve = BlendedCurve(params, params, np.ones(len(conditions)))
    v_s = np.full(len(conditions), 1e-3)
    return float(np.max(curve.slope(v_s, max(speed, 0.1))))


def draw_scenario(seed: int, index: int) -> dict:
    """Scenario ``index`` of campaign ``seed`` as a scenario mapping (YAML-ready)."""
    rng = np.random.default_rng([seed, index])
    uniform = lambda key: float(rng.uniform(*RANGES[key]))  # noqa: E731
    w = uniform("axle_load")
    vehicle = {"axle_load": round(w), "wheel_radius": round(uniform("wheel_radius"), 3),
               "gear_ratio": round(uniform("gear_ratio"), 2),
               "motor_inertia": round(float(np.exp(rng.uniform(*np.log(RANGES["motor_inertia"])))),
                                      1),
               "train_mass_per_axle": round(w if rng.random() < 0.25 else
                                            float(rng.uniform(w, RANGES["train_mass_per_axle"][1]))
                                            )}
    model = str(rng.choice(MODELS))
    kind = str(rng.choice(KINDS))
    start = str(rng.choice(STARTS))
    n_axles = int(rng.choice([1, 1, 1, 2, 4, 6]))
    rate = float(np.exp(rng.uniform(*np.log(RANGES["publish_rate"]))))
    rate = round(rate, -1) if rate < 5000 else round(rate, -2)
    rail = str(rng.choice(["dry", "dry", "wet", "leaves"]))
    speed = 0.5 if start == "standstill" and kind != "braking" else uniform("initial_speed")
    if kind == "braking":
        speed = max(speed, 15.0)
    warm = 2.0 if start == "pulling" else 0.0
    mu_peak = _peak_mu(model, rail, speed)
    per_mu = w * 9.81 * vehicle["wheel_radius"] / vehicle["gear_ratio"]   # T_L per mu [N m]
    t0, t1 = warm, warm + DURATION
    share = float(rng.uniform(0.3, 0.8))
    level = share * mu_peak * per_mu

    def at(t):
        return round(t0 + t, 3)

    changes = []
    blend = 0.5
    if kind == "constant":
        points = [[0.0, level], [t1, level]]
    elif kind == "notches":
        levels = rng.uniform(0.2, 0.85, 4) * mu_peak * per_mu
        points = [[0.0, level]]
        for k, value in enumerate(levels):
            t = at(1.0 + 1.6 * k)
            points += [[t, points[-1][1]], [round(t + 0.05, 3), float(value)]]
        points.append([t1, points[-1][1]])
    elif kind == "ramp_past_peak":
        over = float(rng.uniform(1.05, 1.5)) * mu_peak * per_mu
        t_over = at(float(rng.uniform(1.5, 3.0)))
        t_cut = round(t_over + float(rng.uniform(0.3, 1.2)), 3)     # the driver's reaction
        points = [[0.0, level], [at(0.5), level], [t_over, over], [t_cut, over],
                  [round(t_cut + 0.1, 3), 0.0], [t1, 0.0]]   # cut: the rest set below
    elif kind == "braking":
        over = -float(rng.uniform(0.5, 1.5)) * mu_peak * per_mu
        t_ease = at(float(rng.uniform(1.8, 2.7)))
        points = [[0.0, -level], [at(0.5), -level], [at(1.5), over], [t_ease, over],
                  [round(t_ease + 0.1, 3), 0.0], [t1, 0.0]]   # eased: the rest set below
    elif kind == "cut":
        t_cut = at(float(rng.uniform(1.0, 3.0)))
        t_back = round(t_cut + float(rng.uniform(0.5, 2.0)), 3)
        points = [[0.0, level], [t_cut, level], [round(t_cut + 0.05, 3), 0.0],
                  [t_back, 0.0], [round(t_back + 0.5, 3), level], [t1, level]]
    else:  # rail_change at a steady pull, abrupt or gradual, in either direction
        points = [[0.0, level], [t1, level]]
    if kind in ("rail_change", "constant", "notches", "braking") and rng.random() < 0.6:
        others = [c for c in ("dry", "wet", "leaves") if c != rail]
        blend = 0.5 if rng.random() < 0.5 else float(round(rng.uniform(5.0, 40.0), 1))
        # braking: the change comes while the brake is applied (a slide onto wet rail or
        # leaves, as wheel-slide protection meets it), before the brake is eased
        when = rng.uniform(1.0, 1.7) if kind == "braking" else rng.uniform(1.5, 4.0)
        changes.append({"condition": str(rng.choice(others)), "at_time": at(float(when))})
        if rng.random() < 0.5:
            changes.append({"condition": rail, "at_time": at(float(rng.uniform(5.0, 7.0)))})
    if start == "standstill" and kind != "braking":
        points = [[0.0, 0.0], [at(0.3), points[0][1]]] + [p for p in points if p[0] > at(0.3)]
    conditions = sorted({rail, *(c["condition"] for c in changes)})
    if kind in ("ramp_past_peak", "braking"):
        # after the slip or slide the torque rests well below every rail's peak (a wheel
        # under a brake torque beyond adhesion would otherwise be driven backwards)
        lowest = min(_peak_mu(model, c, speed) for c in conditions)
        points[-2][1] = points[-1][1] = float(np.sign(level) * np.sign(points[1][1]) * 0.3
                                             * lowest * per_mu)
    counts = int(rng.choice(RANGES["encoder_counts"]))
    noise = round(uniform("torque_noise_relative"), 4)
    jitter = uniform("stamp_jitter") / rate
    low_speed = max(0.1, speed - 3.0 * (t1 if kind == "braking" else 0.0))
    stiffness = (w * 9.81 * vehicle["wheel_radius"] ** 2
                 / (vehicle["gear_ratio"] ** 2 * vehicle["motor_inertia"])
                 * _stiffness(model, conditions, low_speed))
    step = min(50e-6, 1.0 / rate, 1.0 / stiffness)       # RK4 well inside its stability
    return {
        "name": f"campaign_{seed}_{index}_{kind}_{model}",
        "description": f"campaign seed {seed} run {index}: {kind}, {start} start, {model} "
                       f"curve, {rail} rail",
        "duration": t1, "publish_from": warm, "n_axles": n_axles, "publish_rate": rate,
        "integration_step": float(f"{step:.3g}"), "initial_speed": round(speed, 2),
        "gradient": round(uniform("gradient"), 4), "vehicle": vehicle,
        "adhesion_model": model,
        "torque": {"type": "piecewise_linear",
                   "points": [[round(float(t), 3), round(float(v), 1)] for t, v in points]},
        "rail": {"initial": rail, "blend_length": blend, "changes": changes},
        "sensors": {"encoder_counts": counts, "torque_noise_relative": noise,
                    "stamp_jitter": float(f"{jitter:.3g}"), "seed": index},
    }


def default_settings(vehicle, estimator: str = "smo") -> ObserverSettings:
    """Observer settings from the four physical parameters only (everything else default);
    ``estimator`` may be a ``variant`` label: its J_m and W off the vehicle's."""
    name, inertia, load = variant(estimator)
    return settings_from({"motor_inertia": vehicle.motor_inertia * inertia,
                          "gear_ratio": vehicle.gear_ratio,
                          "wheel_radius": vehicle.wheel_radius,
                          "axle_load": vehicle.axle_load * load, "estimator": name})


def variants(estimator: str) -> list[str]:
    """Labels of ``estimator`` with each of the benchmarks' parameter errors, e.g.
    'smo [J_m +20 %]'."""
    return [f"{estimator} [{label}]" for label, _, _ in PARAMETER_ERRORS]


def variant(label: str) -> tuple[str, float, float]:
    """(estimator, J_m factor, W factor) of an estimator name or a ``variants`` label."""
    if "[" not in label:
        return label, 1.0, 1.0
    name, error = label[:-1].split(" [", 1)
    for text, inertia, load in PARAMETER_ERRORS:
        if text == error:
            return name, inertia, load
    raise ValueError(f"unknown parameter error in {label!r}")


# ------------------------------------------------------------------------------ running

#: Flag bars of issue #10 for the default estimator (fractions, seconds).
BARS = {
    "stable_flagged_share p95": 0.01, "stable_flagged_share worst": 0.05,
    "detection_delay p95 (traction)": 0.1, "detection_delay p95 (braking)": 0.1,
    "missed": 0, "steady pull rises": 0, "mu_rmse p95": 0.005,
}


def run_one(seed: int, index: int, estimators: tuple[str, ...] = ("smo",),
            cache: Path | None = None) -> list[dict]:
    """Run ``index`` of campaign ``seed`` through every estimator; one record per estimator
    (worst axle, or the total over axles for counts). ``cache``: ``cached_record``."""
    import time

    from adhesion_sim.scenario import parse_scenario
    data = draw_scenario(seed, index)
    scenario = parse_scenario(data, data["name"])
    t0 = time.perf_counter()
    recording = cached_record(scenario, data, cache)
    simulated = time.perf_counter() - t0
    records = []
    for name in estimators:
        t0 = time.perf_counter()
        axles = [score(r) for r in estimate(recording, default_settings(scenario.vehicle, name))]

        def finite(key: str, axles=axles) -> list:
            return [a[key] for a in axles if a[key] is not None and np.isfinite(a[key])]

        kind = data["name"].split("_", 3)[3].rsplit("_", 1)[0]
        records.append({
            "seed": seed, "index": index, "run": data["name"], "estimator": name, "kind": kind,
            "model": data["adhesion_model"], "rate": data["publish_rate"],
            "axles": data["n_axles"], "encoder_counts": data["sensors"]["encoder_counts"],
            "torque_noise": data["sensors"]["torque_noise_relative"],
            "rail_changes": len(data["rail"]["changes"]), "start": data["description"].split(
                ", ")[1].split()[0],
            "mu_rmse": max(finite("mu_rmse"), default=math.nan),
            "mu_rmse_all": max(finite("mu_rmse_all"), default=math.nan),
            "mu_dot_mae": max(finite("mu_dot_mae"), default=math.nan),
            "valid_after": max(finite("valid_after"), default=math.nan),
            "stable_flagged_share": max(a["stable_flagged_share"] for a in axles),
            "rises": sum(a["rises"] for a in axles),
            "false_rises": sum(a["false_rises"] for a in axles),
            "episodes": sum(a["episodes"] for a in axles),
            "missed": sum(a["missed"] for a in axles),
            "never_cleared": sum(a["never_cleared"] for a in axles),
            "dropped_time": max(a["dropped_time"] for a in axles),
            "detection_delays": [d for a in axles for d in a["detection_delays"]],
            "clear_delays": [d for a in axles for d in a["clear_delays"]],
            "samples": int(recording.stamp.size), "simulated_seconds": simulated,
            "estimate_seconds": time.perf_counter() - t0,
        })
    return records


def run_campaign(runs: int, seed: int, estimators: tuple[str, ...] = ("smo",),
                 workers: int = 2, progress=None, cache: Path | None = None) -> list[dict]:
    """Every run of the campaign (in index order), on ``workers`` processes."""
    from concurrent.futures import ProcessPoolExecutor
    from functools import partial
    job = partial(_run_indexed, seed=seed, estimators=estimators, cache=cache)
    records: list[dict] = []
    if workers <= 1:
        results = map(job, range(runs))
    else:
        pool = ProcessPoolExecutor(workers)
        results = pool.map(job, range(runs))
    try:
        for done, result in enumerate(results, 1):
            records += result
            if progress:
                progress(done, runs, result)
    finally:
        if workers > 1:
            pool.shutdown()
    return records


def _run_indexed(index: int, seed: int, estimators: tuple[str, ...],
                 cache: Path | None) -> list[dict]:
    return run_one(seed, index, estimators, cache)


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
    for key in ("episodes", "missed", "never_cleared", "rises", "false_rises"):
        out[key] = sum(r[key] for r in rs)
    out["missed_runs"] = [r["run"] for r in rs if r["missed"]]
    steady = [r for r in rs if r["kind"] == "constant" and r["rail_changes"] == 0]
    out["steady pull runs"] = len(steady)
    out["steady pull rises"] = sum(r["rises"] for r in steady)
    measured = {
        "stable_flagged_share p95": out["stable_flagged_share"]["p95"],
        "stable_flagged_share worst": out["stable_flagged_share"]["worst"],
        "detection_delay p95 (traction)": out["detection_delay (traction)"]["p95"],
        "detection_delay p95 (braking)": out["detection_delay (braking)"]["p95"],
        "missed": out["missed"], "steady pull rises": out["steady pull rises"],
        "mu_rmse p95": out["mu_rmse"]["p95"]}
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
                    header: str) -> str:
    """results/campaign.md: ranges, per-estimator median / p95 / worst with the worst runs
    named, and the bars of the default estimator."""
    runs = len({r["index"] for r in records})
    lines = [header, "", f"{runs} runs drawn with seed {seed} from these ranges "
             "(`adhesion_sensor/tools/campaign.py`, `RANGES`, `draw_scenario`): "
             + ", ".join(f"{k} {v}" for k, v in RANGES.items())
             + f"; curves {', '.join(MODELS)}; torque profiles {', '.join(KINDS)}; starts "
             f"{', '.join(STARTS)}; {DURATION:.0f} s published per run; rail changes dry/wet/"
             "leaves, abrupt (0.5 m) or gradual (5-40 m). Observer settings: the four physical "
             "parameters of the run, everything else default.", "",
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
                  f"{s['steady pull rises']} rises.", ""]
        if name == estimators[0]:
            lines += ["| bar (issue #10) | bar | measured | met |", "|---|---|---|---|"]
            for key, bar in s["bars"].items():
                measured = bar["measured"]
                shown = _pct(measured) if "share" in key else (
                    _ms(measured) if "delay" in key else (
                        _num(measured) if "rmse" in key else str(measured)))
                limit = _pct(bar["bar"]) if "share" in key else (
                    _ms(bar["bar"]) if "delay" in key else (
                        _num(bar["bar"]) if "rmse" in key else str(bar["bar"])))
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


def comparison_table(records: list[dict], estimators: tuple[str, ...]) -> list[str]:
    """Markdown lines: every estimator (and parameter-error variant) side by side on the same
    runs, with its CPU time per axle-sample (estimation and scoring, this machine)."""
    lines = ["## Every estimator on the same runs", "",
             "| estimator | μ RMSE median / p95 | dμ/dt abs error p95 [1/s] | flagged stable "
             "time p95 / worst | detection p95 traction / braking | missed | rises at a "
             "stable sample | CPU per axle-sample |", "|---|---|---|---|---|---|---|---|"]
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
            f"{s['false_rises']} | {1e6 * cpu:.1f} µs |")
    return lines


def write_csv(records: list[dict], path) -> None:
    """One row per run and estimator (delays as ';'-joined lists)."""
    import csv
    keys = [k for k in records[0] if k not in ("detection_delays", "clear_delays")]
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow([*keys, "detection_delays", "clear_delays"])
        for r in records:
            writer.writerow([r[k] for k in keys]
                            + [";".join(f"{d:.4f}" for d in r[k])
                               for k in ("detection_delays", "clear_delays")])


def write_bags(seed: int, indices: list[int], directory) -> list:
    """Bags (and scenario YAML files) of these runs, for ``adhesion-replay``."""
    from pathlib import Path

    import yaml

    from adhesion_sim.offline import write_scenario_bag
    from adhesion_sim.scenario import parse_scenario
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for index in indices:
        data = draw_scenario(seed, index)
        (directory / f"{data['name']}.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
        write_scenario_bag(parse_scenario(data, data["name"]), directory / data["name"])
        written.append(directory / data["name"])
    return written
