"""A simulated fleet over one route, with low-adhesion patches at known places
(``adhesion-make-fleet``), and the check that a survey found them.

Every trip runs the fleet's locomotive class (the default ``Vehicle``: the parameters of
``config/observer.yaml``) over the route of ``ROUTE_POINTS`` from a random start, with a random
train (1, 2 or 4 motored axles, 25-150 t per axle, gradient within +-1 %), a random notch
(demanded adhesion 0.04-0.16, notched up after 1-5 s, sometimes a coasting break) and random
weather, which decides which patches are on the rail: leaf patches in autumn, wet patches in
rain, the contaminated one always. The loop is closed by the ``Driver``: a speed governor and a
wheel-slip protection acting on the simulator's creep speed, as every locomotive has; without it
an open-loop notch above a patch's peak would spin the wheel for the rest of the trip.

While it simulates, the generator books for each patch the time any axle spent past the peak
of the adhesion curve (truth slope < 0) over it: a patch with at least ``CAUSED_TIME`` of that
in some trip *caused an event*, and the survey must put a spot within ``TOLERANCE`` of it.
DIR/fleet.json is the manifest (route, patches, trips); the bags hold /joint_states and
/gnss/fix only, as a fleet's recordings would.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adhesion_sensor.core.geodesy import to_local
from adhesion_sim.offline import write_scenario_bag
from adhesion_sim.route import Route
from adhesion_sim.scenario import parse_scenario
from adhesion_sim.vehicle import Vehicle

ROUTE_POINTS = ((52.0, 5.0), (52.004, 5.010), (52.009, 5.018), (52.016, 5.024),
                (52.022, 5.036))       # about 3.5 km
CAUSED_TIME = 0.05     # [s] past the peak over a patch for it to have caused an event
PATCH_TAIL = 30.0      # [m] a slip begun on a patch may end this far beyond it
TOLERANCE = 20.0       # [m] a spot this close to a patch found it
WEATHERS = ("dry", "rain", "autumn", "autumn_rain")


@dataclass(frozen=True)
class Patch:
    """Low-adhesion rail from ``start`` to ``end`` [m along the route] in some weathers."""

    condition: str
    start: float
    end: float
    weathers: tuple[str, ...]


PATCHES = (Patch("leaves", 650.0, 690.0, ("autumn", "autumn_rain")),
           Patch("wet", 1150.0, 1210.0, ("rain", "autumn_rain")),
           Patch("contaminated", 1700.0, 1730.0, WEATHERS),
           Patch("leaves", 2250.0, 2300.0, ("autumn", "autumn_rain")))


class Driver:
    """Closed loop of one trip: notch x speed governor (a driver holding the line speed
    smoothly) x per-axle wheel-slip protection (when |v_s| > 1.5 m/s the axle's torque is cut
    to 10 % until |v_s| < 0.3 m/s, then restored at 50 %/s); books the time past the peak over
    each patch."""

    def __init__(self, start_distance: float, max_speed: float, patches: list[Patch]):
        self.start_distance, self.max_speed, self.patches = start_distance, max_speed, patches
        self.governor = 1.0
        self.wsp: np.ndarray | None = None
        self.cut: np.ndarray | None = None
        self.past_peak = np.zeros(len(patches))
        self.past_peak_elsewhere = 0.0

    def __call__(self, sim, previous) -> np.ndarray:
        dt = sim.period
        demand = sim.scenario_torque(sim.plant.time + dt)
        if self.wsp is None:
            self.wsp, self.cut = np.ones(len(demand)), np.zeros(len(demand), bool)
        if previous is not None:
            truth = previous.truth
            # full notch up to 2 m/s below the limit, none at it; followed at <= 0.5 /s
            target = float(np.clip((self.max_speed - truth.train_speed) / 2.0, 0.05, 1.0))
            self.governor += float(np.clip(target - self.governor, -0.5 * dt, 0.5 * dt))
            creep = np.abs(truth.creep_speed)
            self.cut = (self.cut | (creep > 1.5)) & (creep > 0.3)
            self.wsp = np.where(self.cut, 0.1, np.minimum(1.0, self.wsp + 0.5 * dt))
            self._book(sim, truth.slope < 0.0, dt)
        return demand * self.governor * self.wsp

    def _book(self, sim, past: np.ndarray, dt: float) -> None:
        if not past.any():
            return
        x = self.start_distance + sim.plant.axle_positions()
        booked = False
        for k, p in enumerate(self.patches):
            if np.any(past & (x >= p.start) & (x <= p.end + PATCH_TAIL)):
                self.past_peak[k] += dt
                booked = True
        if not booked:
            self.past_peak_elsewhere += dt


def trip_scenario(index: int, rng: np.random.Generator, duration: float, rate: float
                  ) -> tuple[dict, dict]:
    """(scenario dict, trip record) of trip ``index``."""
    vehicle = Vehicle(train_mass_per_axle=float(rng.uniform(25_000.0, 150_000.0)))
    weather = str(rng.choice(WEATHERS))
    start = float(rng.uniform(0.0, 500.0))
    demand = float(rng.uniform(0.04, 0.16))
    torque = demand / vehicle.mu_per_load_torque
    notch_at = float(rng.uniform(1.0, 5.0))
    steps = [[notch_at, torque]]
    if rng.random() < 0.3:
        off = float(rng.uniform(notch_at + 5.0, duration - 8.0))
        steps += [[off, 0.1 * torque], [off + float(rng.uniform(2.0, 5.0)), torque]]
    patches = [p for p in PATCHES if weather in p.weathers]
    changes = []
    for p in patches:
        changes += [{"condition": p.condition, "at_position": p.start - start},
                    {"condition": "dry", "at_position": p.end - start}]
    scenario = {
        "name": f"trip_{index:03d}", "duration": duration, "publish_rate": rate,
        "n_axles": int(rng.choice([1, 2, 4])), "initial_speed": float(rng.uniform(12.0, 24.0)),
        "gradient": float(rng.uniform(-0.01, 0.01)),
        "vehicle": {"train_mass_per_axle": vehicle.train_mass_per_axle},
        "torque": {"type": "steps", "initial": 0.5 * torque, "steps": steps},
        "rail": {"initial": "dry", "changes": changes},
        "sensors": {"encoder_counts": 4096, "torque_noise_relative": 0.005, "seed": index},
        "route": {"points": [list(p) for p in ROUTE_POINTS], "start_distance": start,
                  "rate": 10.0, "noise": 1.5, "seed": index},
    }
    record = {"bag": scenario["name"], "weather": weather, "start_distance": start,
              "demand_mu": demand, "n_axles": scenario["n_axles"],
              "train_mass_per_axle": vehicle.train_mass_per_axle,
              "initial_speed": scenario["initial_speed"], "gradient": scenario["gradient"],
              "patches": [PATCHES.index(p) for p in patches]}
    return scenario, record


def make_fleet(out: Path, trips: int = 20, seed: int = 1, duration: float = 60.0,
               rate: float = 1000.0, max_speed: float = 30.0, storage: str = "sqlite3",
               log=print) -> dict:
    """Write ``trips`` bags and DIR/fleet.json; returns the manifest."""
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    records = []
    for index in range(trips):
        t0 = time.perf_counter()
        data, record = trip_scenario(index, rng, duration, rate)
        scenario = parse_scenario(data, f"fleet trip {index}")
        patches = [PATCHES[k] for k in record["patches"]]
        driver = Driver(record["start_distance"], max_speed, patches)
        target = out / record["bag"]
        samples = write_scenario_bag(scenario, target, storage, truth=False, command=driver)
        record["past_peak"] = {str(PATCHES.index(p)): round(float(s), 4)
                               for p, s in zip(patches, driver.past_peak)}
        record["past_peak_elsewhere"] = round(driver.past_peak_elsewhere, 4)
        records.append(record)
        log(f"{record['bag']}: {record['weather']}, {record['n_axles']} axle(s), demand mu "
            f"{record['demand_mu']:.3f}, past the peak {record['past_peak']} s, {samples} "
            f"samples in {time.perf_counter() - t0:.1f} s")
    route = Route(ROUTE_POINTS)
    patches = []
    for k, p in enumerate(PATCHES):
        caused = [r["bag"] for r in records
                  if r["past_peak"].get(str(k), 0.0) >= CAUSED_TIME]
        lat, lon = route.at([p.start, p.end])
        patches.append({"index": k, "condition": p.condition, "start": p.start, "end": p.end,
                        "weathers": list(p.weathers), "caused_by": caused,
                        "start_position": [float(lat[0]), float(lon[0])],
                        "end_position": [float(lat[1]), float(lon[1])]})
    manifest = {"route": [list(p) for p in ROUTE_POINTS], "seed": seed, "trips": records,
                "patches": patches, "caused_time": CAUSED_TIME, "tolerance": TOLERANCE}
    (out / "fleet.json").write_text(json.dumps(manifest, indent=1))
    return manifest


def check_survey(manifest: dict, geojson: Path, tolerance: float = TOLERANCE) -> dict:
    """Patches that caused an event and have no spot within ``tolerance`` [m] of their span
    (``missed``), and spots with no patch of the route within it (``false_spots``)."""
    route = Route(tuple(tuple(p) for p in manifest["route"]))
    spots = json.loads(geojson.read_text())["features"] if geojson.exists() else []
    origin = route.origin
    spans = []
    for p in manifest["patches"]:
        lat, lon = route.at(np.arange(p["start"], p["end"] + 1.0, 1.0))
        spans.append(np.column_stack(to_local(lat, lon, origin)))
    distance = np.full((len(spots), len(spans)), np.inf)
    for i, s in enumerate(spots):
        lon, lat = s["geometry"]["coordinates"]
        x, y = to_local(lat, lon, origin)
        for k, span in enumerate(spans):
            distance[i, k] = float(np.min(np.hypot(span[:, 0] - x, span[:, 1] - y)))
    caused = [p["index"] for p in manifest["patches"] if p["caused_by"]]
    found = {k: float(distance[:, k].min()) if len(spots) else None for k in caused}
    return {"caused": caused,
            "missed": [k for k in caused if not len(spots) or distance[:, k].min() > tolerance],
            "false_spots": [s["properties"]["spot"] for i, s in enumerate(spots)
                            if distance[i].min() > tolerance],
            "nearest_spot": found, "spots": len(spots)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="adhesion-make-fleet",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("out", type=Path, help="folder for the bags and fleet.json")
    parser.add_argument("--trips", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--duration", type=float, default=60.0, help="[s] per trip")
    parser.add_argument("--rate", type=float, default=1000.0, help="[Hz] joint_states")
    parser.add_argument("--storage", default="sqlite3", choices=("sqlite3", "mcap"))
    args = parser.parse_args(argv)
    if args.trips < 1 or args.duration < 20.0:
        parser.error("--trips must be >= 1 and --duration >= 20 s")
    existing = [args.out / f"trip_{k:03d}" for k in range(args.trips)
                if (args.out / f"trip_{k:03d}").exists()]
    if existing:
        parser.error(f"{existing[0]} exists; choose another folder")
    manifest = make_fleet(args.out, args.trips, args.seed, args.duration, args.rate,
                          storage=args.storage)
    caused = [p["index"] for p in manifest["patches"] if p["caused_by"]]
    print(f"{args.trips} trips -> {args.out}; patches that caused an event: {caused}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
