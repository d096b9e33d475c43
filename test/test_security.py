"""The SROS2 keystore of adhesion-keystore: policy grants, chains, signatures, tampering.

No DDS here: the documents are checked with the package's own verifier and, where the openssl
command exists, independently with ``openssl smime -verify`` / ``openssl verify``.
"""

from __future__ import annotations

import shutil
import stat
import subprocess
from pathlib import Path

import pytest

from adhesion_sensor.security import enclaves, pki
from adhesion_sensor.security.keystore import (
    KeystoreError,
    create_keystore,
    keystore_enclaves,
    verify_keystore,
)
from adhesion_sensor.security.policy import (
    PolicyError,
    load_policy,
    resolve,
    service_grants,
)
from adhesion_sensor.tools import keystore as keystore_command

ALL = ["/adhesion/observer", "/adhesion/plant", "/adhesion/controller", "/adhesion/recorder",
       "/adhesion/monitor", "/adhesion/operator"]
PARAMETER_SERVICES = {"describe_parameters", "get_parameter_types", "get_parameters",
                      "list_parameters", "set_parameters", "set_parameters_atomically"}


@pytest.fixture(scope="module")
def policy():
    return load_policy()


@pytest.fixture(scope="module")
def made(tmp_path_factory, policy) -> Path:
    """A keystore of every enclave of the shipped policy, domain 7 (never modified)."""
    root = tmp_path_factory.mktemp("keystore") / "ks"
    create_keystore(root, policy, list(policy), 7)
    return root


@pytest.fixture()
def keystore(made, tmp_path) -> Path:
    """A copy of ``made`` the test may tamper with."""
    copy = tmp_path / "ks"
    shutil.copytree(made, copy, symlinks=True)
    return copy


def test_names_resolve_as_ros_does():
    assert resolve("/clock", "/", "n") == "/clock"
    assert resolve("~/get_parameters", "/", "obs") == "/obs/get_parameters"
    assert resolve("joint_states", "/loco1", "obs") == "/loco1/joint_states"
    assert resolve("~/x", "/loco1/", "obs") == "/loco1/obs/x"
    served = service_grants({"/obs/get_parameters"}, set())
    called = service_grants(set(), {"/obs/get_parameters"})
    assert served.publish == {"rr/obs/get_parametersReply"} == called.subscribe
    assert served.subscribe == {"rq/obs/get_parametersRequest"} == called.publish


def test_shipped_policy_separates_roles(policy):
    assert sorted(policy) == sorted(ALL)
    estimate, joints = "rt/adhesion/estimate", "rt/joint_states"
    observer_parameters = {f"rq/adhesion_observer/{s}Request" for s in PARAMETER_SERVICES}
    assert estimate in policy[enclaves.OBSERVER].publish
    assert joints in policy[enclaves.OBSERVER].subscribe
    assert joints in policy[enclaves.PLANT].publish
    # only the plant writes joint states, only the observer writes estimates
    for name, grants in policy.items():
        assert (joints in grants.publish) == (name == enclaves.PLANT), name
        assert (estimate in grants.publish) == (name == enclaves.OBSERVER), name
    # the monitor reads, and cannot reach the observer's parameters; the operator can
    for role in (enclaves.MONITOR, enclaves.OPERATOR):
        assert {estimate, "rt/diagnostics"} <= policy[role].subscribe
    assert not observer_parameters & policy[enclaves.MONITOR].publish
    assert observer_parameters <= policy[enclaves.OPERATOR].publish
    for name in (enclaves.PLANT, enclaves.CONTROLLER, enclaves.RECORDER, enclaves.MONITOR):
        assert not any(t.startswith("rq/adhesion_observer/") for t in policy[name].publish)


@pytest.mark.parametrize("text, reason", [
    ("<policy><enclaves/></policy>", "no enclave"),
    ("<nope/>", "not an SROS2 policy"),
    ("<policy><enclaves><enclave path='/a'><profiles><profile node='n'>"
     "<topics publish='DENY'><topic>x</topic></topics></profile></profiles></enclave>"
     "</enclaves></policy>", "only ALLOW"),
    ("<policy><enclaves><enclave path='/a'><profiles><profile node='n'>"
     "<actions call='ALLOW'><action>x</action></actions></profile></profiles></enclave>"
     "</enclaves></policy>", "only <topics> and <services>"),
    ("<policy><enclaves><enclave path='/a'><profiles><profile node='n'>"
     "<services publish='ALLOW'><service>x</service></services></profile></profiles>"
     "</enclave></enclaves></policy>", "is not a rule"),
    ("<policy><enclaves><enclave path='a'/></enclaves></policy>", "relative"),
    ("<policy><enclaves>", "cannot read"),
])
def test_bad_policies_are_refused_with_the_reason(tmp_path, text, reason):
    path = tmp_path / "policy.xml"
    path.write_text(text)
    with pytest.raises(PolicyError, match=reason):
        load_policy(path)


def test_created_keystore_verifies_and_has_sros2_layout(made, policy):
    assert verify_keystore(made, policy) == []
    assert keystore_enclaves(made) == sorted(ALL)
    for name in ("identity_ca", "permissions_ca"):
        assert (made / "public" / f"{name}.cert.pem").resolve() == \
            (made / "public" / "ca.cert.pem").resolve()
    observer = made / "enclaves" / "adhesion" / "observer"
    assert sorted(p.name for p in observer.iterdir()) == sorted(
        [*enclaves.ENCLAVE_FILES, "permissions.xml"])
    # private keys: owner only
    for key in [made / "private" / "ca.key.pem", observer / "key.pem"]:
        assert stat.S_IMODE(key.stat().st_mode) == 0o600
    assert stat.S_IMODE((made / "private").stat().st_mode) == 0o700
    cert = pki.read_certificate(observer / "cert.pem")
    assert pki.common_name(cert) == "/adhesion/observer"


@pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl command")
def test_openssl_accepts_the_chains_and_signatures(made):
    ca = made / "public" / "permissions_ca.cert.pem"
    for enclave in ALL:
        folder = made / "enclaves" / enclave.strip("/")
        subprocess.run(["openssl", "verify", "-CAfile", str(ca), str(folder / "cert.pem")],
                       check=True, capture_output=True)
        out = subprocess.run(["openssl", "smime", "-verify", "-in",
                              str(folder / "permissions.p7s"), "-CAfile", str(ca), "-text"],
                             check=True, capture_output=True).stdout
        assert out.replace(b"\r\n", b"\n") == (folder / "permissions.xml").read_bytes()
    subprocess.run(["openssl", "smime", "-verify", "-in", str(made / "enclaves" /
                    "governance.p7s"), "-CAfile", str(ca), "-out", "/dev/null"],
                   check=True, capture_output=True)


def _observer(keystore: Path) -> Path:
    return keystore / "enclaves" / "adhesion" / "observer"


def _rogue(keystore: Path, tmp_path: Path, policy) -> Path:
    """A second keystore with its own CA (an attacker's)."""
    rogue = tmp_path / "rogue"
    create_keystore(rogue, policy, [enclaves.OBSERVER], 7)
    return rogue


def _edit_signed(path: Path, old: bytes = b"<topic>rt/diagnostics</topic>",
                 new: bytes = b"<topic>rt/joint_states</topic>") -> None:
    """Change the signed content of ``path`` (the signature left as it was)."""
    text = path.read_bytes()
    assert old in text
    path.write_bytes(text.replace(old, new, 1))


@pytest.mark.parametrize("tamper, finding", [
    (lambda ks, tmp, pol: _edit_signed(_observer(ks) / "permissions.p7s"), "edited after signing"),
    (lambda ks, tmp, pol: (_observer(ks) / "permissions.xml").write_text("<dds/>"),
     "differs from the signed permissions.p7s"),
    (lambda ks, tmp, pol: shutil.copy(_observer(_rogue(ks, tmp, pol)) / "permissions.p7s",
                                      _observer(ks) / "permissions.p7s"),
     "does not verify"),
    (lambda ks, tmp, pol: [shutil.copy(_observer(_rogue(ks, tmp, pol)) / name,
                                       _observer(ks) / name) for name in ("cert.pem", "key.pem")],
     "not issued by the keystore's identity CA"),
    (lambda ks, tmp, pol: shutil.copy(ks / "enclaves" / "adhesion" / "plant" / "key.pem",
                                      _observer(ks) / "key.pem"),
     "does not belong to cert.pem"),
    (lambda ks, tmp, pol: _edit_signed(ks / "enclaves" / "governance.p7s", b"ENCRYPT",
                                       b"NONE"),
     "governance.p7s: the content does not match"),
    (lambda ks, tmp, pol: (_observer(ks) / "permissions.p7s").write_bytes(b"garbage"),
     "not a multipart/signed"),
    (lambda ks, tmp, pol: (_observer(ks) / "permissions.p7s").write_bytes(
        (_observer(ks) / "permissions.p7s").read_bytes().replace(b"MII", b"MIX", 1)),
     "not PKCS#7 signed data"),
    (lambda ks, tmp, pol: shutil.rmtree(ks / "enclaves" / "adhesion" / "monitor"),
     "enclave missing"),
])
def test_tampered_keystore_is_refused_with_a_named_finding(keystore, policy, tmp_path,
                                                           tamper, finding):
    tamper(keystore, tmp_path, policy)
    found = verify_keystore(keystore, policy, ALL)
    assert any(finding in f for f in found), found


def test_permissions_checked_against_the_policy(keystore, policy, tmp_path):
    """Signed permissions that grant what the policy does not (an older or wider policy) are
    a finding; so is a policy that now grants more."""
    wider = dict(policy)
    wider[enclaves.MONITOR] = policy[enclaves.OPERATOR]
    create_keystore(keystore, wider, [enclaves.MONITOR], 7)
    found = verify_keystore(keystore, policy)
    assert len(found) == 1 and "grants differ from the policy" in found[0]
    assert "rq/adhesion_observer/set_parametersRequest" in found[0]


def test_create_is_idempotent_and_refuses_what_it_cannot_do(keystore, policy):
    cert = (_observer(keystore) / "cert.pem").read_bytes()
    create_keystore(keystore, policy, [enclaves.OBSERVER], 7)
    assert (_observer(keystore) / "cert.pem").read_bytes() == cert   # identity kept
    assert verify_keystore(keystore, policy) == []
    with pytest.raises(KeystoreError, match="/adhesion/intruder not in the policy"):
        create_keystore(keystore, policy, ["/adhesion/intruder"], 7)
    with pytest.raises(KeystoreError, match="another ROS_DOMAIN_ID than 8"):
        create_keystore(keystore, policy, [enclaves.OBSERVER], 8)


def test_command_creates_verifies_and_fails_on_tampering(tmp_path, capsys):
    root = tmp_path / "ks"
    assert keystore_command.main(["create", str(root), "--enclave", enclaves.OBSERVER,
                                  enclaves.PLANT, "--domain-id", "3"]) == 0
    assert keystore_enclaves(root) == [enclaves.OBSERVER, enclaves.PLANT]
    assert keystore_command.main(["verify", str(root)]) == 0
    assert "2 enclaves, 0 findings" in capsys.readouterr().out
    _edit_signed(_observer(root) / "permissions.p7s")
    assert keystore_command.main(["verify", str(root)]) == 1
    assert "FAIL" in capsys.readouterr().out
    assert keystore_command.main(["create", str(tmp_path / "x"), "--enclave", "/nope"]) == 2
    assert "/nope not in the policy" in capsys.readouterr().err
    assert keystore_command.main(["create", str(tmp_path / "y"), "--domain-id", "300"]) == 2


def test_secure_environment_names_what_is_missing(made, tmp_path):
    env = enclaves.secure_environment(made, [enclaves.OBSERVER, enclaves.PLANT])
    assert env == {"ROS_SECURITY_KEYSTORE": str(made.resolve()), "ROS_SECURITY_ENABLE": "true",
                   "ROS_SECURITY_STRATEGY": "Enforce"}
    with pytest.raises(KeystoreError, match="needs keystore:=DIR"):
        enclaves.secure_environment("", [enclaves.OBSERVER])
    with pytest.raises(KeystoreError, match="not a keystore"):
        enclaves.secure_environment(tmp_path, [enclaves.OBSERVER])
    partial = tmp_path / "partial"
    create_keystore(partial, load_policy(), [enclaves.PLANT], 0)
    with pytest.raises(KeystoreError, match="enclave /adhesion/observer missing"):
        enclaves.secure_environment(partial, [enclaves.OBSERVER, enclaves.PLANT])
    (partial / "enclaves" / "adhesion" / "plant" / "permissions.p7s").unlink()
    with pytest.raises(KeystoreError, match=r"no permissions\.p7s"):
        enclaves.secure_environment(partial, [enclaves.PLANT])
