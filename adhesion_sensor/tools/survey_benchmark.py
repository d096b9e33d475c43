"""``adhesion-benchmark survey``: the fleet survey's whole command with 1 and 2 local workers,
a rerun that reuses every bag, worker memory against bag length, and the validation against
the fleet's known patches; writes results/survey.md and the map picture."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from adhesion_sensor.core.parameters import config_path

LONG_TRIP = 300.0     # [s] the long bag of the memory check (the fleet's are 60 s)


def _survey_command(fleet: Path, out: Path, workers: int) -> tuple[float, dict]:
    """Wall time of the whole ``adhesion-survey`` process and its survey.json."""
    cmd = [sys.executable, "-m", "adhesion_sensor.tools.survey", str(fleet), "--params-file",
           str(config_path("observer.yaml")), "--out", str(out), "--workers", str(workers)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0, json.loads((out / "survey.json").read_text())


def _worker_peak_rss(bag: Path, out: Path) -> tuple[float, int]:
    """Peak RSS [MB] of a fresh process surveying one bag as a worker does, and its
    messages."""
    code = ("import json, resource, sys\n"
            "from adhesion_sensor.core.parameters import load_params_file\n"
            "from adhesion_sensor.tools.survey import event_settings\n"
            "from adhesion_sensor.tools.survey_bag import SurveyOptions, survey_bag\n"
            "p = load_params_file(sys.argv[3])\n"
            "r = survey_bag(sys.argv[1], 'bag', sys.argv[2], SurveyOptions(p, "
            "events=event_settings(p)))\n"
            "assert r['status'] == 'ok', r\n"
            "print(json.dumps([resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "
            "r['messages']]))\n")
    done = subprocess.run([sys.executable, "-c", code, str(bag), str(out),
                           str(config_path("observer.yaml"))], check=True,
                          capture_output=True, text=True)
    rss, messages = json.loads(done.stdout.strip().splitlines()[-1])
    return rss, messages


def run_survey_benchmark(fleet: Path, out: Path, figures: Path) -> None:
    """Run every section and write ``out``/survey.md (and the map to ``figures``)."""
    import numpy as np

    from adhesion_sim.fleet import check_survey, make_fleet, trip_scenario
    from adhesion_sim.offline import write_scenario_bag
    from adhesion_sim.scenario import parse_scenario
    lines = ["# Fleet survey benchmark", "",
             "`bash scripts/benchmark.sh survey` on this machine (2 cores). Every time is the "
             "wall time of the whole `adhesion-survey` process (interpreter, local cluster "
             "start, every bag, every output: Parquet, CSVs, GeoJSON, map).", ""]

    def say(text: str = "") -> None:
        print(text, flush=True)
        lines.append(text)

    if not (fleet / "fleet.json").exists():
        t0 = time.perf_counter()
        make_fleet(fleet, trips=20, seed=1)
        print(f"fleet generated in {time.perf_counter() - t0:.0f} s", flush=True)
    manifest = json.loads((fleet / "fleet.json").read_text())
    trips = len(manifest["trips"])
    with tempfile.TemporaryDirectory(prefix="survey-bench-") as tmp:
        tmp = Path(tmp)
        say(f"## Whole command: {trips} trips of the validation fleet "
            f"(`adhesion-make-fleet --trips 20 --seed 1`: 60 s at 1 kHz, 1-4 axles)")
        say()
        say("| workers | wall [s] | bags/s | messages/s | inner messages/s | events | spots |")
        say("|---|---|---|---|---|---|---|")
        results = {}
        for workers in (1, 2):
            wall, totals = _survey_command(fleet, tmp / f"w{workers}", workers)
            results[workers] = (wall, totals)
            say(f"| {workers} | {wall:.1f} | {trips / wall:.2f} | "
                f"{totals['messages'] / wall:,.0f} | {totals['messages_per_second']:,.0f} | "
                f"{totals['events']} | {totals['spots']} |")
        wall, totals = _survey_command(fleet, tmp / "w2", 2)
        say()
        say(f"Rerun of the 2-worker survey (every bag reused: same content, same settings): "
            f"{wall:.1f} s wall, {totals['reused']} of {totals['bags']} reused.")
        say("'messages' are JointState messages (one per sample, all axles); 'inner' is "
            "survey.json's figure (from the cluster's start to the written tables, without "
            "the interpreter start).")
        summary = (tmp / "w2" / "summary.csv").read_text().splitlines()
        seconds = [float(row.rsplit(",", 1)[1]) for row in summary[1:]]
        say(f"Per bag inside a worker: median {np.median(seconds):.2f} s for 60,000 "
            f"messages ({60_000 / np.median(seconds):,.0f} messages/s per worker).")
        say()
        check = check_survey(manifest, tmp / "w2" / "low_adhesion.geojson")
        say("## Validation against the known patches")
        say()
        for p in manifest["patches"]:
            near = check["nearest_spot"].get(p["index"])
            say(f"- patch {p['index']} ({p['condition']}, {p['start']:.0f}-{p['end']:.0f} m): "
                f"caused an event in {len(p['caused_by'])} trips"
                + (f"; nearest spot {near:.1f} m" if near is not None else ""))
        say(f"- missed patches: {check['missed'] or 'none'}; spots with no patch within "
            f"{manifest['tolerance']:.0f} m: {check['false_spots'] or 'none'} "
            f"({check['spots']} spots)")
        say()
        figures.mkdir(parents=True, exist_ok=True)
        shutil.copy(tmp / "w2" / "map.png", figures / "survey_map.png")

        say("## Worker memory against bag length")
        say()
        rss = []
        for duration in (60.0, LONG_TRIP):
            data, _ = trip_scenario(0, np.random.default_rng(7), duration, 1000.0)
            bag = tmp / f"long_{duration:.0f}"
            write_scenario_bag(parse_scenario(data), bag, truth=False)
            mb, messages = _worker_peak_rss(bag, tmp / f"mem_{duration:.0f}")
            rss.append(mb)
            say(f"- {duration:.0f} s bag ({messages:,} messages, {data['n_axles']} axle(s)): "
                f"peak RSS of the surveying process {mb:.0f} MB")
        say(f"- growth for {LONG_TRIP / 60:.0f}x the length: {rss[1] - rss[0]:+.0f} MB")
        say()
    (out / "survey.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'survey.md'} and {figures / 'survey_map.png'}")
