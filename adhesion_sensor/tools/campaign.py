"""Randomised flag-and-accuracy campaign (issue #10): scenarios drawn from documented ranges,
run offline through the simulator and the same ``AdhesionPipeline`` as the node, scored against
the truth with ``metrics.flag_metrics`` and the accuracy figures.

Every run is reproducible from (seed, index): ``draw_scenario(seed, index)`` returns the
scenario as the plain YAML mapping ``adhesion_sim.scenario.parse_scenario`` reads, so a worst
run can be written out and replayed (``--write-worst DIR``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adhesion_sensor.core.metrics import flag_metrics, step_responses
from adhesion_sensor.core.parameters import ObserverSettings, settings_from
from adhesion_sensor.core.pipeline import AdhesionPipeline
from adhesion_sensor.tools.bench_common import PARAMETER_ERRORS, scenario_key
from adhesion_sensor.tools.campaign_draw import NO_OVERRIDES, Overrides, draw_scenario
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
    path = Path(cache) / f"{data['name']}_{scenario_key(data)}.npz"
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
    steps = step_responses(run.stamp, run.mu, run.mu_est, run.valid)
    return {
        "step_overshoots": [step.overshoot for step in steps],
        "step_settlings": [step.settling for step in steps],
        "mu_rmse": float(np.sqrt(np.mean(err ** 2))) if mask.any() else math.nan,
        "mu_rmse_all": float(np.sqrt(np.mean(valid_err ** 2))) if valid_err.size else math.nan,
        "mu_dot_mae": float(np.mean(np.abs(rate_err))) if mask.any() else math.nan,
        "mu_dot_relative": float(np.mean(np.abs(rate_err))) / mean_rate
        if mask.any() and mean_rate > 0 else math.nan,
        "valid_after": valid_at,
        **flag.as_dict(),
    }


#: label suffix of an estimator given the run's train mass per axle as well (``--train-mass``)
TRAIN_MASS_GIVEN = " [train mass given]"


#: label suffixes of an estimator whose J_m and r are a datasheet's, off by the commissioning
#: benchmark's draws (``calibration_bench.datasheet``), and the values adhesion-calibrate made
#: of them (``--calibrated CSV``: that benchmark's calibration.csv of the same seed)
DATASHEET = " [datasheet J_m, r]"
CALIBRATED = " [calibrated J_m, r]"


def commissioned(vehicle, label: str, seed: int, index: int, table: list[dict] | None,
                 n_axles: int) -> dict:
    """J_m and r of ``label`` (ending in DATASHEET or CALIBRATED) for run (seed, index): the
    datasheet's, or per axle the calibrated value of ``table`` (the datasheet's where none)."""
    from adhesion_sensor.tools.calibration_bench import datasheet
    values = datasheet({"motor_inertia": vehicle.motor_inertia,
                        "wheel_radius": vehicle.wheel_radius}, seed, index)
    if label.endswith(DATASHEET):
        return values
    rows = [r for r in table or () if int(r["index"]) == index]
    out = {}
    for name in ("motor_inertia", "wheel_radius"):
        own = [r for r in rows if r["value_name"] == name]
        if len(own) != n_axles or any(abs(float(r["true"]) - getattr(vehicle, name)) > 1e-9
                                      for r in own):
            raise ValueError(f"the calibration table has no {name} of run {index}'s "
                             f"{n_axles} axle(s) of this vehicle: another seed?")
        out[name] = [float(r["value"]) if r["calibrated"] == "True" else values[name]
                     for r in own]
    return out


def default_settings(vehicle, estimator: str = "smo", seed: int = 0, index: int = 0,
                     table: list[dict] | None = None,
                     joints: tuple[str, ...] = ("axle_1_motor_joint",)) -> ObserverSettings:
    """Observer settings from the physical parameters only (everything else default: the four,
    and the weight transfer coefficients where the vehicle has them); ``estimator`` may be a
    ``variant`` label: its J_m and W off the vehicle's, or end in TRAIN_MASS_GIVEN:
    ``train_mass_per_axle`` set as well, or in DATASHEET or CALIBRATED: J_m and r as
    ``commissioned``."""
    transfer = {"joints": list(joints), "load_transfer": list(vehicle.load_transfer)} \
        if vehicle.load_transfer else {}
    if estimator.endswith((DATASHEET, CALIBRATED)):
        values = commissioned(vehicle, estimator, seed, index, table, len(joints))
        return settings_from({"joints": list(joints), "gear_ratio": vehicle.gear_ratio,
                              "axle_load": vehicle.axle_load, **transfer,
                              "estimator": estimator.split(" [")[0], **values})
    given = estimator.endswith(TRAIN_MASS_GIVEN)
    name, inertia, load = variant(estimator.removesuffix(TRAIN_MASS_GIVEN))
    extra = {"train_mass_per_axle": vehicle.train_mass_per_axle} if given else {}
    return settings_from({"motor_inertia": vehicle.motor_inertia * inertia,
                          "gear_ratio": vehicle.gear_ratio,
                          "wheel_radius": vehicle.wheel_radius,
                          "axle_load": vehicle.axle_load * load, "estimator": name,
                          **transfer, **extra})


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

def sign_label(estimator: str, threshold: float) -> str:
    """The label of the trivial baseline flag (``sign_flag``) at ``threshold`` [1/s] on
    ``estimator``'s outputs, e.g. 'smo [sign flag 0.02/s]'."""
    return f"{estimator} [sign flag {threshold:g}/s]"


def rail_conditions(data: dict) -> str:
    """The rail conditions a drawn run meets, '+'-joined (its rail family)."""
    rail = data["rail"]
    return "+".join(sorted({rail["initial"], *(c["condition"] for c in rail["changes"])}))


def run_one(seed: int, index: int, estimators: tuple[str, ...] = ("smo",),
            cache: Path | None = None, calibration: Path | None = None,
            overrides: Overrides = NO_OVERRIDES,
            sign_thresholds: tuple[float, ...] = ()) -> list[dict]:
    """Run ``index`` of campaign ``seed`` through every estimator; one record per estimator
    (worst axle, or the total over axles for counts). ``cache``: ``cached_record``;
    ``calibration``: the calibration.csv behind CALIBRATED labels; ``overrides``: what is
    drawn differently (``draw_scenario``); ``sign_thresholds`` [1/s]: also a record per
    estimator and threshold of the trivial baseline flag on its outputs (``sign_label``)."""
    import time
    from dataclasses import replace

    from adhesion_sensor.tools.sign_flag import sign_flag
    from adhesion_sim.scenario import parse_scenario
    data = draw_scenario(seed, index, overrides)
    scenario = parse_scenario(data, data["name"])
    t0 = time.perf_counter()
    recording = cached_record(scenario, data, cache)
    simulated = time.perf_counter() - t0
    records = []
    table = None
    if calibration is not None:
        import csv
        with open(calibration, newline="") as f:
            table = list(csv.DictReader(f))
    for name in estimators:
        t0 = time.perf_counter()
        settings = default_settings(scenario.vehicle, name, seed, index, table,
                                    scenario.joints)
        runs = estimate(recording, settings)
        axles = [score(r) for r in runs]
        records.append(_record(seed, index, data, name, axles, recording, simulated,
                               time.perf_counter() - t0))
        for threshold in sign_thresholds:
            t0 = time.perf_counter()
            axles = [score(replace(r, peak=sign_flag(r.stamp, r.mu_est, r.mu_dot_est,
                                                     r.valid, threshold))) for r in runs]
            records.append(_record(seed, index, data, sign_label(name, threshold), axles,
                                   recording, simulated, time.perf_counter() - t0))
    return records


def _record(seed: int, index: int, data: dict, name: str, axles: list[dict],
            recording: Recording, simulated: float, seconds: float) -> dict:
    """One run's record for one estimator (or flag): the worst axle's figures, counts summed
    over axles, every episode's delays; the run's drawn classes beside them."""
    def finite(key: str) -> list:
        return [a[key] for a in axles if a[key] is not None and np.isfinite(a[key])]

    kind = data["name"].split("_", 3)[3][:-len(data["adhesion_model"]) - 1]
    return {
        "seed": seed, "index": index, "run": data["name"], "estimator": name, "kind": kind,
        "model": data["adhesion_model"], "rate": data["publish_rate"],
        "axles": data["n_axles"], "encoder_counts": data["sensors"]["encoder_counts"],
        "torque_noise": data["sensors"]["torque_noise_relative"],
        "rail_changes": len(data["rail"]["changes"]), "rails": rail_conditions(data),
        "start": data["description"].split(", ")[1].split()[0],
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
        "step_overshoots": [d for a in axles for d in a["step_overshoots"]],
        "step_settlings": [d for a in axles for d in a["step_settlings"]],
        "samples": int(recording.stamp.size), "simulated_seconds": simulated,
        "estimate_seconds": seconds,
    }


def run_campaign(runs: int, seed: int, estimators: tuple[str, ...] = ("smo",),
                 workers: int = 2, progress=None, cache: Path | None = None,
                 calibration: Path | None = None,
                 overrides: Overrides = NO_OVERRIDES,
                 sign_thresholds: tuple[float, ...] = ()) -> list[dict]:
    """Every run of the campaign (in index order), on ``workers`` processes (``run_one``)."""
    from concurrent.futures import ProcessPoolExecutor
    from functools import partial
    job = partial(_run_indexed, seed=seed, estimators=estimators, cache=cache,
                  calibration=calibration, overrides=overrides,
                  sign_thresholds=tuple(sign_thresholds))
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
                 cache: Path | None, calibration: Path | None,
                 overrides: Overrides, sign_thresholds: tuple[float, ...]) -> list[dict]:
    return run_one(seed, index, estimators, cache, calibration, overrides, sign_thresholds)


def write_bags(seed: int, indices: list[int], directory,
               overrides: Overrides = NO_OVERRIDES) -> list:
    """Bags (and scenario YAML files) of these runs, for ``adhesion-replay``."""
    from pathlib import Path

    import yaml

    from adhesion_sim.offline import write_scenario_bag
    from adhesion_sim.scenario import parse_scenario
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for index in indices:
        data = draw_scenario(seed, index, overrides)
        (directory / f"{data['name']}.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
        write_scenario_bag(parse_scenario(data, data["name"]), directory / data["name"])
        written.append(directory / data["name"])
    return written
