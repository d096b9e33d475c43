"""adhesion-keystore: create and verify the SROS2 keystore of a secured deployment.

    adhesion-keystore create DIR [--policy P] [--enclave NAME ...] [--domain-id N]
    adhesion-keystore verify DIR [--policy P] [--enclave NAME ...]

``create`` writes (or extends) DIR with the CA, the signed governance and, per enclave of the
policy (default: all of the shipped least-privilege policy), an identity and its signed
permissions; an existing identity is kept. ``verify`` checks the chains, the signatures and
that each enclave's signed permissions grant exactly what the policy does; it prints every
finding and exits 1 when there is one. Exit 2: bad arguments, policy or keystore.
"""

from __future__ import annotations

import argparse
import os
import sys

from adhesion_sensor.security.keystore import (
    KeystoreError,
    create_keystore,
    keystore_enclaves,
    verify_keystore,
)
from adhesion_sensor.security.policy import PolicyError, default_policy, load_policy


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="adhesion-keystore", description=__doc__.split(
        "\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    verbs = parser.add_subparsers(dest="verb", required=True)
    for verb, text in (("create", "create or extend a keystore"),
                       ("verify", "check a keystore against the policy")):
        sub = verbs.add_parser(verb, help=text)
        sub.add_argument("keystore", help="keystore directory (ROS_SECURITY_KEYSTORE)")
        sub.add_argument("--policy", default=None,
                         help=f"SROS2 policy XML (default: {default_policy()})")
        sub.add_argument("--enclave", nargs="+", default=None, metavar="NAME",
                         help="enclaves to create or check (default: all of the policy, or "
                              "of the keystore for verify)")
    verbs.choices["create"].add_argument(
        "--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")),
        help="the ROS_DOMAIN_ID the nodes will use (default: $ROS_DOMAIN_ID, else 0)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        policy = load_policy(args.policy)
        if args.verb == "create":
            if not 0 <= args.domain_id <= 232:
                raise KeystoreError(f"--domain-id {args.domain_id}: not in 0..232")
            folders = create_keystore(args.keystore, policy, args.enclave or list(policy),
                                      args.domain_id)
            for folder in folders:
                print(f"enclave {folder}")
            print(f"keystore {args.keystore}: {len(folders)} enclaves for domain "
                  f"{args.domain_id}")
            return 0
        findings = verify_keystore(args.keystore, policy, args.enclave)
    except (PolicyError, KeystoreError) as error:
        print(f"adhesion-keystore: {error}", file=sys.stderr)
        return 2
    for finding in findings:
        print(f"FAIL {finding}")
    checked = args.enclave or keystore_enclaves(args.keystore)
    print(f"keystore {args.keystore}: {len(checked)} enclaves, {len(findings)} findings")
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main())
