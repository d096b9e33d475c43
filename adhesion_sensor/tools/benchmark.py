"""``adhesion-benchmark accuracy|performance|campaign|calibration|survey``: the evidence behind
the README's figures. This module is the command line; each section is its own module
(``bench_accuracy``, ``bench_performance``, ``campaign``, ``calibration_bench``,
``survey_benchmark``).

accuracy     every estimator over every shipped scenario bag and over a sensor sweep
             (encoder counts, torque noise, sample rate); writes results/accuracy.{md,csv,png}
campaign     randomised scenarios (vehicles, curves, torque profiles, rail changes, sensors)
             scored for the peak flag and accuracy; writes results/campaign.{md,csv}
calibration  adhesion-calibrate on commissioning runs of the campaign's vehicles (J_m, r
             from datasheets off by +-30 %, +-4 %); writes results/calibration.{md,csv}
performance  core throughput, replay throughput, node latency and CPU, highest input rate
             without drops, replay memory, soak; writes results/performance.md
survey       the fleet survey with 1 and 2 workers, reuse, worker memory, validation;
             writes results/survey.md and docs/figures/survey_map.png

All print their figures and the machine they ran on. They are benchmarks, not tests.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from adhesion_sensor.core.estimator import ESTIMATOR_NAMES
from adhesion_sensor.tools.bench_accuracy import DEFAULT_BAGS, run_accuracy
from adhesion_sensor.tools.bench_common import machine
from adhesion_sensor.tools.bench_performance import SECTIONS, run_performance


def simulated_note(records: list[dict]) -> str:
    """How much of a campaign's time went into simulating its runs (none when every run came
    from ``--cache``)."""
    simulated = sum(r["simulated_seconds"] for r in records
                    if r["estimator"] == records[0]["estimator"]) if records else 0.0
    if simulated < 0.05 * len({r["index"] for r in records}):
        return " (every simulated run read from --cache: estimation and scoring only)"
    return f" ({simulated:.0f} s of it, summed over the workers, simulating the runs)"


def run_campaign_command(args) -> None:
    """``adhesion-benchmark campaign``: print progress and the summary, write the report."""
    from adhesion_sensor.tools import campaign, campaign_draw, campaign_report
    estimators = tuple(args.estimators)
    if args.parameter_errors:
        estimators += tuple(v for name in estimators for v in campaign.variants(name))
    if args.train_mass:
        estimators += tuple(name + campaign.TRAIN_MASS_GIVEN for name in args.estimators)
    if args.calibrated is not None:
        estimators += tuple(name + suffix for name in args.estimators
                            for suffix in (campaign.DATASHEET, campaign.CALIBRATED))
    try:
        overrides = campaign_draw.Overrides(
            None if args.rates is None else tuple(args.rates), args.encoder_counts)
    except ValueError as exc:
        raise SystemExit(f"adhesion-benchmark campaign: {exc}") from None
    if args.only is not None and args.write_bags is not None:
        for path in campaign.write_bags(args.seed, args.only, args.write_bags, overrides):
            print(f"wrote {path}")
        return
    t0 = time.perf_counter()

    def progress(done: int, total: int, result: list) -> None:
        r = result[0]
        print(f"  [{done}/{total}] {r['run']}: {r['samples']} samples, share "
              f"{100 * r['stable_flagged_share']:.2f} %, episodes {r['episodes']}, missed "
              f"{r['missed']} ({time.perf_counter() - t0:.0f} s)", flush=True)

    if args.only is not None:
        records = [rec for i in args.only
                   for rec in campaign.run_one(args.seed, i, estimators, args.cache,
                                               args.calibrated, overrides)]
    else:
        records = campaign.run_campaign(args.runs, args.seed, estimators, args.workers,
                                        progress, args.cache, args.calibrated, overrides)
    seconds = time.perf_counter() - t0
    flags = " --parameter-errors" if args.parameter_errors else ""
    flags += " --train-mass" if args.train_mass else ""
    flags += f" --calibrated {args.calibrated}" if args.calibrated is not None else ""
    flags += overrides.flags()
    if list(args.estimators) != list(ESTIMATOR_NAMES):
        flags += " --estimators " + " ".join(args.estimators)
    title = campaign_title(args.seed, args.runs, overrides.flags(), args.parameter_errors,
                           args.train_mass)
    header = (f"{title}\n\n`adhesion-benchmark campaign --runs "
              f"{args.runs} --seed {args.seed}{flags}` on {machine()}, "
              f"{time.strftime('%Y-%m-%d')}, {seconds:.0f} s with {args.workers} worker(s)"
              f"{simulated_note(records)}. "
              "Flag metrics: `adhesion_sensor/core/metrics.py` (`flag_metrics`); worst axle per "
              "run.")
    text = campaign_report.report_markdown(records, estimators, args.seed, header, overrides)
    if args.calibrated is not None:
        text += commissioning_section(args.calibrated)
    print(text)
    if args.only is None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "campaign.md").write_text(text)
        campaign_report.write_csv(records, args.out / "campaign.csv")
        if args.write_bags is not None:
            worst = sorted((r for r in records if r["estimator"] == estimators[0]),
                           key=lambda r: -r["stable_flagged_share"])[:5]
            campaign.write_bags(args.seed, [r["index"] for r in worst], args.write_bags,
                                overrides)


def commissioning_section(table: Path) -> str:
    """The campaign report's commissioning table (issue #30): ``adhesion-benchmark
    calibration``'s figures from its CSV, behind the DATASHEET and CALIBRATED rows."""
    import csv

    from adhesion_sensor.tools.calibration_bench import summary_lines
    with open(table, newline="") as f:
        rows = list(csv.DictReader(f))
    return "\n".join(["## Commissioning (issue #30)", "",
                      f"The `[datasheet J_m, r]` rows take each vehicle's J_m and r off by the "
                      f"commissioning benchmark's draws; the `[calibrated J_m, r]` rows take "
                      f"adhesion-calibrate's values per axle from {table} (its commissioning "
                      f"runs: results/calibration.md), the datasheet's where it calibrated "
                      f"none:", "", *summary_lines(rows), ""])


def campaign_title(seed: int, runs: int, variant: str, parameter_errors: bool,
                   train_mass: bool) -> str:
    """The H1 of a campaign's results page: the seed, the runs and what the draw varies from
    the default campaign (the site lists every campaign by it)."""
    parts = [f"seed {seed}, {runs} runs"]
    parts += ["parameter errors"] * parameter_errors + ["train mass"] * train_mass
    parts += [f"`{variant.strip()}`"] if variant.strip() else []
    return f"# Peak-flag and accuracy campaign: {', '.join(parts)}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="adhesion-benchmark", description=__doc__)
    sub = parser.add_subparsers(dest="what", required=True)
    acc = sub.add_parser("accuracy")
    acc.add_argument("--out", type=Path, default=Path("results"))
    acc.add_argument("--bags", type=Path, default=DEFAULT_BAGS,
                     help="folder of the scenario bags (default: test/data/bags)")
    camp = sub.add_parser("campaign", help="randomised flag and accuracy campaign")
    camp.add_argument("--runs", type=int, default=200)
    camp.add_argument("--seed", type=int, default=2026)
    camp.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    camp.add_argument("--estimators", nargs="+", choices=ESTIMATOR_NAMES,
                      default=list(ESTIMATOR_NAMES))
    camp.add_argument("--parameter-errors", action="store_true",
                      help="also run every estimator with its J_m off by -+20 %% and its "
                           "W by -+10 %% (bench_common.PARAMETER_ERRORS)")
    camp.add_argument("--train-mass", action="store_true",
                      help="also run every estimator given the run's train mass per axle "
                           "(train_mass_per_axle; by default the observer has only the four "
                           "physical parameters)")
    camp.add_argument("--calibrated", type=Path, default=None, metavar="CSV",
                      help="also run every estimator with J_m and r from a datasheet off by "
                           "+-30 %%, +-4 %% and with the values adhesion-calibrate made of "
                           "them (CSV: results/calibration.csv of adhesion-benchmark "
                           "calibration with the same --seed)")
    camp.add_argument("--only", type=int, nargs="+", default=None,
                      help="run only these indices (with --write-bags: write their bags)")
    camp.add_argument("--write-bags", type=Path, default=None,
                      help="write the bags of --only (or of the 5 worst runs) here")
    camp.add_argument("--cache", type=Path, default=None,
                      help="keep the simulated runs in this folder and reuse them (re-scoring "
                           "an estimator or flag change then takes seconds per 100 runs; "
                           "empty it after changing the simulator)")
    camp.add_argument("--rates", type=float, nargs=2, default=None, metavar=("LOW", "HIGH"),
                      help="draw each run's publish rate [Hz] from LOW-HIGH (log-uniform) "
                           "instead of the campaign's range; everything else is drawn as "
                           "without it")
    camp.add_argument("--encoder-counts", type=int, default=None, metavar="N",
                      help="give every run an encoder of N counts per turn instead of the "
                           "drawn one; everything else is drawn as without it")
    camp.add_argument("--out", type=Path, default=Path("results"))
    calib = sub.add_parser("calibration", help="adhesion-calibrate on commissioning runs")
    calib.add_argument("--runs", type=int, default=100)
    calib.add_argument("--seed", type=int, default=2026)
    calib.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    calib.add_argument("--cache", type=Path, default=None,
                       help="keep the commissioning bags in this folder and reuse them "
                            "(re-scoring a calibration change then takes seconds per "
                            "vehicle; empty it after changing the simulator)")
    calib.add_argument("--out", type=Path, default=Path("results"))
    survey = sub.add_parser("survey", help="fleet survey: 1 and 2 workers, memory, validation")
    survey.add_argument("--fleet", type=Path, default=Path("build/fleet"),
                        help="validation fleet (made here with adhesion-make-fleet defaults "
                             "when it has no fleet.json)")
    survey.add_argument("--out", type=Path, default=Path("results"))
    survey.add_argument("--figures", type=Path, default=Path("docs/figures"))
    perf = sub.add_parser("performance")
    perf.add_argument("--out", type=Path, default=Path("results"))
    perf.add_argument("--soak-seconds", type=float, default=600.0)
    perf.add_argument("--hold-seconds", type=float, default=30.0)
    perf.add_argument("--memory-minutes", type=float, nargs="*", default=[1.0, 5.0])
    perf.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS))
    perf.add_argument("--reliable", action="store_true",
                      help="node sections with reliable QoS on both ends")
    perf.add_argument("--append", action="store_true", help="append to performance.md")
    flags = sub.add_parser("flag-validation",
                           help="the peak flag on unseen campaign seeds, family by family, "
                                "beside the trivial baseline")
    flags.add_argument("--seeds", type=int, nargs="+", default=None)
    flags.add_argument("--runs", type=int, default=200)
    flags.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    flags.add_argument("--cache", type=Path, default=None,
                       help="keep the simulated runs here and read them from here")
    flags.add_argument("--out", type=Path, default=Path("results"))
    args = parser.parse_args(argv)
    print(machine(), flush=True)
    if args.what == "accuracy":
        try:
            run_accuracy(args.out, args.bags)
        except ValueError as exc:
            print(f"adhesion-benchmark: error: {exc}", file=sys.stderr)
            return 2
    elif args.what == "campaign":
        run_campaign_command(args)
    elif args.what == "calibration":
        from adhesion_sensor.tools.calibration_bench import run_calibration
        run_calibration(args.out, args.runs, args.seed, args.workers, args.cache)
    elif args.what == "flag-validation":
        from adhesion_sensor.tools.flag_validation import SEEDS, run_validation
        print(run_validation(args.out, tuple(args.seeds or SEEDS), args.runs, args.workers,
                             args.cache))
    elif args.what == "survey":
        from adhesion_sensor.tools.survey_benchmark import run_survey_benchmark
        run_survey_benchmark(args.fleet, args.out, args.figures)
    else:
        run_performance(args.out, args.soak_seconds, args.hold_seconds, args.memory_minutes,
                        args.sections, args.reliable, args.append)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
