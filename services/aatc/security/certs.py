"""The deployment's local certificate authority and every identity's certificate.

EC P-256 keys; the CA is a self-signed certificate that may only sign leaves
(path length 0).  A leaf holds CN = the identity's common name (what the routers'
ACL matches), a SAN (a router's: its host names, ``localhost`` and 127.0.0.1,
so a client verifies the router's name whether it connects by container name or
from the host; every other leaf: its CN as a DNS-like name), and both the
serverAuth and clientAuth extended key usages (a router both listens and
connects to the other routers with one certificate).

Private keys are written PKCS#8 PEM, mode 0600, and never overwritten.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from aatc.security.identities import Identity

__all__ = [
    "CA_DAYS",
    "LEAF_DAYS",
    "Authority",
    "CertError",
    "cert_cn",
    "issue",
    "load_cert",
    "new_authority",
    "write_cert",
    "write_key",
]

CA_DAYS = 3650
LEAF_DAYS = 825
#: Host names every router certificate holds besides its own.
LOCAL_HOSTS = ("localhost",)
LOCAL_IPS = ("127.0.0.1",)


class CertError(ValueError):
    """A key or certificate file is unreadable or does not match; the message names it."""


@dataclass(frozen=True)
class Authority:
    key: ec.EllipticCurvePrivateKey
    cert: x509.Certificate


def _name(cn: str) -> x509.Name:
    return x509.Name(
        [x509.NameAttribute(NameOID.ORGANIZATION_NAME, "AATC"),
         x509.NameAttribute(NameOID.COMMON_NAME, cn)]
    )  # fmt: skip


#: A router both listens and connects (to the other routers) with one certificate.
_BOTH_ENDS = [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]


def _key_usage(sign_certs: bool) -> x509.KeyUsage:
    """The CA signs certificates only; a leaf signs its TLS handshakes (ECDHE + ECDSA)."""
    return x509.KeyUsage(
        digital_signature=not sign_certs,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=not sign_certs,
        key_cert_sign=sign_certs,
        crl_sign=sign_certs,
        encipher_only=False,
        decipher_only=False,
    )


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def new_authority(cn: str = "AATC local CA", days: int = CA_DAYS) -> Authority:
    key = ec.generate_private_key(ec.SECP256R1())
    now = _now()
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(cn))
        .issuer_name(_name(cn))
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            _key_usage(sign_certs=True),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return Authority(key, cert)


def _san(ident: Identity) -> x509.SubjectAlternativeName:
    if ident.role == "router":
        dns = list(dict.fromkeys([ident.name, *ident.hosts, *LOCAL_HOSTS]))
        names: list[x509.GeneralName] = [x509.DNSName(h) for h in dns if not _is_ip(h)]
        ips = dict.fromkeys([*(h for h in ident.hosts if _is_ip(h)), *LOCAL_IPS])
        names += [x509.IPAddress(ipaddress.ip_address(ip)) for ip in ips]
        return x509.SubjectAlternativeName(names)
    # Not a host: the SAN only repeats the CN (a drone chunk may hold %: not a DNS label).
    return x509.SubjectAlternativeName([x509.UniformResourceIdentifier(f"urn:{ident.cn}")])


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def issue(
    ca: Authority, ident: Identity, days: int = LEAF_DAYS
) -> tuple[ec.EllipticCurvePrivateKey, x509.Certificate]:
    """A new key and its certificate for ``ident``, signed by ``ca``."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = _now()
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(ident.cn))
        .issuer_name(ca.cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            _key_usage(sign_certs=False),
            critical=True,
        )
        .add_extension(x509.ExtendedKeyUsage(_BOTH_ENDS), critical=False)
        .add_extension(_san(ident), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca.key.public_key()), critical=False
        )
        .sign(ca.key, hashes.SHA256())
    )
    return key, cert


def cert_cn(cert: x509.Certificate) -> str:
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    return str(attrs[0].value) if attrs else ""


def cert_dns_names(cert: x509.Certificate) -> list[str]:
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return []
    return [str(n) for n in san.get_values_for_type(x509.DNSName)] + [
        str(ip) for ip in san.get_values_for_type(x509.IPAddress)
    ]


# --- files -------------------------------------------------------------------------------


def write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    """Write ``key`` to ``path`` (PKCS#8 PEM) readable by its owner only; never overwrite."""
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    data = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    # O_EXCL: a key that exists is kept (an idempotent re-run must not rotate it by accident).
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


def write_cert(path: Path, cert: x509.Certificate) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    os.replace(tmp, path)


def load_key(path: Path) -> ec.EllipticCurvePrivateKey:
    try:
        key = serialization.load_pem_private_key(path.read_bytes(), password=None)
    except OSError as exc:
        raise CertError(f"{path}: cannot read: {exc.strerror}") from None
    except (ValueError, TypeError) as exc:
        raise CertError(f"{path}: not an unencrypted PEM private key: {exc}") from None
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise CertError(f"{path}: not an EC private key")
    return key


def load_cert(path: Path) -> x509.Certificate:
    try:
        return x509.load_pem_x509_certificate(path.read_bytes())
    except OSError as exc:
        raise CertError(f"{path}: cannot read: {exc.strerror}") from None
    except ValueError as exc:
        raise CertError(f"{path}: not a PEM certificate: {exc}") from None


def load_authority(key_path: Path, cert_path: Path) -> Authority:
    key, cert = load_key(key_path), load_cert(cert_path)
    if key.public_key().public_numbers() != cert.public_key().public_numbers():  # type: ignore[union-attr]
        raise CertError(f"{key_path} is not the key of {cert_path}")
    return Authority(key, cert)
