"""Offline replay: a rosbag2 of joint_states through the same pipeline as the observer node.

``adhesion-replay BAG --params-file PARAMS.yaml --out DIR [--topic /joint_states]`` writes
DIR/estimates.csv, DIR/estimates/ (rosbag2 of AdhesionEstimate), DIR/report.json and
DIR/report.png. Output is assembled in a temporary folder beside DIR and moved into place only
when complete.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

from adhesion_sensor.core.estimator import ESTIMATOR_NAMES
from adhesion_sensor.core.parameters import load_params_file, settings_from
from adhesion_sensor.io.bagio import JOINT_STATES_TOPIC, TRUTH_TOPIC, BagError
from adhesion_sensor.io.replay_outputs import BackgroundWriter, OutputWriter
from adhesion_sensor.tools.replay_report import (
    BackgroundPlot,
    build_report,
    draw_panels,
    plot_panels,
    rounded,
)
from adhesion_sensor.tools.replay_run import replay


def run_replay(bag: str | Path, params_file: str | Path, out_dir: str | Path,
               topic: str = JOINT_STATES_TOPIC, truth_topic: str = TRUTH_TOPIC,
               storage: str = "sqlite3", plot: bool = True, progress: bool = False,
               estimator: str | None = None, force: bool = False,
               background: bool = True, bulk_outputs: bool = True) -> dict:
    """The whole tool: replay, then write every output atomically into ``out_dir``;
    ``background``: the estimate bag is written by a second process
    (``replay_outputs.BackgroundWriter``) and the plot drawn by a third
    (``replay_report.BackgroundPlot``), else both in this one; ``bulk_outputs`` false writes
    every output message by message (the benchmark's reference path).

    Raises:
        FileExistsError: ``out_dir`` exists (not empty) and ``force`` is false.
        BagError, ValueError: unreadable bag, bad parameters.
        OSError: the outputs could not be written.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not force and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise FileExistsError(f"{out_dir} exists; choose another --out or pass --force to "
                              f"replace it")
    params = load_params_file(params_file)
    if estimator:
        params["estimator"] = estimator
    settings = settings_from(params)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    # mode from the umask like any folder the user makes (mkdtemp would give 0700)
    staging = out_dir.parent / f".{out_dir.name}.partial.{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    plotter = None
    try:
        if plot and background:
            plotter = BackgroundPlot()
        writer = (BackgroundWriter if background else OutputWriter)(staging, storage)
        try:
            result = replay(bag, settings, topic, truth_topic, keep_outputs=False,
                            progress=progress, sink=writer if bulk_outputs else writer.__call__)
            # report and plot while the bag process finishes its queue
            report = rounded(build_report(result, bag, settings))
            (staging / "report.json").write_text(json.dumps(report, indent=2, default=float))
            if plot:
                panels = plot_panels(result.series, result.truth)
                title = f"adhesion replay: {Path(bag).name}"
                if plotter is not None:
                    plotter.draw(staging / "report.png", panels, title)
                else:
                    draw_panels(staging / "report.png", panels, title)
        except BaseException:
            writer.close(abort=True)
            raise
        writer.close()
        if plotter is not None:
            plotter.wait()
        if out_dir.is_dir():
            shutil.rmtree(out_dir)
        elif out_dir.exists():
            out_dir.unlink()
        staging.rename(out_dir)
    finally:
        if plotter is not None:
            plotter.close()
        shutil.rmtree(staging, ignore_errors=True)
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="adhesion-replay", description=__doc__.split("\n")[0])
    parser.add_argument("bag", help="rosbag2 directory (sqlite3 or mcap)")
    parser.add_argument("--params-file", required=True,
                        help="ROS 2 parameter YAML with an adhesion_observer section")
    parser.add_argument("--out", required=True,
                        help="output directory (refused if it exists, unless --force)")
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    parser.add_argument("--topic", default=JOINT_STATES_TOPIC, help="JointState topic")
    parser.add_argument("--truth-topic", default=TRUTH_TOPIC, help="simulator truth topic")
    parser.add_argument("--storage", default="sqlite3", choices=("sqlite3", "mcap"),
                        help="storage of DIR/estimates")
    parser.add_argument("--no-plot", action="store_true", help="skip report.png")
    parser.add_argument("--estimator", default=None, choices=ESTIMATOR_NAMES,
                        help="override the parameter file's estimator")
    args = parser.parse_args(argv)
    try:
        report = run_replay(args.bag, args.params_file, args.out, args.topic, args.truth_topic,
                            args.storage, not args.no_plot, progress=sys.stderr.isatty(),
                            estimator=args.estimator, force=args.force)
    except (BagError, ValueError, OSError) as exc:
        print(f"adhesion-replay: error: {exc}", file=sys.stderr)
        return 2
    print(f"{report['messages']} messages, {report['estimates_published']} estimates, "
          f"rejections: {report['rejections'] or 'none'} -> {args.out}")
    for finding in report["findings"]:
        print(f"  warning: {finding['joint']}: {finding['message']}")
    for joint, m in report["metrics"].items():
        f = m["flag"]
        delay = f["detection_delay_max"]
        print(f"  {joint}: mu RMSE {m['mu_rmse']:.5f}, d(mu)/dt MAE {m['mu_dot_mae']:.5f} /s; "
              f"flag: {100 * f['stable_flagged_share']:.2f} % of stable time flagged, "
              f"{f['false_rises']} false rises, slips {f['episodes']} (missed {f['missed']}), "
              f"detection delay {'-' if delay is None else f'{1000 * delay:.0f} ms'}, "
              f"down past the peak {1000 * f['dropped_time']:.0f} ms")
    outputs = ["report.json", "estimates.csv"] + ([] if args.no_plot else ["report.png"])
    print("report: " + ", ".join(str(Path(args.out) / name) for name in reversed(outputs)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
