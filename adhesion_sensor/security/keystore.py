"""An SROS2 keystore written and checked with the package's own code (``ros2 security`` and
its sros2 library are not on PyPI).

Layout (as sros2 0.13 writes it, so ``ROS_SECURITY_KEYSTORE`` and ``--enclave`` work
unchanged)::

    DIR/public/ca.cert.pem           the CA (identity_ca / permissions_ca.cert.pem link to it)
    DIR/private/ca.key.pem           its key (identity_ca / permissions_ca.key.pem link to it)
    DIR/enclaves/governance.xml|.p7s the governance document, signed by the permissions CA
    DIR/enclaves/<enclave>/          cert.pem, key.pem (the enclave's identity),
                                     permissions.xml|.p7s (its grants, signed), and links to
                                     governance.p7s, identity_ca and permissions_ca.cert.pem
"""

from __future__ import annotations

import datetime
import os
from pathlib import Path
from xml.etree import ElementTree

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization

from adhesion_sensor.security import pki
from adhesion_sensor.security.documents import (
    governance_document,
    permissions_document,
    read_permissions,
)
from adhesion_sensor.security.enclaves import KeystoreError, enclave_dir
from adhesion_sensor.security.policy import Grants

CA_NAME = "adhesion_sensor CA"
CA_FILES = ("identity_ca", "permissions_ca")
ENCLAVE_LINKS = ("identity_ca.cert.pem", "permissions_ca.cert.pem", "governance.p7s")


def _link_source(keystore: Path, link: str) -> Path:
    """The keystore file an enclave's ENCLAVE_LINKS entry points to."""
    return keystore / ("enclaves" if link.endswith(".p7s") else "public") / link


def _link(target: Path, link: Path) -> None:
    relative = os.path.relpath(target, link.parent)
    if link.is_symlink() or link.exists():
        link.unlink()
    link.symlink_to(relative)


def _authority(keystore: Path, domain_id: int) -> tuple:
    """(CA certificate, CA key) of ``keystore``, created with its governance when new."""
    public, private = keystore / "public", keystore / "private"
    cert_path, key_path = public / "ca.cert.pem", private / "ca.key.pem"
    governance = keystore / "enclaves" / "governance.xml"
    if cert_path.exists() != key_path.exists():
        raise KeystoreError(f"{keystore}: one of ca.cert.pem and ca.key.pem is missing")
    if not cert_path.exists():
        for folder in (public, private, keystore / "enclaves"):
            folder.mkdir(parents=True, exist_ok=True)
        private.chmod(0o700)
        key = pki.new_key()
        pki.write_key(key, key_path)
        pki.write_certificate(pki.certificate(CA_NAME, key), cert_path)
        for name in CA_FILES:
            _link(cert_path, public / f"{name}.cert.pem")
            _link(key_path, private / f"{name}.key.pem")
    cert, key = pki.read_certificate(cert_path), pki.read_key(key_path)
    document = governance_document(domain_id)
    if governance.exists() and governance.read_bytes() != document:
        raise KeystoreError(f"{governance}: written for another ROS_DOMAIN_ID than "
                            f"{domain_id} (use that id, or a new keystore)")
    if not governance.exists() or not governance.with_suffix(".p7s").exists():
        governance.write_bytes(document)
        governance.with_suffix(".p7s").write_bytes(pki.sign_smime(document, cert, key))
    return cert, key


def create_keystore(keystore: str | Path, policy: dict[str, Grants], enclaves: list[str],
                    domain_id: int) -> list[Path]:
    """Create (or extend) ``keystore`` with ``enclaves`` of ``policy``; an enclave's existing
    identity is kept, its permissions are rewritten from the policy. Returns their folders."""
    keystore = Path(keystore)
    unknown = [name for name in enclaves if name not in policy]
    if unknown:
        raise KeystoreError(f"enclave {', '.join(unknown)} not in the policy (its enclaves: "
                            f"{', '.join(policy)})")
    ca_cert, ca_key = _authority(keystore, domain_id)
    folders = []
    for name in enclaves:
        folder = enclave_dir(keystore, name)
        folder.mkdir(parents=True, exist_ok=True)
        cert_path, key_path = folder / "cert.pem", folder / "key.pem"
        if not (cert_path.exists() and key_path.exists()):
            key = pki.new_key()
            pki.write_key(key, key_path)
            pki.write_certificate(pki.certificate(name, key, ca_cert, ca_key), cert_path)
        cert = pki.read_certificate(cert_path)
        document = permissions_document(name, policy[name], domain_id,
                                        cert.not_valid_before_utc, cert.not_valid_after_utc)
        (folder / "permissions.xml").write_bytes(document)
        (folder / "permissions.p7s").write_bytes(pki.sign_smime(document, ca_cert, ca_key))
        for link in ENCLAVE_LINKS:
            _link(_link_source(keystore, link), folder / link)
        folders.append(folder)
    return folders


def keystore_enclaves(keystore: str | Path) -> list[str]:
    """The enclave names of ``keystore`` (folders under enclaves/ holding a key.pem)."""
    root = Path(keystore) / "enclaves"
    return sorted("/" + str(key.parent.relative_to(root)) for key in root.rglob("key.pem"))


def _signed(path: Path, ca, findings: list[str]) -> bytes | None:
    """The content of the signed document ``path`` (.p7s) if it verifies with ``ca`` and
    equals its .xml beside it; else a finding."""
    try:
        content = pki.verify_smime(path.read_bytes(), ca)
    except (OSError, pki.SignatureError) as error:
        findings.append(f"{path}: {error}")
        return None
    xml = path.with_suffix(".xml")
    if not xml.exists() or xml.read_bytes().replace(b"\r\n", b"\n") != content:
        findings.append(f"{xml}: differs from the signed {path.name} (DDS reads the .p7s)")
    return content


def _valid_now(cert, label: str, findings: list[str]) -> None:
    now = datetime.datetime.now(datetime.timezone.utc)
    if not cert.not_valid_before_utc <= now <= cert.not_valid_after_utc:
        findings.append(f"{label}: certificate not valid now (valid "
                        f"{cert.not_valid_before_utc:%Y-%m-%d} to "
                        f"{cert.not_valid_after_utc:%Y-%m-%d})")


def _verify_enclave(keystore: Path, name: str, ca, domains: set[str],
                    policy: dict[str, Grants], findings: list[str]) -> None:
    folder = enclave_dir(keystore, name)
    for link in ENCLAVE_LINKS:
        source = _link_source(keystore, link)
        if not (folder / link).exists() or (folder / link).read_bytes() != source.read_bytes():
            findings.append(f"{folder / link}: missing or not the keystore's {link}")
    try:
        cert = pki.read_certificate(folder / "cert.pem")
        key = pki.read_key(folder / "key.pem")
    except (OSError, ValueError) as error:
        findings.append(f"{folder}: cannot read cert.pem/key.pem: {error}")
        return
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, InvalidSignature):
        findings.append(f"{folder / 'cert.pem'}: not issued by the keystore's identity CA")
    if pki.common_name(cert) != name:
        findings.append(f"{folder / 'cert.pem'}: subject CN={pki.common_name(cert)}, "
                        f"not {name}")
    raw = serialization.PublicFormat.SubjectPublicKeyInfo
    if (key.public_key().public_bytes(serialization.Encoding.DER, raw)
            != cert.public_key().public_bytes(serialization.Encoding.DER, raw)):
        findings.append(f"{folder / 'key.pem'}: does not belong to cert.pem")
    _valid_now(cert, str(folder / "cert.pem"), findings)
    content = _signed(folder / "permissions.p7s", ca, findings)
    if content is None:
        return
    try:
        subject, grants, grant_domains, default = read_permissions(content)
    except (ValueError, ElementTree.ParseError) as error:
        findings.append(f"{folder / 'permissions.p7s'}: not a permissions document: {error}")
        return
    if subject != f"CN={name}" or default != "DENY" or grant_domains != domains:
        findings.append(f"{folder / 'permissions.p7s'}: subject {subject}, default {default}, "
                        f"domains {sorted(grant_domains)} (expected CN={name}, DENY, the "
                        f"governance's {sorted(domains)})")
    if name not in policy:
        findings.append(f"{name}: enclave not in the policy")
    elif grants != policy[name]:
        wanted = policy[name]
        extra = (grants.publish - wanted.publish) | (grants.subscribe - wanted.subscribe)
        lacking = (wanted.publish - grants.publish) | (wanted.subscribe - grants.subscribe)
        findings.append(f"{folder / 'permissions.p7s'}: grants differ from the policy "
                        f"(beyond it: {sorted(extra)}; missing: {sorted(lacking)})")


def verify_keystore(keystore: str | Path, policy: dict[str, Grants],
                    enclaves: list[str] | None = None) -> list[str]:
    """Findings (empty: sound) of ``keystore``: the CA, the signed governance, and for each
    enclave (default: all) its identity chain, key, links and signed permissions against the
    policy."""
    keystore = Path(keystore)
    findings: list[str] = []
    try:
        ca = pki.read_certificate(keystore / "public" / "ca.cert.pem")
        ca.verify_directly_issued_by(ca)
    except (OSError, ValueError, TypeError, InvalidSignature) as error:
        return [f"{keystore / 'public' / 'ca.cert.pem'}: not a self-signed CA: {error}"]
    _valid_now(ca, "the keystore CA", findings)
    for name in CA_FILES:
        path = keystore / "public" / f"{name}.cert.pem"
        if not path.exists() or path.read_bytes() != ca.public_bytes(serialization.Encoding.PEM):
            findings.append(f"{path}: missing or not the keystore CA")
    governance = _signed(keystore / "enclaves" / "governance.p7s", ca, findings)
    domains: set[str] = set()
    if governance is not None:
        try:
            domains = {d.text for d in
                       ElementTree.fromstring(governance).iterfind(".//domains/id")}
        except ElementTree.ParseError as error:
            findings.append(f"{keystore / 'enclaves' / 'governance.p7s'}: not XML: {error}")
    present = keystore_enclaves(keystore)
    for name in present if enclaves is None else enclaves:
        if name not in present:
            findings.append(f"{enclave_dir(keystore, name)}: enclave missing from the keystore")
            continue
        _verify_enclave(keystore, name, ca, domains, policy, findings)
    return findings
