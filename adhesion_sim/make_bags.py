"""Regenerate the recorded scenario bags shipped as test data (``adhesion-make-bags``)."""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from adhesion_sensor.core.parameters import load_params_file
from adhesion_sim.adhesion_curves import MODELS
from adhesion_sim.commissioning import commissioning_scenario
from adhesion_sim.offline import write_scenario_bag
from adhesion_sim.scenario import list_scenarios, load_scenario, parse_scenario

DEFAULT_OUT = Path("test/data/bags")   # relative to the current folder (a source checkout)
#: Shipped bags alternate storages so both formats are exercised by the tests.
STORAGE = {"case1_dry_to_wet": "sqlite3", "case2_torque_ramp": "mcap",
           "ramp_past_peak": "sqlite3", "wet_recovery": "mcap", "noisy_sensors": "sqlite3",
           "six_axles": "mcap", "light_engine_pull": "mcap", "braking_onto_wet": "sqlite3",
           "wet_to_dry": "mcap", "notch_reversal": "sqlite3"}


def is_bag(path: Path) -> bool:
    """A rosbag2 folder (what this tool writes and may replace): a folder with metadata.yaml."""
    return path.is_dir() and (path / "metadata.yaml").is_file()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="adhesion-make-bags",
        description="Simulate scenarios and write each as a rosbag2 of /joint_states, "
                    "/plant/truth (and /gnss/fix with a route), named after the scenario: "
                    "OUT/<name> (an existing bag of that name is replaced; nothing else is).")
    parser.add_argument("scenarios", nargs="*",
                        help="shipped scenario names, or paths to scenario YAML files (the "
                             "bag is named after the file); default: every shipped scenario")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help="output directory (default: test/data/bags under the current "
                             "folder)")
    parser.add_argument("--plots", type=Path, default=None,
                        help="also write <scenario>.png truth plots (mu, v_s, T_m) here")
    parser.add_argument("--storage", choices=("sqlite3", "mcap"), default=None,
                        help="storage of the bags (default: mcap, or the shipped bag's)")
    parser.add_argument("--commissioning", type=Path, metavar="PARAMS.yaml", default=None,
                        help="instead of scenarios: OUT/commissioning, a commissioning run "
                             "(coast with GNSS, slip test with torque cuts) of the vehicle of "
                             "this observer params file, for adhesion-calibrate")
    parser.add_argument("--curve", default="polach", choices=MODELS,
                        help="adhesion curve family of --commissioning (default: polach)")
    args = parser.parse_args(argv)
    try:
        if args.commissioning is not None:
            data = commissioning_scenario(load_params_file(args.commissioning), args.curve)
            scenarios = [parse_scenario(data, str(args.commissioning))]
        else:
            scenarios = [load_scenario(name) for name in args.scenarios or list_scenarios()]
    except (ValueError, KeyError) as exc:   # ScenarioError names the file and the field
        print(f"adhesion-make-bags: error: {exc}", file=sys.stderr)
        return 2
    for scenario in scenarios:
        name = scenario.name
        target = args.out / Path(name).name
        if target.exists() and not is_bag(target):
            print(f"adhesion-make-bags: error: {target} exists and is not a bag; not "
                  f"replacing it (choose another --out)", file=sys.stderr)
            return 2
        if target.exists():
            shutil.rmtree(target)
        t0 = time.perf_counter()
        storage = args.storage or STORAGE.get(name, "mcap")
        n = write_scenario_bag(scenario, target, storage)
        size = sum(f.stat().st_size for f in target.rglob("*") if f.is_file())
        print(f"{name}: {n} samples, {size / 1e6:.1f} MB, {time.perf_counter() - t0:.1f} s")
        if args.plots:
            args.plots.mkdir(parents=True, exist_ok=True)
            plot_truth(target, args.plots / f"{name}.png", name)
    return 0


def plot_truth(bag: Path, path: Path, title: str) -> None:
    """mu (with the rail's peak), creep speed and motor torque over time, every axle."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from adhesion_sensor.io.bagio import TRUTH_TOPIC, read_topics, stamp_seconds
    msgs = [m.message for m in read_topics(bag, [TRUTH_TOPIC])]
    t = np.array([stamp_seconds(m.header.stamp) for m in msgs])
    fig, ax = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for i, joint in enumerate(msgs[0].joint_names):
        label = joint.replace("_motor_joint", "")
        ax[0].plot(t, [m.mu[i] for m in msgs], lw=1.2, label=label)
        ax[1].plot(t, [m.creep_speed[i] for m in msgs], lw=1.2)
        ax[2].plot(t, [m.motor_torque[i] for m in msgs], lw=1.2)
    ax[0].plot(t, [m.mu_max[0] for m in msgs], "k:", lw=1, label="peak (axle 1 rail)")
    ax[1].set_yscale("symlog", linthresh=1.0)
    for a, label in zip(ax, ("mu [-]", "creep v_s [m/s]", "T_m [N m]")):
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=7, ncol=4)
    ax[2].set_xlabel("time [s]")
    fig.suptitle(f"{title}: simulator truth")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
