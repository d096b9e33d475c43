"""Fleet survey: events and spots (pure), positions in the simulator, and the whole tool on a
small simulated fleet over a real 2-worker dask.distributed cluster."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from adhesion_sensor.core.geodesy import to_geodetic, to_local
from adhesion_sensor.core.survey_events import EventSettings, EventTracker, cluster_spots
from adhesion_sensor.io.bagio import POSITION_TOPIC, bag_topics, read_topics
from adhesion_sim.fleet import check_survey, make_fleet
from adhesion_sim.offline import write_scenario_bag
from adhesion_sim.route import Route
from adhesion_sim.scenario import ScenarioError, parse_scenario

PARAMS = Path(__file__).resolve().parents[1] / "config" / "observer.yaml"
ORIGIN = (52.0, 5.0)


# --- pure parts -------------------------------------------------------------------------------

def test_geodesy_round_trip_and_scale():
    lat, lon = to_geodetic([0.0, 1000.0, -250.0], [0.0, 500.0, 2000.0], ORIGIN)
    x, y = to_local(lat, lon, ORIGIN)
    assert np.allclose(x, [0.0, 1000.0, -250.0], atol=1e-6)
    assert np.allclose(y, [0.0, 500.0, 2000.0], atol=1e-6)
    # one minute of latitude is one nautical mile (1852 m) within 0.2 %
    assert to_local(52.0 + 1 / 60, 5.0, ORIGIN)[1] == pytest.approx(1852.0, rel=2e-3)


def test_route_positions_lie_along_the_polyline():
    route = Route(((52.0, 5.0), (52.0, 5.01), (52.005, 5.01)))
    first = route.length - float(to_local(52.005, 5.01, (52.0, 5.01))[1])
    lat, lon = route.at([0.0, 300.0, first, first + 200.0, 1e9])
    x, y = to_local(lat, lon, route.origin)
    assert np.allclose(y[:3], 0.0, atol=1e-6) and x[1] == pytest.approx(300.0)
    assert x[3] == pytest.approx(x[2]) and y[3] == pytest.approx(200.0)
    assert (lat[4], lon[4]) == pytest.approx((52.005, 5.01))     # clamped at the end
    heading = Route.straight((52.0, 5.0), 90.0)
    lat, lon = heading.at([100.0])
    assert to_local(lat, lon, heading.origin)[0][0] == pytest.approx(100.0, rel=1e-6)


@pytest.mark.parametrize("route, field", [
    ({"points": [[52.0, 5.0]]}, "route.points"),
    ({"points": [[52.0, 5.0], [52.0, 5.0]]}, "route.points"),
    ({"start": [52.0, 5.0]}, "route.heading"),
    ({"start": [95.0, 5.0], "heading": 0}, "route.start[0]"),
    ({"points": [[52.0, 5.0], [52.1, 5.0]], "rate": 0}, "route.rate"),
    ({"points": [[52.0, 5.0], [52.1, 5.0]], "colour": 1}, "route.colour"),
    ({"heading": 3}, "route"),
])
def test_bad_routes_are_refused_by_field(route, field):
    with pytest.raises(ScenarioError) as err:
        parse_scenario({"duration": 1.0, "route": route})
    assert err.value.field == field


def test_simulated_bag_carries_gnss_fixes_on_the_route(tmp_path):
    scenario = parse_scenario({
        "duration": 2.0, "publish_rate": 500.0, "initial_speed": 20.0,
        "torque": {"type": "constant", "value": 3000.0},
        "route": {"start": list(ORIGIN), "heading": 90.0, "start_distance": 100.0,
                  "rate": 5.0}})
    write_scenario_bag(scenario, tmp_path / "bag", truth=False)
    assert bag_topics(tmp_path / "bag") == {"/joint_states": 1000, POSITION_TOPIC: 11}
    fixes = [m.message for m in read_topics(tmp_path / "bag", [POSITION_TOPIC])]
    east = to_local([f.latitude for f in fixes], [f.longitude for f in fixes], ORIGIN)[0]
    # start 100 m along the route, then about 20 m/s; every 0.2 s
    assert east[0] == pytest.approx(100.04, abs=0.05)
    assert np.diff(east) == pytest.approx(4.0, rel=0.02)
    assert fixes[0].header.frame_id == "gnss_link" and fixes[0].status.status == 0


def _feed_in_blocks(tracker, t, mu, peak, valid, accel, blocks):
    for part in np.array_split(np.arange(len(t)), blocks):
        tracker.feed("j", t[part], mu[part], peak[part], valid[part], accel[part])
    return tracker.finish()


def test_events_are_the_same_in_any_blocking_and_count_what_they_drop():
    t = np.arange(0, 10.0, 0.001)
    mu = np.full(len(t), 0.2)
    peak = np.zeros(len(t), bool)
    peak[(t >= 2.0) & (t < 2.5)] = True          # an episode
    peak[(t >= 6.0) & (t < 6.02)] = True         # a blip: counted, not listed
    mu[(t >= 2.0) & (t < 2.5)] = -0.04           # braking: |mu| counts
    accel = np.zeros(len(t))
    accel[(t >= 2.1) & (t < 2.4)] = -100.0       # the wheel decelerating: demand beyond |mu|
    settings = EventSettings(accel_to_mu=EventSettings().demand_margin)
    one = EventTracker(settings)
    whole = _feed_in_blocks(one, t, mu, peak, np.ones(len(t), bool), accel, 1)
    many = _feed_in_blocks(EventTracker(settings), t, mu, peak, np.ones(len(t), bool), accel, 7)
    assert whole == many
    assert [(e.kind, round(e.start, 3), round(e.end, 3)) for e in whole] == [
        ("flag", 2.0, 2.5), ("low_mu", 2.1, 2.4)]
    assert whole[0].min_mu == pytest.approx(0.04) and whole[0].mean_mu == pytest.approx(0.04)
    assert one.short == {"flag": 1, "low_mu": 0}
    stats = one.statistics()["j"]
    assert stats["flagged_time"] == pytest.approx(0.52, abs=2e-3)
    assert stats["min_mu"] == pytest.approx(0.04)


def test_low_mu_needs_a_demand_and_a_valid_estimate():
    t = np.arange(0, 2.0, 0.001)
    mu = np.full(len(t), 0.03)          # light notch: low |mu| because little was asked
    zeros, ones = np.zeros(len(t)), np.ones(len(t), bool)
    tracker = EventTracker(EventSettings(accel_to_mu=1e-3))
    assert _feed_in_blocks(tracker, t, mu, ~ones, ones, zeros, 3) == []
    slipping = np.full(len(t), 50.0)    # the wheel spins up: 0.05 more demanded
    assert [e.kind for e in _feed_in_blocks(EventTracker(EventSettings(accel_to_mu=1e-3)), t,
                                            mu, ~ones, ones, slipping, 3)] == ["low_mu"]
    assert _feed_in_blocks(EventTracker(EventSettings(accel_to_mu=1e-3)), t, mu, ~ones, ~ones,
                           slipping, 3) == []


def test_spots_cluster_within_the_radius_only():
    x = np.array([0.0, 10.0, 19.0, 300.0, 305.0, np.nan])
    lat, lon = to_geodetic(np.nan_to_num(x), np.zeros(len(x)), ORIGIN)
    lat[-1] = np.nan
    spots = cluster_spots(lat, lon, [0.05, 0.02, 0.04, 0.08, 0.07, 0.01],
                          ["a", "b", "b", "a", "a", "c"], ["flag"] * 6, radius=20.0)
    assert [(s.events, s.bags, s.worst_mu) for s in sorted(spots, key=lambda s: s.longitude)] \
        == [(3, 2, 0.02), (2, 1, 0.07)]
    east = sorted(float(to_local(s.latitude, s.longitude, ORIGIN)[0]) for s in spots)
    assert east == pytest.approx([10.0, 302.5], abs=1e-6)
    assert len(cluster_spots(lat, lon, np.zeros(6), list("abcdef"), ["flag"] * 6, 4.0)) == 5


def test_the_validation_sees_missed_patches_and_false_spots(tmp_path):
    """check_survey must read 'bad' on a survey that found nothing or found a spot
    everywhere (what a flag stuck on would give)."""
    manifest = {"route": [[52.0, 5.0], [52.0, 5.05]],
                "patches": [{"index": 0, "start": 500.0, "end": 540.0, "caused_by": ["t"]},
                            {"index": 1, "start": 1500.0, "end": 1510.0, "caused_by": []}]}
    route = Route(((52.0, 5.0), (52.0, 5.05)))

    def geojson(distances):
        lat, lon = route.at(distances)
        path = tmp_path / f"spots{len(distances)}.geojson"
        path.write_text(json.dumps({"type": "FeatureCollection", "features": [
            {"type": "Feature", "geometry": {"type": "Point", "coordinates": [b, a]},
             "properties": {"spot": k}} for k, (a, b) in enumerate(zip(lat, lon))]}))
        return path

    good = check_survey(manifest, geojson([515.0, 1505.0]))
    assert good["missed"] == [] and good["false_spots"] == []
    assert check_survey(manifest, tmp_path / "none.geojson")["missed"] == [0]
    everywhere = check_survey(manifest, geojson(np.arange(0.0, 3000.0, 100.0)))
    assert everywhere["missed"] == [] and len(everywhere["false_spots"]) == 28
    assert check_survey(manifest, geojson([565.0]))["missed"] == [0]   # 25 m past the end


# --- the tool on a small fleet, real cluster ----------------------------------------------

@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    """Three 30 s trips at 500 Hz (seed 4: two autumn trips slip on the leaf patch at
    650-690 m, one dry), a truncated copy of one bag and a folder that is no bag."""
    root = tmp_path_factory.mktemp("fleet")
    manifest = make_fleet(root / "fleet", trips=3, seed=4, duration=30.0, rate=500.0,
                          log=lambda _: None)
    broken = root / "broken"
    shutil.copytree(root / "fleet" / "trip_000", broken / "truncated")
    db = next((broken / "truncated").glob("*.db3"))
    db.write_bytes(db.read_bytes()[:30_000])
    (broken / "no_metadata").mkdir()
    (broken / "no_metadata" / "x.db3").write_bytes(b"not a database")
    return root, manifest


@pytest.fixture(scope="module")
def surveyed(fleet):
    from adhesion_sensor.tools.survey import run_survey
    root, manifest = fleet
    totals = run_survey([str(root / "fleet"), str(root / "broken")], PARAMS, root / "out",
                        workers=2, progress=_Quiet())
    return root, manifest, totals


class _Quiet:
    def update(self, record):
        pass


def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.mark.ros
def test_survey_finds_the_patch_and_reports_the_bad_bags(surveyed):
    root, manifest, totals = surveyed
    out = root / "out"
    assert totals["workers"] == 2 and totals["ok"] == 3 and totals["failed"] == 2
    assert manifest["patches"][0]["caused_by"], "the fleet must slip on the leaf patch"
    check = check_survey(manifest, out / "low_adhesion.geojson")
    assert check["missed"] == [] and check["false_spots"] == [], check
    summary = {r["bag"]: r for r in _rows(out / "summary.csv")}
    assert summary["truncated"]["status"] == "failed"
    assert summary["truncated"]["reason"].startswith("BagError: ")
    assert summary["no_metadata"]["status"] == "failed" and summary["no_metadata"]["reason"]
    for bag in ("trip_000", "trip_001", "trip_002"):
        assert summary[bag]["status"] == "ok" and int(summary[bag]["messages"]) == 15_000
    events = _rows(out / "events.csv")
    slipped = set(manifest["patches"][0]["caused_by"])
    assert {e["bag"] for e in events if e["spot"]} == slipped
    assert all(e["latitude"] and float(e["duration"]) >= 0.05 for e in events)
    assert (out / "map.png").stat().st_size > 10_000


@pytest.mark.ros
def test_survey_estimates_equal_the_replay_tool(surveyed, tmp_path):
    import pyarrow.dataset as ds

    from adhesion_sensor.tools.replay import run_replay
    root, _, _ = surveyed
    data = ds.dataset(root / "out" / "estimates", partitioning="hive").to_table()
    assert set(data.column("bag").to_pylist()) == {"trip_000", "trip_001", "trip_002"}
    mask = np.array(data.column("bag").to_pylist()) == "trip_001"
    run_replay(root / "fleet" / "trip_001", PARAMS, tmp_path / "replay", plot=False)
    rows = _rows(tmp_path / "replay" / "estimates.csv")
    assert int(mask.sum()) == len(rows)
    for name in ("mu", "mu_dot"):
        got = np.array(data.column(name).to_pylist())[mask]
        assert np.array_equal(got, [float(r[name]) for r in rows])
    assert np.array_equal(np.array(data.column("peak").to_pylist())[mask],
                          [r["peak"] == "1" for r in rows])
    assert np.array(data.column("joint").to_pylist())[mask].tolist() == [r["joint"]
                                                                         for r in rows]


@pytest.mark.ros
def test_survey_rerun_reuses_done_bags_unless_forced(surveyed):
    from dask.distributed import Client, LocalCluster

    from adhesion_sensor.core.parameters import load_params_file
    from adhesion_sensor.tools.survey import event_settings, run_survey
    from adhesion_sensor.tools.survey_bag import SurveyOptions
    root, _, first = surveyed
    inputs = [str(root / "fleet"), str(root / "broken")]
    # a cluster of the user's own (--scheduler): used as it is, left running
    with LocalCluster(n_workers=1, threads_per_worker=1, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        again = run_survey(inputs, PARAMS, root / "out", scheduler=cluster.scheduler_address,
                           progress=_Quiet())
        with Client(cluster) as client:
            assert len(client.scheduler_info()["workers"]) == 1
    assert again["scheduler"] == cluster.scheduler_address and again["workers"] == 1
    assert (again["reused"], again["failed"], again["messages"]) == (3, 2, 0)
    assert again["spots"] == first["spots"] and again["events"] == first["events"]
    params = load_params_file(PARAMS)
    forced = run_survey([str(root / "fleet" / "trip_002")], PARAMS, root / "out", workers=1,
                        options=SurveyOptions(params, events=event_settings(params),
                                              force=True), progress=_Quiet())
    assert (forced["reused"], forced["ok"], forced["messages"]) == (0, 1, 15_000)


def test_bags_are_named_by_the_shortest_distinct_tail_of_their_path():
    """Bags in folders of the same name (loco1/input, loco2/input) keep readable names."""
    from adhesion_sensor.tools.survey import bag_keys
    keys = bag_keys([Path("/r/loco1/input"), Path("/r/loco2/input"), Path("/r/depot/x/case1"),
                     Path("/r/yard/x/case1"), Path("/r/solo")])
    assert keys == ["loco1_input", "loco2_input", "depot_x_case1", "yard_x_case1", "solo"]
