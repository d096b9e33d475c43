"""``adhesion-calibrate``: J_m and r of each axle from commissioning recordings.

Reads the JointState (and NavSatFix) messages of one or more bags, fits J_m per axle at torque
steps where the load torque does not follow the creep (slips, flat curves) and r per axle from
GNSS over low-creep running (``core.calibration``), checks the signals (``core.plausibility``;
the observer, run with the params file's values, gives the encoder step), and writes the params
file with the calibrated values (one per joint; the rest kept), a report (``calibration.json``,
``calibration.png``) with a 95 % interval per value and the findings. Refuses (exit 2, with the
reason per value) when the bags hold nothing to calibrate from.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import yaml

from adhesion_sensor.core import calibration as cal
from adhesion_sensor.core import plausibility as plaus
from adhesion_sensor.core.estimator import AdhesionEstimator
from adhesion_sensor.core.geodesy import to_local
from adhesion_sensor.core.parameters import NODE_NAME, load_params_file, settings_from
from adhesion_sensor.io.bagio import (
    JOINT_STATES_TOPIC,
    POSITION_TOPIC,
    BagError,
    bag_topics,
    read_joint_states,
)


class Recording:
    """One bag's samples of the joints (rows: messages carrying every joint with finite
    values, in stamp order) and its GNSS fixes."""

    def __init__(self, bag: Path, topic: str, gnss_topic: str, joints: list[str]):
        topics = bag_topics(bag)
        if topic not in topics:
            raise BagError(f"{bag}: topic {topic} not in bag; topics: {', '.join(topics)}")
        extra = [gnss_topic] if gnss_topic in topics else []
        stamps, theta, torque, fixes = [], [], [], []
        self.dropped = 0
        self.joints = list(joints)
        names: set[str] = set()        # every joint name of the recording, for the errors
        for item in read_joint_states(bag, topic, extra):
            msg = item.message
            if item.topic != topic:
                if msg.status.status >= 0 and np.isfinite([msg.latitude, msg.longitude]).all():
                    fixes.append((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
                                  msg.latitude, msg.longitude, msg.position_covariance[0]))
                continue
            if not self.joints:
                self.joints = list(msg.name)
            names.update(msg.name)
            index = {name: k for k, name in enumerate(msg.name)}
            try:
                cols = [index[name] for name in self.joints]
                p, e = msg.position[cols], msg.effort[cols]
            except (KeyError, IndexError):
                self.dropped += 1
                continue
            if not (np.isfinite(p).all() and np.isfinite(e).all()) or (
                    stamps and msg.stamp <= stamps[-1]):
                self.dropped += 1
                continue
            stamps.append(msg.stamp)
            theta.append(p)
            torque.append(e)
        if len(stamps) < 100:
            absent = [joint for joint in self.joints if joint not in names]
            raise BagError(f"{bag}: fewer than 100 usable {topic} messages of the joints "
                           f"{self.joints}"
                           + (f"; {', '.join(absent)} in none of them" if absent else "")
                           + f"; the recording's joints: {', '.join(sorted(names)) or '(none)'}")
        self.bag = bag
        self.t = np.array(stamps)
        self.theta_raw = np.array(theta)
        self.torque = np.array(torque)
        self.fixes = np.array(fixes).reshape(-1, 4)


def calibrate(bags: list[Path], params: dict, topic: str = JOINT_STATES_TOPIC,
              gnss_topic: str = POSITION_TOPIC) -> dict:
    """The calibration of ``params`` (flat) from ``bags``: a dict with 'joints', per joint
    'motor_inertia' and 'wheel_radius' (value, ci95, windows, basis, datasheet) or a reason,
    and 'findings'."""
    settings = settings_from(params)
    axle = settings.estimator.axle
    recordings = [Recording(b, topic, gnss_topic, settings.joints) for b in bags]
    joints = recordings[0].joints
    n = len(joints)
    if not settings.joints:
        settings = settings_from({**params, "joints": joints})
        axle = settings.estimator.axle
    axle.check_axles(n)
    findings: list[plaus.Finding] = []
    windows: list[list[tuple[float, float]]] = [[] for _ in range(n)]
    radius = [cal.RadiusRuns() for _ in range(n)]
    unwrap = settings.gate.unwrap_period
    k_mu = np.broadcast_to(axle.mu_per_load_torque, n)
    speed = np.broadcast_to(axle.wheel_radius / axle.gear_ratio, n)
    for rec in recordings:
        if rec.joints != joints:
            raise ValueError(f"{rec.bag}: joints {rec.joints} differ from {joints}")
        if rec.dropped:
            findings.append(plaus.Finding("dropped_messages", "", f"{rec.bag}: {rec.dropped} "
                                        "messages without every joint, with a non-finite "
                                        "value or a stamp not after the last were skipped"))
        theta = np.column_stack([plaus.unwrapped(rec.theta_raw[:, i], unwrap) for i in range(n)])
        dt = np.diff(rec.t, prepend=rec.t[0] - settings.nominal_period)[:, None] * np.ones(n)
        estimator = AdhesionEstimator(settings.estimator, n, settings.nominal_period)
        estimator.run(theta, rec.torque, dt)
        fix_t, fix_lat, fix_lon, sigma = _fixes(rec.fixes)
        for i, joint in enumerate(joints):
            findings += plaus.plausibility(joint, rec.t, rec.theta_raw[:, i], rec.torque[:, i],
                                         settings.expected_rate, unwrap, float(k_mu[i]),
                                         float(speed[i]), axle.gravity)
            findings += plaus.encoder_finding(joint, float(estimator.encoder_step[i]))
            windows[i] += cal.inertia_windows(rec.t, theta[:, i], rec.torque[:, i])[0]
            if len(fix_t):
                radius[i].add(cal.radius_runs(fix_t, fix_lat, fix_lon, sigma, rec.t,
                                              theta[:, i], k_mu[i] * rec.torque[:, i])[0])
    has_gnss = any(len(r.fixes) for r in recordings)
    result = {"joints": joints, "bags": [str(b) for b in bags], "axles": {}}
    for i, joint in enumerate(joints):
        inertia = cal.inertia_estimate(windows[i])
        wheel = radius[i].estimate(axle.gear_ratio)
        result["axles"][joint] = {
            "motor_inertia": _entry(inertia, np.broadcast_to(axle.motor_inertia, n)[i],
                                    _inertia_reason(windows[i])),
            "wheel_radius": _entry(wheel, np.broadcast_to(axle.wheel_radius, n)[i],
                                   f"no GNSS topic {gnss_topic}" if not has_gnss else
                                   f"low-creep running with GNSS {radius[i].distance:.0f} m, "
                                   f"below {cal.MIN_DISTANCE:.0f} m (coast or run at "
                                   f"|mu| < {cal.LOW_MU})")}
    result["findings"] = [vars(f) for f in findings]
    return result


def _inertia_reason(windows: list[tuple[float, float]]) -> str:
    """Why an axle's J_m is not calibrated from these windows."""
    if not windows:
        return ("no slip with a torque step of at least "
                f"{cal.EXCITATION:.0%} of the torque range (J_m shows only where the load "
                "torque does not follow the torque: in a slip, or on a flat adhesion curve)")
    estimate = cal.combine(*zip(*windows), len(windows) * cal.WINDOW)
    return (f"{len(windows)} torque steps give {estimate.value:.4g} +- {estimate.ci95:.2g}, "
            f"an interval wider than {cal.MAX_INTERVAL:.0%} (more steps in a slip narrow it)")


def _fixes(fixes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """GNSS stamps [s], latitudes, longitudes [deg] in stamp order, and the fixes' RMS error
    per axis [m] (their stated covariance, else from the positions)."""
    if not len(fixes):
        return np.zeros(0), np.zeros(0), np.zeros(0), 0.0
    fixes = fixes[np.argsort(fixes[:, 0])]
    stated = fixes[:, 3]
    sigma = float(np.sqrt(np.median(stated))) if np.all(stated > 0) else cal.fix_noise(
        *to_local(fixes[:, 1], fixes[:, 2], (fixes[0, 1], fixes[0, 2])))
    return fixes[:, 0], fixes[:, 1], fixes[:, 2], sigma


def _entry(estimate: cal.Estimate | None, datasheet: float, reason: str) -> dict:
    if estimate is None:
        return {"datasheet": float(datasheet), "calibrated": False, "reason": reason}
    return {"datasheet": float(datasheet), "calibrated": True, "value": estimate.value,
            "ci95": estimate.ci95, "windows": estimate.windows, "basis": estimate.basis}


def write_params(source: Path, out: Path, result: dict) -> None:
    """``source`` with joints and the calibrated J_m and r (one per joint; a joint without a
    calibrated value keeps its datasheet one) in its observer section."""
    data = yaml.safe_load(source.read_text())
    key = next(k for k in (NODE_NAME, f"/{NODE_NAME}", "/**")
               if isinstance(data.get(k), dict) and "ros__parameters" in data[k])
    section = data[key]["ros__parameters"]
    section["joints"] = list(result["joints"])
    for name in ("motor_inertia", "wheel_radius"):
        entries = [result["axles"][j][name] for j in result["joints"]]
        if any(e["calibrated"] for e in entries):
            section[name] = [float(e["value"] if e["calibrated"] else e["datasheet"])
                             for e in entries]
    header = (f"# Observer parameters, calibrated by adhesion-calibrate from "
              f"{', '.join(result['bags'])}\n# (report: calibration.json beside it); "
              f"from {source}.\n")
    out.write_text(header + yaml.safe_dump(data, sort_keys=False))


def plot(result: dict, path: Path) -> None:
    """Per joint, the calibrated value and its interval against the datasheet's."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    joints = result["joints"]
    for ax, name, unit in zip(axes, ("motor_inertia", "wheel_radius"), ("kg m^2", "m")):
        for k, joint in enumerate(joints):
            e = result["axles"][joint][name]
            ax.plot(k, e["datasheet"], "kx", label="datasheet" if k == 0 else None)
            if e["calibrated"]:
                ax.errorbar(k, e["value"], yerr=e["ci95"], fmt="o", color="C0",
                            label="calibrated (95 %)" if k == 0 else None)
        ax.set_xticks(range(len(joints)), joints, rotation=30, fontsize=7)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="adhesion-calibrate", description=__doc__.split("\n")[0])
    parser.add_argument("bags", nargs="+", type=Path, metavar="BAG")
    parser.add_argument("--params-file", type=Path, required=True,
                        help="the observer's params file (datasheet values)")
    parser.add_argument("--out", type=Path, required=True,
                        help="the calibrated params file to write (report beside it)")
    parser.add_argument("--topic", default=JOINT_STATES_TOPIC, help="JointState topic")
    parser.add_argument("--gnss-topic", default=POSITION_TOPIC, help="NavSatFix topic")
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    args = parser.parse_args(argv)
    try:
        if args.out.exists() and not args.force:
            raise ValueError(f"{args.out} exists (--force replaces it)")
        result = calibrate(args.bags, load_params_file(args.params_file), args.topic,
                           args.gnss_topic)
    except (ValueError, BagError, OSError) as exc:
        print(f"adhesion-calibrate: error: {exc}", file=sys.stderr)
        return 2
    for f in result["findings"]:
        print(f"adhesion-calibrate: finding {f['code']}"
              f"{' (' + f['joint'] + ')' if f['joint'] else ''}: {f['message']}")
    usable = [(j, n) for j, a in result["axles"].items() for n, e in a.items() if e["calibrated"]]
    if not usable:
        reasons = {f"{n}: {e['reason']}" for a in result["axles"].values() for n, e in a.items()}
        print("adhesion-calibrate: error: nothing to calibrate from: " + "; ".join(
            sorted(reasons)), file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_params(args.params_file, args.out, result)
    report = args.out.with_name("calibration.json")
    report.write_text(json.dumps(result, indent=2))
    plot(result, args.out.with_name("calibration.png"))
    for joint, axle in result["axles"].items():
        for name, e in axle.items():
            text = (f"{e['value']:.5g} +- {e['ci95']:.2g} ({e['windows']} windows)"
                    if e["calibrated"] else f"kept {e['datasheet']:g}: {e['reason']}")
            print(f"adhesion-calibrate: {joint} {name} {text} (datasheet {e['datasheet']:g})")
    print(f"adhesion-calibrate: wrote {args.out}, {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
