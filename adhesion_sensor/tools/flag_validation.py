"""``adhesion-benchmark flag-validation``: the peak flag on campaign seeds it was never tuned
on, whole and family by family, beside the trivial baseline (``sign_flag``) on the same runs.

Every seed's runs go through the default estimator with its shipped flag settings (frozen:
nothing here tunes anything), and the baseline is scored on the same outputs at each of
THRESHOLDS. Since nothing is fitted, leaving a family out of the tuning is scoring each family
alone: curve family, rail conditions, encoder class and rate class. The figures are those of
the campaign (``campaign_report.summarise``; labels of ``metrics.flag_metrics``), the bars
those of BARS. Writes OUT/flag_validation.md, OUT/flag_validation.png (detection p95 against
flagged stable time p95) and OUT/flag_validation/seed_<seed>.csv.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from adhesion_sensor.tools import campaign
from adhesion_sensor.tools.bench_common import machine
from adhesion_sensor.tools.campaign_report import _ms, _pct, summarise, write_csv

#: seeds never used while the flag was designed (it was tuned on 2026 and looked at on 7, 11
#: and 5196)
SEEDS = (101, 202, 303)
#: [1/s] thresholds of the trivial baseline
THRESHOLDS = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2)
ESTIMATOR = "smo"
#: the flag's bars: detection p95 [s] in traction and braking, flagged stable time p95 and
#: worst [-], missed slips as a share of episodes [-], episodes never cleared, clear delay p95
#: [s], rises in steady pulls
BARS = {"detection p95 traction": 0.1, "detection p95 braking": 0.1, "stable p95": 0.01,
        "stable worst": 0.05, "missed share": 0.005, "never cleared": 0, "clear p95": 0.05,
        "steady pull rises": 0}


def rate_class(rate: float) -> str:
    """A run's sample-rate class."""
    return "< 1 kHz" if rate < 1000 else "1-5 kHz" if rate < 5000 else "5-20 kHz"


#: the families a run belongs to, by dimension
FAMILIES: dict[str, Callable[[dict], str]] = {
    "curve family": lambda r: r["model"],
    "rail conditions": lambda r: r["rails"],
    "encoder class": lambda r: f"{r['encoder_counts']} counts",
    "rate class": lambda r: rate_class(r["rate"]),
}


def figures(records: list[dict], label: str) -> dict:
    """The flag's figures (BARS' keys, and episodes) of the records of ``label``."""
    s = summarise(records, label)
    episodes = s["episodes"]
    return {"runs": s["runs"], "episodes": episodes,
            "detection p95 traction": s["detection_delay (traction)"]["p95"],
            "detection p95 braking": s["detection_delay (braking)"]["p95"],
            "stable p95": s["stable_flagged_share"]["p95"],
            "stable worst": s["stable_flagged_share"]["worst"],
            "missed": s["missed"],
            "missed share": s["missed"] / episodes if episodes else float("nan"),
            "never cleared": s["never_cleared"], "clear p95": s["clear_delay"]["p95"],
            "steady pull rises": s["steady pull rises"]}


def met(values: dict) -> list[str]:
    """The BARS ``values`` misses (a figure without data, e.g. no episode, misses none)."""
    return [key for key, bar in BARS.items() if np.isfinite(values[key]) and values[key] > bar]


def row(name: str, f: dict) -> str:
    """A markdown table row of ``figures``."""
    missing = met(f)
    return (f"| {name} | {f['runs']} / {f['episodes']} | {_ms(f['detection p95 traction'])} / "
            f"{_ms(f['detection p95 braking'])} | {_pct(f['stable p95'])} / "
            f"{_pct(f['stable worst'])} | {f['missed']} ({_pct(f['missed share'])}) | "
            f"{f['never cleared']} | {_ms(f['clear p95'])} | {f['steady pull rises']} | "
            f"{'met' if not missing else 'misses ' + ', '.join(missing)} |")


HEADER = ("| flag | runs / episodes | detection p95 traction / braking | flagged stable p95 / "
          "worst | missed | never cleared | clear p95 | steady-pull rises | bars |\n"
          "|---|---|---|---|---|---|---|---|---|")


def run_validation(out: Path, seeds: tuple[int, ...] = SEEDS, runs: int = 200,
                   workers: int = 2, cache: Path | None = None) -> str:
    """Run, score and write everything (module docstring); returns the page."""
    t0 = time.perf_counter()
    by_seed = {}
    for seed in seeds:
        by_seed[seed] = campaign.run_campaign(runs, seed, (ESTIMATOR,), workers, cache=cache,
                                              sign_thresholds=THRESHOLDS)
        print(f"seed {seed}: {runs} runs ({time.perf_counter() - t0:.0f} s)", flush=True)
    labels = [ESTIMATOR] + [campaign.sign_label(ESTIMATOR, t) for t in THRESHOLDS]
    thresholds = ", ".join(f"{t:g}" for t in THRESHOLDS)
    lines = [f"# Peak-flag validation on unseen seeds\n\n`adhesion-benchmark flag-validation "
             f"--seeds {' '.join(map(str, seeds))} --runs {runs}` on {machine()}, "
             f"{time.strftime('%Y-%m-%d')}, {time.perf_counter() - t0:.0f} s with {workers} "
             "worker(s). The flag: the shipped rule set (`kernels.peak_axle`, every "
             "`peak.*` at its default) on the default estimator given only the physical "
             "parameters; seeds never used while it was designed (it was tuned on 2026 and "
             "looked at on 7, 11 and 5196). Beside it on the same estimates, the trivial "
             "baseline `sign flag θ`: raised after 10 ms of d|μ|/dt below -θ, cleared after "
             f"10 ms above -θ/2 (`tools/sign_flag.py`), θ in {thresholds} /s. Labels and "
             "figures: `metrics.flag_metrics` (stable: the true slope >= 0 "
             "and |μ| within the peak share; an episode: a run of negative true slope deep "
             "enough to count), worst axle per run; bars: the issue's.", ""]
    for seed, records in by_seed.items():
        lines += [f"## Seed {seed}", "", HEADER]
        lines += [row(label, figures(records, label)) for label in labels]
        lines += [""]
    every = [r for records in by_seed.values() for r in records]
    lines += [f"## Family by family (seeds {', '.join(map(str, seeds))} together, "
              f"`{ESTIMATOR}`'s flag)", "",
              "Nothing is fitted here, so leaving a family out of the tuning is scoring it "
              "alone.", ""]
    for dimension, family_of in FAMILIES.items():
        rule = [r for r in every if r["estimator"] == ESTIMATOR]
        lines += [f"### {dimension}", "", HEADER]
        for value in sorted({family_of(r) for r in rule}):
            subset = [r for r in rule if family_of(r) == value]
            lines.append(row(value, figures(subset, ESTIMATOR)))
        lines += [""]
    lines += ["![detection p95 against flagged stable time p95](flag_validation.png)", ""]
    text = "\n".join(lines)
    out.mkdir(parents=True, exist_ok=True)
    (out / "flag_validation.md").write_text(text)
    (out / "flag_validation").mkdir(exist_ok=True)
    for seed, records in by_seed.items():
        write_csv(records, out / "flag_validation" / f"seed_{seed}.csv")
    plot(by_seed, labels, out / "flag_validation.png")
    return text


def plot(by_seed: dict[int, list[dict]], labels: list[str], path: Path) -> None:
    """Detection p95 (the larger of traction and braking) against flagged stable time p95,
    the baseline's thresholds as a curve and the rule set as a star, per seed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for seed, records in by_seed.items():
        points = []
        for label in labels:
            f = figures(records, label)
            points.append((100 * f["stable p95"], 1000 * np.nanmax(
                [f["detection p95 traction"], f["detection p95 braking"]])))
        line, = ax.plot(*zip(*points[1:]), "o-", lw=1, label=f"sign flag, seed {seed}")
        ax.plot(*points[0], "*", ms=14, color=line.get_color(),
                label=f"rule set, seed {seed}")
    ax.axvline(100 * BARS["stable p95"], color="k", ls=":", lw=1)
    ax.axhline(1000 * BARS["detection p95 traction"], color="k", ls=":", lw=1)
    ax.set_xscale("symlog", linthresh=0.1)
    ax.set_xlim(left=0.0)
    ax.set_yscale("log")
    ax.set_xlabel("flagged stable time p95 [%]")
    ax.set_ylabel("detection delay p95 [ms] (worse of traction, braking)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
