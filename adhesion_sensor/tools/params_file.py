"""``adhesion-params``: a commented ROS 2 parameter file for the observer on your locomotive.

From the joint names and the four physical values of a datasheet, it writes a params YAML keyed
``/**`` (so it applies to the observer under any namespace or node name), with the sensor
settings a user must check, each line commented with its unit and meaning. The values are
validated by the node's own checks (``parameters.settings_from``) before anything is written,
and the gains designed from them are printed, with any gain warning.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from adhesion_sensor.core.gains import PER_AXLE
from adhesion_sensor.core.parameters import SPEC_BY_NAME, effective_values, settings_from

#: the parameters the file sets, in order: the four required ones, then the sensor settings
WRITTEN = ("motor_inertia", "gear_ratio", "wheel_radius", "axle_load", "train_mass_per_axle",
           "expected_rate", "unwrap_period", "max_abs_torque", "lock_parameters")


def params_yaml(values: dict, note: str = "") -> str:
    """The params file's text for ``values`` (joints, load_transfer if given, and the
    WRITTEN names)."""
    lines = ["# Observer parameters (adhesion_sensor), written by adhesion-params." +
             (f" {note}" if note else ""),
             "# Keyed '/**': applies to the observer under any node name or namespace.",
             "# Everything not listed has a default derived from these and the sample rate",
             "# (docs/nodes.md lists every parameter).",
             "/**:", "  ros__parameters:"]
    joints = ", ".join(values["joints"])
    lines.append(f"    joints: [{joints}]  # the axle motor joints of joint_states, in order")
    if values.get("load_transfer"):
        transfer = ", ".join(repr(float(c)) for c in values["load_transfer"])
        lines.append(f"    load_transfer: [{transfer}]  # "
                     f"{SPEC_BY_NAME['load_transfer'].description}")
    for name in WRITTEN:
        value = values[name]
        text = ("true" if value else "false") if isinstance(value, bool) else \
            f"[{', '.join(repr(float(v)) for v in value)}]" if isinstance(value, list) \
            else repr(float(value))
        lines.append(f"    {name}: {text}  # {SPEC_BY_NAME[name].description}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="adhesion-params", description=__doc__.split("\n")[0])
    parser.add_argument("--joints", nargs="+", required=True,
                        help="the axle motor joints, as named in your joint_states")
    parser.add_argument("--motor-inertia", type=float, nargs="+", required=True,
                        help="[kg m^2] J_m at the motor shaft: rotor plus the wheelset and "
                             "gearbox reflected through the gear ratio (one value, or one per "
                             "joint)")
    parser.add_argument("--gear-ratio", type=float, required=True,
                        help="[-] R_g, motor turns per wheel turn")
    parser.add_argument("--wheel-radius", type=float, nargs="+", required=True,
                        help="[m] r (one value, or one per joint)")
    parser.add_argument("--axle-load", type=float, nargs="+", required=True,
                        help="[kg] W per axle (one value, or one per joint)")
    parser.add_argument("--train-mass-per-axle", type=float, default=0.0,
                        help="[kg] the whole train's mass per driven axle, if known (tightens "
                             "the peak flag; default 0: unknown)")
    parser.add_argument("--load-transfer", type=float, nargs="+", default=[],
                        metavar="KG_PER_KN",
                        help="[kg per kN] weight transfer, one per joint in --joints order: the "
                             "load each axle gains per kN of the total tractive effort "
                             "(negative: it unloads; default: none)")
    parser.add_argument("--expected-rate", type=float, default=1000.0,
                        help="[Hz] your joint_states rate (default 1000)")
    parser.add_argument("--unwrap-period", type=float, default=0.0,
                        help="[rad] 6.283185307179586 for an encoder angle that wraps at +-pi "
                             "(default 0: the angle is continuous)")
    parser.add_argument("--max-abs-torque", type=float, default=1e6,
                        help="[N m] larger efforts are rejected as implausible")
    parser.add_argument("--lock-parameters", action="store_true",
                        help="refuse every runtime parameter change (production)")
    parser.add_argument("--out", type=Path, required=True, help="the params file to write")
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    args = parser.parse_args(argv)
    values = {"joints": args.joints, "load_transfer": args.load_transfer,
              **{name: getattr(args, name) for name in WRITTEN}}
    for name in PER_AXLE:          # one value for every axle, or a list per joint
        if len(values[name]) == 1:
            values[name] = values[name][0]
    try:
        settings = settings_from(values)
    except ValueError as exc:
        print(f"adhesion-params: error: {exc}", file=sys.stderr)
        return 2
    if args.out.exists() and not args.force:
        print(f"adhesion-params: error: {args.out} exists (--force replaces it)",
              file=sys.stderr)
        return 2
    args.out.write_text(params_yaml(values))
    designed = effective_values(settings)
    print(f"adhesion-params: wrote {args.out}: {len(args.joints)} axle(s) at "
          f"{args.expected_rate:g} Hz, observer bandwidth {designed['observer_bandwidth']:.1f} "
          f"rad/s, |T_L| bound {max(np.ravel(designed['max_load_torque'])):.0f} N m")
    for warning in settings.estimator.gain_warnings(settings.nominal_period):
        print(f"adhesion-params: warning: {warning}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
