"""``adhesion-demo``: the live plant + observer demo (the README's main command).

Starts the observer node, a recorder and the plant node as separate processes talking over
DDS (loopback only, private domain), runs a scenario (default: paper Case 1), records
joint_states, truth and estimates to a bag, then prints accuracy figures and writes the plot.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

from adhesion_sensor.processes import executable, ros_env, start, stop
from adhesion_sensor.replay import build_metrics, plot_report, read_live_bag

RELIABLE_JOINTS = ["-p", "qos_overrides./joint_states.publisher.reliability:=reliable",
                   "-p", "qos_overrides./joint_states.publisher.depth:=1000"]


def _wait_for(log: Path, text: str, proc, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.exists() and text in log.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            raise RuntimeError(f"{log.name}: process ended early:\n{log.read_text()[-2000:]}")
        time.sleep(0.1)
    raise RuntimeError(f"{log.name}: no '{text}' after {timeout} s")


def run_live(scenario: str, out: Path, params_file: Path, speed_factor: float = 1.0,
             extra_plant_args: list[str] | None = None) -> Path:
    """Run plant, observer and recorder as processes; returns the recorded bag."""
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "live_bag"
    if bag.exists():
        shutil.rmtree(bag)
    env = ros_env()
    sim_time = ["-p", "use_sim_time:=true"]
    recorder_log, observer_log, plant_log = (out / "recorder.log", out / "observer.log",
                                             out / "plant.log")
    recorder = start([executable("adhesion-record"), str(bag), "--reliability", "reliable",
                      "--topics", "/joint_states", "/plant/truth", "/adhesion/estimate",
                      "--ros-args", *sim_time], recorder_log, env)
    observer = start([executable("adhesion_observer"), "--ros-args", "--params-file",
                      str(params_file), *sim_time,
                      "-p", "qos_overrides./joint_states.subscription.reliability:=reliable",
                      "-p", "qos_overrides./joint_states.subscription.depth:=1000",
                      "-p", "qos_overrides./adhesion/estimate.publisher.reliability:=reliable",
                      "-p", "qos_overrides./adhesion/estimate.publisher.depth:=1000"],
                     observer_log, env)
    try:
        _wait_for(recorder_log, "recording", recorder, 30)
        _wait_for(observer_log, "observing", observer, 30)
        plant = start([executable("plant_node"), "--ros-args", "-p", f"scenario:={scenario}",
                       "-p", f"speed_factor:={speed_factor}", "-p", "start_delay:=1.0",
                       *RELIABLE_JOINTS, *(extra_plant_args or [])], plant_log, env)
        code = plant.wait(timeout=600)
        if code != 0:
            raise RuntimeError(f"plant node failed ({code}):\n{plant_log.read_text()[-2000:]}")
        time.sleep(1.0)
    finally:
        stop(observer)
        stop(recorder)
    return bag


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="adhesion-demo", description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="case1_dry_to_wet")
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    parser.add_argument("--params-file", type=Path, default=None,
                        help="observer parameters (default: config/observer.yaml)")
    parser.add_argument("--speed-factor", type=float, default=1.0)
    args = parser.parse_args(argv)
    from adhesion_sensor.parameters import config_path
    params = args.params_file or config_path("observer.yaml")
    env = ros_env()
    print(f"adhesion demo: scenario {args.scenario}, DDS domain {env['ROS_DOMAIN_ID']} "
          f"({env['ROS_AUTOMATIC_DISCOVERY_RANGE']}), output {args.out}")
    t0 = time.monotonic()
    try:
        bag = run_live(args.scenario, args.out, params, args.speed_factor)
    except RuntimeError as exc:
        print(f"adhesion-demo: error: {exc}", file=sys.stderr)
        return 1
    series, truth = read_live_bag(bag)
    metrics = build_metrics(series, truth)
    plot_report(args.out / "demo.png", series, truth, f"live demo: {args.scenario}")
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    print(f"\nrecorded {bag} in {time.monotonic() - t0:.1f} s; estimates of "
          f"{len(series)} axle(s)\n")
    print(f"{'joint':<22}{'samples':>8}{'mu RMSE':>10}{'dmu/dt MAE':>12}{'flag delay':>12}"
          f"{'false rises':>12}")
    for joint, m in metrics.items():
        delay = "-" if m["flag_rise_delay"] is None else f"{1000 * m['flag_rise_delay']:.0f} ms"
        print(f"{joint:<22}{len(series[joint].stamp):>8}{m['mu_rmse']:>10.5f}"
              f"{m['mu_dot_mae']:>12.5f}{delay:>12}{m['false_rises']:>12}")
    print(f"\nplot: {args.out / 'demo.png'}")
    return 0 if metrics else 1


if __name__ == "__main__":
    raise SystemExit(main())
