"""Compile every kernel a node runs into numba's on-disk cache (``adhesion-warm-up``).

numba caches machine code beside each source file (``__pycache__``), keyed by that file, so an
installed copy of the package starts without a cache: its first node would compile for about a
minute before it has endpoints. The set-up runs this once instead: ``scripts/bootstrap.sh``
after the editable install, ``setup.py``'s install and develop commands (what ``colcon build``
and a source ``pip install`` run) on the installed copy. Run it by hand after installing a
wheel: ``adhesion-warm-up``. It compiles the observer's kernels and message lane and the
plant's integrator, for every estimator (their kind is an argument, not a type).
"""

from __future__ import annotations

import argparse
import time


def warm_up() -> float:
    """Compile (or load) the observer's and the plant's kernels; returns the seconds taken."""
    t0 = time.perf_counter()
    from adhesion_sensor.core.parameters import config_path, load_params_file, settings_from
    from adhesion_sensor.io.message_lane import warm_up_lane
    from adhesion_sim.scenario import load_scenario
    from adhesion_sim.simulation import Simulation

    warm_up_lane(settings_from(load_params_file(config_path("observer.yaml"))))
    list(Simulation(load_scenario("case1_dry_to_wet", duration=0.002)).run())
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="adhesion-warm-up",
                                     description=__doc__.split("\n")[0])
    parser.parse_args(argv)
    from adhesion_sensor.core.kernels import COMPILED
    if not COMPILED:
        print("adhesion-warm-up: numba is not in use (not installed, or ADHESION_NO_JIT): "
              "nothing to compile")
        return 0
    import adhesion_sensor
    seconds = warm_up()
    print(f"adhesion-warm-up: kernels of {adhesion_sensor.__path__[0]} compiled or loaded "
          f"from numba's cache in {seconds:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
