"""Keys, certificates and S/MIME signatures of a DDS-Security keystore (on ``cryptography``).

DDS-Security's builtin plugins (PKI-DH, Access-Permissions) take ECDSA P-256 keys (9.3.1),
X.509 certificates, and governance/permissions documents signed as S/MIME (PKCS#7, detached,
``text/plain``) by the permissions CA. ``verify_smime`` is the check Fast DDS makes when it
loads a signed document: the signer's signature over the signed attributes, and the attributes'
message digest over the MIME-canonical content.
"""

from __future__ import annotations

import base64
import datetime
import hashlib
import re
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.hazmat.primitives.serialization import pkcs7
from cryptography.x509.oid import NameOID

VALIDITY = datetime.timedelta(days=3650)
# certificates start a day early: a peer whose clock is behind must not see them as future
EARLY = datetime.timedelta(days=1)
_MESSAGE_DIGEST = bytes.fromhex("06092a864886f70d010904")   # OID 1.2.840.113549.1.9.4
_TEXT_HEADER = b"Content-Type: text/plain\r\n\r\n"


class SignatureError(ValueError):
    """An S/MIME document that is malformed or whose signature does not verify."""


def new_key() -> ec.EllipticCurvePrivateKey:
    """A fresh P-256 private key."""
    return ec.generate_private_key(ec.SECP256R1())


def certificate(subject: str, key: ec.EllipticCurvePrivateKey,
                issuer: x509.Certificate | None = None,
                issuer_key: ec.EllipticCurvePrivateKey | None = None) -> x509.Certificate:
    """Certificate of ``key`` with ``CN=subject``: a self-signed CA when ``issuer`` is None,
    else an end-entity certificate signed by ``issuer_key``."""
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)])
    now = datetime.datetime.now(datetime.timezone.utc)
    builder = (x509.CertificateBuilder()
               .subject_name(name)
               .issuer_name(name if issuer is None else issuer.subject)
               .serial_number(x509.random_serial_number())
               .not_valid_before(now - EARLY)
               .not_valid_after(now + VALIDITY)
               .public_key(key.public_key())
               .add_extension(x509.BasicConstraints(ca=issuer is None,
                                                    path_length=1 if issuer is None else None),
                              critical=issuer is None))
    return builder.sign(key if issuer_key is None else issuer_key, hashes.SHA256())


def write_key(key: ec.EllipticCurvePrivateKey, path: Path) -> None:
    """PEM (PKCS#8, unencrypted, as DDS-Security loads it) readable by the owner only."""
    path.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                       serialization.PrivateFormat.PKCS8,
                                       serialization.NoEncryption()))
    path.chmod(0o600)


def read_key(path: Path) -> ec.EllipticCurvePrivateKey:
    return serialization.load_pem_private_key(path.read_bytes(), None)


def write_certificate(cert: x509.Certificate, path: Path) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def read_certificate(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def common_name(cert: x509.Certificate) -> str:
    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(names[0].value) if names else ""


def sign_smime(content: bytes, cert: x509.Certificate,
               key: ec.EllipticCurvePrivateKey) -> bytes:
    """``content`` signed as a detached text/plain S/MIME message (SROS2's .p7s files)."""
    return (pkcs7.PKCS7SignatureBuilder().set_data(content)
            .add_signer(cert, key, hashes.SHA256())
            .sign(serialization.Encoding.SMIME,
                  [pkcs7.PKCS7Options.Text, pkcs7.PKCS7Options.DetachedSignature]))


def _tlv(data: bytes, at: int) -> tuple[int, int, int]:
    """(tag, start of value, end) of the DER element at ``at``."""
    if at + 2 > len(data):
        raise SignatureError("truncated DER")
    tag, length, start = data[at], data[at + 1], at + 2
    if length & 0x80:
        count = length & 0x7F
        length = int.from_bytes(data[start:start + count], "big")
        start += count
    if start + length > len(data):
        raise SignatureError("truncated DER")
    return tag, start, start + length


def _children(data: bytes, start: int, end: int) -> list[tuple[int, int, int, int]]:
    """(tag, element start, value start, end) of the elements in data[start:end]."""
    out = []
    while start < end:
        tag, value, stop = _tlv(data, start)
        out.append((tag, start, value, stop))
        start = stop
    return out


def _signer_info(der: bytes) -> tuple[bytes, bytes, bytes]:
    """(DER of the signed attributes as a SET, their message digest, signature) of the first
    signer of a PKCS#7 SignedData ContentInfo."""
    _, value, end = _tlv(der, 0)
    content = [c for c in _children(der, value, end) if c[0] == 0xA0]
    if not content:
        raise SignatureError("no signed data")
    _, signed_data, stop = _tlv(der, content[0][2])
    signers = [c for c in _children(der, signed_data, stop) if c[0] == 0x31][-1]
    _, info, info_end = _tlv(der, signers[2])
    fields = _children(der, info, info_end)
    attributes = [f for f in fields if f[0] == 0xA0]
    signature = [f for f in fields if f[0] == 0x04]
    if not attributes or not signature:
        raise SignatureError("a signer without signed attributes or signature")
    _, attr_start, attr_value, attr_end = attributes[0]
    signed = b"\x31" + der[attr_start + 1:attr_end]
    digest = None
    for _, _, item, item_end in _children(der, attr_value, attr_end):
        parts = _children(der, item, item_end)
        if der[parts[0][1]:parts[0][3]] == _MESSAGE_DIGEST:
            _, octets, octets_end = _tlv(der, parts[1][2])
            digest = der[octets:octets_end]
    if digest is None:
        raise SignatureError("no message digest among the signed attributes")
    return signed, digest, der[signature[0][2]:signature[0][3]]


def verify_smime(document: bytes, signer: x509.Certificate) -> bytes:
    """The signed content of a detached text/plain S/MIME ``document`` (LF line ends), after
    checking that ``signer``'s key signed it; SignatureError otherwise."""
    boundary = re.search(rb'boundary="([^"]+)"', document)
    if boundary is None:
        raise SignatureError("not a multipart/signed S/MIME document")
    parts = re.split(rb"\r?\n--" + re.escape(boundary.group(1)) + rb"(?:--)?\r?\n",
                     b"\n" + document.split(b"\n", 1)[1])
    if len(parts) < 3:
        raise SignatureError("the S/MIME document lacks its content or its signature")
    content = parts[1].replace(b"\r\n", b"\n")
    canonical = content.replace(b"\n", b"\r\n")
    if not canonical.startswith(_TEXT_HEADER):
        raise SignatureError("the signed part is not text/plain")
    try:
        der = base64.b64decode(parts[2].replace(b"\r\n", b"\n").split(b"\n\n", 1)[-1])
        signed, digest, signature = _signer_info(der)
    except (ValueError, IndexError) as error:      # bad base64, DER that is not SignedData
        raise SignatureError(f"the signature part is not PKCS#7 signed data ({error})") \
            from error
    if hashlib.sha256(canonical).digest() != digest:
        raise SignatureError("the content does not match its signed digest (edited after "
                             "signing)")
    try:
        signer.public_key().verify(signature, signed, ec.ECDSA(hashes.SHA256()))
    except InvalidSignature as error:
        raise SignatureError("the signature does not verify with the signer's key") from error
    return content[len(b"Content-Type: text/plain\n\n"):]
