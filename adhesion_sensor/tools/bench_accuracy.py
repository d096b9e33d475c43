"""``adhesion-benchmark accuracy``: every estimator over every shipped scenario bag and over a
sensor sweep (encoder counts, torque noise, sample rate); writes results/accuracy.{md,csv,png}."""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np

from adhesion_sensor.core.estimator import ESTIMATOR_NAMES, AdhesionEstimator
from adhesion_sensor.core.metrics import axle_metrics, flag_metrics, score_mask
from adhesion_sensor.tools.bench_common import PARAMETER_ERRORS, machine, settings_for
from adhesion_sensor.tools.replay_report import build_metrics
from adhesion_sensor.tools.replay_run import replay
from adhesion_sim.scenario import list_scenarios, load_scenario, parse_scenario
from adhesion_sim.simulation import Simulation

DEFAULT_BAGS = Path("test/data/bags")   # the shipped bags, relative to a source checkout


SWEEP_BASE = {
    "duration": 6.0, "n_axles": 1, "initial_speed": 10.0,
    "torque": {"type": "ramp", "start": 10000.0, "rate": 2000.0},
    "rail": {"initial": "dry"},
}
#: (label, publish rate [Hz], encoder counts, relative torque noise)
SWEEP = [
    ("enc 1024", 1000.0, 1024, 0.01), ("enc 4096", 1000.0, 4096, 0.01),
    ("enc 16384", 1000.0, 16384, 0.01), ("enc 65536", 1000.0, 65536, 0.01),
    ("noise 0%", 1000.0, 4096, 0.0), ("noise 3%", 1000.0, 4096, 0.03),
    ("5 kHz", 5000.0, 4096, 0.01), ("20 kHz", 20000.0, 4096, 0.01),
]


#: the parameter error of a vehicle with weight transfer whose coefficients are not given
NO_TRANSFER = ("load_transfer not given", 1.0, 1.0)

#: shipped scenarios the parameter errors (``bench_common.PARAMETER_ERRORS``) are run on
#: (steady pull, ramps, slips, braking)
PARAMETER_ERROR_CASES = ("case1_dry_to_wet", "case2_torque_ramp", "ramp_past_peak",
                         "wet_recovery", "braking_onto_wet", "light_engine_pull")


def convergence_time(t, err, tol=0.005, hold=0.5) -> float:
    """First time after which |mu error| stays below ``tol`` for ``hold`` seconds [s]."""
    ok = np.abs(err) < tol
    dt = t[1] - t[0]
    need = max(1, int(hold / dt))
    run = 0
    for k, good in enumerate(ok):
        run = run + 1 if good else 0
        if run >= need:
            return float(t[k - need + 1] - t[0])
    return float("nan")


def sweep_case(label: str, rate: float, counts: int, noise: float,
               estimators: tuple[str, ...] = ESTIMATOR_NAMES) -> list[dict]:
    """Metrics of each of ``estimators`` on a simulated torque ramp through the peak with these
    sensors (encoder counts per revolution, relative torque noise) at ``rate`` [Hz]."""
    data = dict(SWEEP_BASE, publish_rate=rate,
                sensors={"encoder_counts": counts, "torque_noise_relative": noise, "seed": 11})
    sc = parse_scenario(data, f"<sweep {label}>")
    samples = list(Simulation(sc).run())
    t = np.array([s.time for s in samples])
    truth = {k: np.array([getattr(s.truth, k)[0] for s in samples])
             for k in ("mu", "mu_dot", "slope", "mu_max", "creep_speed")}
    theta = np.array([s.motor_angle for s in samples])
    torque = np.array([s.motor_torque for s in samples])
    rows = []
    for name in estimators:
        est = AdhesionEstimator(settings_for(name).estimator, 1, 1.0 / rate)
        mu, md, flag, valid = (np.empty(len(t)) for _ in range(4))
        for k in range(len(t)):
            out = est.step(theta[k], torque[k], np.array([1.0 / rate]))
            mu[k], md[k], flag[k] = out.estimate.mu[0], out.estimate.mu_dot[0], out.peak[0]
            valid[k] = out.valid[0]
        m = axle_metrics(t, truth["mu"], truth["mu_dot"], truth["slope"], mu, md,
                         flag.astype(bool), score_mask(t, None, 0))
        f = flag_metrics(t, truth["slope"], truth["mu"], truth["mu_max"], truth["creep_speed"],
                         flag.astype(bool), valid.astype(bool))
        rows.append(dict(case=label, parameter_error="", estimator=name, mu_rmse=m.mu_rmse,
                         mu_dot_rmse=m.mu_dot_rmse, mu_dot_rel=m.mu_dot_relative_error,
                         flag_delay=f.detection_delay_max, false_rises=f.false_rises,
                         stable_flagged=f.stable_flagged_share, missed=f.missed,
                         convergence=convergence_time(t, mu - truth["mu"])))
    return rows


def scenario_rows(name: str, bags: Path, error: tuple[str, float, float] = ("", 1.0, 1.0)
                  ) -> list[dict]:
    """Metrics of every estimator on the bag ``name`` (worst axle), with the observer's J_m
    and W scaled by ``error`` (label, J_m factor, W factor); a vehicle's weight transfer is
    given to the observer (joints and load_transfer) unless ``error`` is NO_TRANSFER."""
    rows = []
    label, inertia, load = error
    scenario = load_scenario(name)
    given = {"joints": list(scenario.joints),
             "load_transfer": list(scenario.vehicle.load_transfer)} \
        if scenario.vehicle.load_transfer and error != NO_TRANSFER else {}
    for est in ESTIMATOR_NAMES:
        result = replay(bags / name, settings_for(est, inertia, load, **given),
                        keep_outputs=False)
        metrics = build_metrics(result.series, result.truth)
        worst = max(metrics.values(), key=lambda m: m["mu_rmse"])
        delays = [d for m in metrics.values() for d in m["flag"]["detection_delays"]]
        first = next(iter(result.series.values()))
        tr = np.array(first.mu)
        t = np.array(first.stamp)
        truth_mu = np.array([result.truth[round(x * 1e9)][1][0] for x in t])
        rows.append(dict(case=name, parameter_error=label, estimator=est,
                         mu_rmse=worst["mu_rmse"],
                         mu_dot_rmse=worst["mu_dot_rmse"],
                         mu_dot_rel=worst["mu_dot_relative_error"],
                         flag_delay=max(delays) if delays else None,
                         false_rises=sum(m["flag"]["false_rises"] for m in metrics.values()),
                         stable_flagged=max(m["flag"]["stable_flagged_share"]
                                            for m in metrics.values()),
                         missed=sum(m["flag"]["missed"] for m in metrics.values()),
                         convergence=convergence_time(t, tr - truth_mu)))
    return rows


def cpu_per_sample(samples: int = 20_000) -> list[str]:
    """Markdown rows: each estimator's CPU time per axle-sample [us] on this machine, in
    blocks (``run``: replay, sweeps) and one call per sample (``step``: the node), 1 and 6
    axles, on a steady 1 kHz ramp (numba kernels where the estimator has them)."""
    lines = ["| estimator | run, 1 axle | run, 6 axles | step, 1 axle | step, 6 axles |",
             "|---|---|---|---|---|"]
    for name in ESTIMATOR_NAMES:
        cells = []
        for mode in ("run", "step"):
            for n in (1, 6):
                m = samples if mode == "run" else samples // 4
                t = np.arange(m)[:, None] * 1e-3 + np.zeros(n)
                theta, torque, dt = 40.0 * t + 100.0 * t ** 2, 2000.0 + 500.0 * t, \
                    np.full((m, n), 1e-3)
                est = AdhesionEstimator(settings_for(name).estimator, n, 1e-3)
                est.run(theta[:3], torque[:3], dt[:3])          # compile / load the kernels
                t0 = time.perf_counter()
                if mode == "run":
                    est.run(theta[3:], torque[3:], dt[3:])
                else:
                    for k in range(3, m):
                        est.step(theta[k], torque[k], dt[k])
                cells.append(f"{(time.perf_counter() - t0) / ((m - 3) * n) * 1e6:.2f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def fmt(value: object, spec: str) -> str:
    """``value`` formatted, '-' when absent or not finite."""
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    return format(value, spec)


def write_accuracy(rows, out: Path, header: str, cpu: list[str] = ()) -> None:
    out.mkdir(parents=True, exist_ok=True)
    keys = list(rows[0])
    with (out / "accuracy.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, keys)
        w.writeheader()
        w.writerows(rows)
    columns = ("| case | estimator | μ RMSE | dμ/dt RMSE [1/s] | dμ/dt error | flag delay "
               "(worst) | missed | flagged stable time | false rises | convergence |")
    lines = [header, "", columns, "|---|---|---|---|---|---|---|---|---|---|"]
    nominal = [r for r in rows if not r["parameter_error"]]
    erred = [r for r in rows if r["parameter_error"]]
    lines += [_row(r, r["case"]) for r in nominal]
    if erred:
        lines += ["", "## Parameter error", "",
                  "The observer's J_m or W off from the simulated vehicle's (the plant keeps "
                  "the true values), or its weight transfer not given, same bags; compare "
                  "each with its nominal row above.", "",
                  columns, "|---|---|---|---|---|---|---|---|---|---|"]
        lines += [_row(r, f"{r['case']} [{r['parameter_error']}]") for r in erred]
    if cpu:
        lines += ["", "## CPU per sample", "",
                  "Microseconds per axle-sample, one thread, so wall time is CPU time "
                  "(`cpu_per_sample`; this machine): "
                  "`run` = blocks of samples, `step` = one call per sample.", "", *cpu]
    (out / "accuracy.md").write_text("\n".join(lines) + "\n")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = nominal
    cases = list(dict.fromkeys(r["case"] for r in rows))
    fig, ax = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    width = 0.8 / len(ESTIMATOR_NAMES)
    for i, est in enumerate(ESTIMATOR_NAMES):
        sel = {r["case"]: r for r in rows if r["estimator"] == est}
        x = np.arange(len(cases)) + i * width
        ax[0].bar(x, [sel[c]["mu_rmse"] for c in cases], width, label=est)
        ax[1].bar(x, [min(5.0, sel[c]["mu_dot_rmse"] or 0.0) for c in cases], width)
    ax[0].set_ylabel("μ RMSE")
    ax[0].set_yscale("log")
    ax[1].set_ylabel("dμ/dt RMSE [1/s]")
    ax[1].set_yscale("log")
    ax[1].set_xticks(np.arange(len(cases)) + 0.4 - width / 2, cases, rotation=35, ha="right",
                     fontsize=8)
    ax[0].legend()
    fig.tight_layout()
    fig.savefig(out / "accuracy.png", dpi=80)
    plt.close(fig)


def _row(r: dict, case: str) -> str:
    delay = r["flag_delay"]
    return (f"| {case} | {r['estimator']} | {fmt(r['mu_rmse'], '.5f')} | "
            f"{fmt(r['mu_dot_rmse'], '.4f')} | "
            f"{fmt(r['mu_dot_rel'] and 100 * r['mu_dot_rel'], '.1f')} % | "
            f"{fmt(None if delay is None else 1000 * delay, '.0f')} ms | {r['missed']} | "
            f"{fmt(100 * r['stable_flagged'], '.2f')} % | {r['false_rises']} | "
            f"{fmt(r['convergence'], '.2f')} s |")


def run_accuracy(out: Path, bags: Path = DEFAULT_BAGS) -> None:
    """The accuracy table over the scenario bags in ``bags`` (one folder per shipped scenario)
    and the sensor sweep; ValueError naming the folder if a bag is missing."""
    missing = [name for name in list_scenarios() if not (bags / name).is_dir()]
    if missing:
        raise ValueError(f"{bags}: no bag of scenario(s) {', '.join(missing)}; pass --bags "
                         f"DIR (a source checkout's test/data/bags, or write them with "
                         f"adhesion-make-bags --out DIR)")
    t0 = time.perf_counter()
    rows = []
    for name in list_scenarios():
        rows += scenario_rows(name, bags)
        print(f"  scenario {name} done ({time.perf_counter() - t0:.0f} s)", flush=True)
    for case in SWEEP:
        rows += sweep_case(*case)
        print(f"  sweep {case[0]} done ({time.perf_counter() - t0:.0f} s)", flush=True)
    for name in list_scenarios():
        if load_scenario(name).vehicle.load_transfer:
            rows += scenario_rows(name, bags, NO_TRANSFER)
    for error in PARAMETER_ERRORS:
        for name in PARAMETER_ERROR_CASES:
            rows += scenario_rows(name, bags, error)
        print(f"  parameter error {error[0]} done ({time.perf_counter() - t0:.0f} s)",
              flush=True)
    header = (f"# Accuracy benchmark\n\n`adhesion-benchmark accuracy` on {machine()}, "
              f"{time.strftime('%Y-%m-%d')}, {time.perf_counter() - t0:.0f} s.\n\n"
              "Shipped scenarios: 1 kHz bags, worst axle, scored after 0.5 s without the 0.2 s "
              "after an abrupt rail change. Sweep: a dry-rail torque ramp from 10 kN·m at "
              "2000 N·m/s through the adhesion peak (about 3.8 s), 1 % torque noise and a "
              "4096-count encoder at 1 kHz unless the case says otherwise. dμ/dt error = mean "
              "|error| / mean |true rate|. Flag: worst detection delay of a slip, missed slips, "
              "flagged share of stable time and rises at a stable sample "
              "(`metrics.flag_metrics`). Convergence: time until the μ error stays below "
              "0.005 for 0.5 s.")
    write_accuracy(rows, out, header, cpu_per_sample())
    print((out / "accuracy.md").read_text())


# ------------------------------------------------------------------------------- campaign
