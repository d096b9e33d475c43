"""``adhesion-demo``: the live plant + observer demo (the README's main command).

Starts the observer node, a recorder and the plant node as separate processes talking over
DDS (loopback only, private domain), runs a scenario (default: paper Case 1), records
joint_states, truth and estimates to a bag, then prints accuracy figures and writes the plot.

The demo's chain is reliable and every queue holds the whole run, so a loaded machine delays
estimates instead of losing them; the recorder ends once nothing has arrived for ``IDLE_END``
seconds after the plant ends (the observer has worked off its backlog). A live locomotive keeps
the nodes' sensor-data QoS (best effort, latest sample wins).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from adhesion_sensor.nodes.processes import executable, ros_env, start, stop
from adhesion_sensor.tools.replay_report import build_metrics, plot_report, read_live_bag

IDLE_END = 1.5
"""[s] the recorder ends this long after the last message it received."""


def reliable(endpoints: list[str], depth: int) -> list[str]:
    """``--ros-args`` overrides making each ``topic.publisher``/``topic.subscription`` reliable
    with a queue of ``depth`` messages."""
    args = []
    for endpoint in endpoints:
        args += ["-p", f"qos_overrides.{endpoint}.reliability:=reliable",
                 "-p", f"qos_overrides.{endpoint}.depth:={depth}"]
    return args


def run_depth(scenario: str) -> int:
    """A queue depth [messages] holding every sample of ``scenario`` (at least 1000)."""
    from adhesion_sim.scenario import load_scenario

    sc = load_scenario(scenario)
    return max(1000, int(sc.duration * sc.publish_rate) + 100)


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
             closed_loop: bool = False) -> Path:
    """Run plant, observer and recorder (and with ``closed_loop`` the traction controller, the
    plant taking its torque from it) as processes; returns the recorded bag."""
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "live_bag"
    if bag.exists():
        shutil.rmtree(bag)
    env = ros_env()
    sim_time = ["-p", "use_sim_time:=true"]
    depth = run_depth(scenario)
    recorder_log, observer_log, plant_log = (out / "recorder.log", out / "observer.log",
                                             out / "plant.log")
    recorder = start([executable("adhesion-record"), str(bag), "--reliability", "reliable",
                      "--depth", str(depth), "--idle", str(IDLE_END),
                      "--topics", "/joint_states", "/plant/truth", "/adhesion/estimate",
                      "--ros-args", *sim_time], recorder_log, env)
    observer = start([executable("adhesion_observer"), "--ros-args", "--params-file",
                      str(params_file), *sim_time,
                      *reliable(["/joint_states.subscription", "/adhesion/estimate.publisher"],
                                depth)],
                     observer_log, env)
    controller = None
    plant_args = []
    if closed_loop:
        controller = start([executable("traction_controller"), "--ros-args",
                            "-p", f"demand_scenario:={scenario}", *sim_time,
                            "-p", "qos_overrides./adhesion/estimate.subscription.reliability:="
                            "reliable"], out / "controller.log", env)
        plant_args = ["-p", "torque_source:=command"]
    try:
        _wait_for(recorder_log, "recording", recorder, 30)
        _wait_for(observer_log, "observing", observer, 30)
        if controller is not None:
            _wait_for(out / "controller.log", "ready", controller, 30)
        plant = start([executable("plant_node"), "--ros-args", "-p", f"scenario:={scenario}",
                       "-p", f"speed_factor:={speed_factor}", "-p", "start_delay:=1.0",
                       "-p", "wait_for_subscribers:=2", "-p", "wait_for_truth_subscribers:=1",
                       *reliable(["/joint_states.publisher", "/plant/truth.publisher"], depth),
                       *plant_args],
                      plant_log, env)
        code = plant.wait(timeout=600)
        if code != 0:
            raise RuntimeError(f"plant node failed ({code}):\n{plant_log.read_text()[-2000:]}")
        try:
            recorder.wait(timeout=120)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"{recorder_log.name}: still receiving 120 s after the plant "
                               f"ended") from None
    finally:
        if controller is not None:
            stop(controller)
        stop(observer)
        stop(recorder)
    return bag


def closed_loop_report(bag: Path, scenario: str, out: Path) -> dict:
    """Open loop (offline, same scenario) against the live closed loop; table and plot."""
    import numpy as np

    from adhesion_sensor.core.traction_control import closed_loop_figures
    from adhesion_sensor.io.bagio import TRUTH_TOPIC, read_topics, stamp_seconds
    from adhesion_sensor.tools.closed_loop import run
    from adhesion_sim.scenario import load_scenario

    sc = load_scenario(scenario)
    opened = run(sc)
    truth = [m.message for m in read_topics(bag, [TRUTH_TOPIC])]
    t = np.array([stamp_seconds(m.header.stamp) for m in truth])
    rows = {}
    for i, joint in enumerate(sc.joints):
        demand = np.array([sc.torque[i](x) for x in t]) * sc.vehicle.mu_per_load_torque
        closed = closed_loop_figures(t, np.array([m.mu[i] for m in truth]),
                                     np.array([m.mu_max[i] for m in truth]),
                                     np.array([m.creep_speed[i] for m in truth]),
                                     np.array([m.slope[i] for m in truth]), demand)
        rows[joint] = {"open_loop": opened.figures(i).as_dict(), "closed_loop": closed.as_dict()}
    plot_closed_loop(out / "closed_loop.png", sc, opened, t, truth)
    return rows


def plot_closed_loop(path: Path, sc, opened, t, truth) -> None:
    """Utilisation, creep speed and torque of axle 1, open loop against closed loop."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    mu_c = np.array([m.mu[0] for m in truth])
    mx_c = np.array([m.mu_max[0] for m in truth])
    ax[0].plot(opened.time, opened.mu[:, 0] / opened.mu_max[:, 0], "r-", label="open loop")
    ax[0].plot(t, mu_c / mx_c, "b-", label="closed loop")
    ax[1].plot(opened.time, opened.creep_speed[:, 0], "r-")
    ax[1].plot(t, [m.creep_speed[0] for m in truth], "b-")
    ax[1].set_yscale("symlog", linthresh=1.0)
    ax[2].plot(opened.time, opened.demand[:, 0], "k:", label="driver demand")
    ax[2].plot(t, [m.motor_torque[0] for m in truth], "b-", label="commanded (closed loop)")
    for a, label in zip(ax, ("mu / mu_max [-]", "creep v_s [m/s]", "T_m [N m]")):
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    ax[2].legend(fontsize=8)
    ax[2].set_xlabel("time [s]")
    fig.suptitle(f"{sc.name}: re-adhesion control on the sensor")
    fig.tight_layout()
    fig.savefig(path, dpi=85)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="adhesion-demo", description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="case1_dry_to_wet")
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    parser.add_argument("--params-file", type=Path, default=None,
                        help="observer parameters (default: config/observer.yaml)")
    parser.add_argument("--speed-factor", type=float, default=1.0)
    parser.add_argument("--closed-loop", action="store_true",
                        help="add the traction controller: the plant takes its torque from it")
    args = parser.parse_args(argv)
    from adhesion_sensor.core.parameters import config_path
    params = args.params_file or config_path("observer.yaml")
    env = ros_env()
    print(f"adhesion demo: scenario {args.scenario}, DDS domain {env['ROS_DOMAIN_ID']} "
          f"({env['ROS_AUTOMATIC_DISCOVERY_RANGE']}), output {args.out}")
    t0 = time.monotonic()
    try:
        bag = run_live(args.scenario, args.out, params, args.speed_factor, args.closed_loop)
    except RuntimeError as exc:
        print(f"adhesion-demo: error: {exc}", file=sys.stderr)
        return 1
    series, truth = read_live_bag(bag)
    metrics = build_metrics(series, truth)
    plot_report(args.out / "demo.png", series, truth, f"live demo: {args.scenario}")
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    print(f"\nrecorded {bag} in {time.monotonic() - t0:.1f} s; estimates of "
          f"{len(series)} axle(s)\n")
    print(f"{'joint':<22}{'samples':>8}{'mu RMSE':>10}{'dmu/dt MAE':>12}{'slips':>7}"
          f"{'missed':>8}{'flag delay':>12}{'stable flagged':>16}")
    for joint, m in metrics.items():
        f = m["flag"]
        delay = f["detection_delay_max"]
        delay = "-" if delay is None else f"{1000 * delay:.0f} ms"
        print(f"{joint:<22}{len(series[joint].stamp):>8}{m['mu_rmse']:>10.5f}"
              f"{m['mu_dot_mae']:>12.5f}{f['episodes']:>7}{f['missed']:>8}{delay:>12}"
              f"{100 * f['stable_flagged_share']:>14.2f} %")
    print(f"\nplot: {args.out / 'demo.png'}")
    if args.closed_loop:
        rows = closed_loop_report(bag, args.scenario, args.out)
        (args.out / "closed_loop.json").write_text(json.dumps(rows, indent=2))
        print(f"\n{'joint':<22}{'loop':<8}{'utilisation':>12}{'overload util.':>15}"
              f"{'peak v_s':>11}{'past peak':>11}")
        for joint, r in rows.items():
            for loop in ("open_loop", "closed_loop"):
                f = r[loop]
                print(f"{joint:<22}{loop.split('_')[0]:<8}{f['mean_utilisation']:>12.3f}"
                      f"{f['overload_utilisation']:>15.3f}"
                      f"{f['peak_creep_speed']:>9.2f} m/s{f['time_past_peak']:>9.2f} s")
        print(f"plot: {args.out / 'closed_loop.png'}")
    return 0 if metrics else 1


if __name__ == "__main__":
    raise SystemExit(main())
