"""Regenerate the recorded scenario bags shipped as test data (``adhesion-make-bags``)."""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

from adhesion_sim.offline import write_scenario_bag
from adhesion_sim.scenario import list_scenarios, load_scenario

DEFAULT_OUT = Path(__file__).resolve().parent.parent / "test" / "data" / "bags"
#: Shipped bags alternate storages so both formats are exercised by the tests.
STORAGE = {"case1_dry_to_wet": "sqlite3", "case2_torque_ramp": "mcap",
           "ramp_past_peak": "sqlite3", "wet_recovery": "mcap", "noisy_sensors": "sqlite3",
           "six_axles": "mcap"}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("scenarios", nargs="*", help="scenario names (default: all shipped)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory")
    args = parser.parse_args(argv)
    for name in args.scenarios or list_scenarios():
        target = args.out / name
        if target.exists():
            shutil.rmtree(target)
        t0 = time.perf_counter()
        n = write_scenario_bag(load_scenario(name), target, STORAGE.get(name, "sqlite3"))
        size = sum(f.stat().st_size for f in target.rglob("*") if f.is_file())
        print(f"{name}: {n} samples, {size / 1e6:.1f} MB, {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
