"""The enclave of each node, and the environment that starts a node secured.

Enclaves are folders of an SROS2 keystore holding one identity and its permissions; a node
uses one with ``--ros-args --enclave NAME`` (the shipped launch file passes them always: they
take effect only with ``ROS_SECURITY_ENABLE=true``).
"""

from __future__ import annotations

from pathlib import Path

OBSERVER = "/adhesion/observer"
PLANT = "/adhesion/plant"
CONTROLLER = "/adhesion/controller"
RECORDER = "/adhesion/recorder"
MONITOR = "/adhesion/monitor"
OPERATOR = "/adhesion/operator"
ENCLAVE_FILES = ("cert.pem", "key.pem", "identity_ca.cert.pem", "permissions_ca.cert.pem",
                 "governance.p7s", "permissions.p7s")


class KeystoreError(ValueError):
    """A keystore that cannot be created or used (the message names the reason)."""


def enclave_dir(keystore: str | Path, enclave: str) -> Path:
    """The folder of ``enclave`` (``/adhesion/observer``) in ``keystore``."""
    return Path(keystore) / "enclaves" / enclave.strip("/")


def secure_environment(keystore: str | Path, enclaves: list[str]) -> dict[str, str]:
    """ROS_SECURITY_* variables for nodes of ``enclaves`` in ``keystore`` (Enforce: a node
    without valid keys does not start); KeystoreError naming what is missing."""
    if not str(keystore):
        raise KeystoreError("secure mode needs keystore:=DIR (create one with "
                            "`adhesion-keystore create DIR`)")
    root = Path(keystore).expanduser().resolve()
    if not (root / "public" / "ca.cert.pem").is_file():
        raise KeystoreError(f"{root}: not a keystore (no public/ca.cert.pem; create one with "
                            f"`adhesion-keystore create {root}`)")
    for enclave in enclaves:
        missing = [name for name in ENCLAVE_FILES
                   if not (enclave_dir(root, enclave) / name).is_file()]
        if missing:
            raise KeystoreError(f"{root}: enclave {enclave} missing or incomplete (no "
                                f"{', '.join(missing)}; add it with `adhesion-keystore create "
                                f"{root} --enclave {enclave}`)")
    return {"ROS_SECURITY_KEYSTORE": str(root), "ROS_SECURITY_ENABLE": "true",
            "ROS_SECURITY_STRATEGY": "Enforce"}
