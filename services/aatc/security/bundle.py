"""Write a deployment's certificate folder (``aatc certs``); read it back at start-up.

Layout of ``DIR`` (``BundlePaths``)::

    ca.pem  ca.key                 the local CA (the key signs new identities only)
    certs/<name>.pem  keys/<name>.key      one per identity (drones: certs/drone/<chunk>.pem)
    acl.json5                      the routers' access_control object
    identities.json                every identity issued so far (re-runs add to it)
    zenoh/<name>.json5             ready Zenoh configs: a router's (TLS listen + ACL),
                                   every other identity's (client, mutual TLS)

Re-running keeps the CA and every existing key and certificate, issues the new
identities, and writes the ACL and the Zenoh configs anew.  A revoked identity
(``revoke``) leaves the ACL and the manifest for good (its CN is remembered in
``identities.json`` under ``revoked``, so a later run does not issue it again).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path, PurePath
from typing import TYPE_CHECKING, Any

from aatc.security.acl import build_acl
from aatc.security.identities import Deployment, Identity, IdentityError
from aatc.security.zconfig import BundlePaths, client_config, embedded, router_config

if TYPE_CHECKING:
    from aatc.security import certs

__all__ = ["BundleError", "BundleReport", "load_acl", "load_manifest", "write_bundle"]


class BundleError(ValueError):
    """A certificate folder is inconsistent; the message names the file."""


@dataclass(frozen=True)
class BundleReport:
    issued: tuple[str, ...]
    kept: tuple[str, ...]
    new_ca: bool
    acl_rules: int
    revoked: tuple[str, ...] = ()


def load_manifest(paths: BundlePaths) -> Deployment:
    return _read_manifest(paths)[0]


def _read_manifest(paths: BundlePaths) -> tuple[Deployment, set[str]]:
    """The identities issued so far, and the CNs revoked."""
    path = Path(paths.manifest)
    if not path.exists():
        return Deployment(), set()
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        idents = []
        for row in doc["identities"]:
            row = dict(row)
            row["hosts"] = tuple(row.get("hosts", ()))
            idents.append(Identity(**row))
        revoked = {str(cn) for cn in doc.get("revoked", [])}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise BundleError(f"{path}: not an identities manifest: {exc}") from None
    return Deployment(tuple(idents)), revoked


def load_acl(paths: BundlePaths) -> dict[str, Any]:
    from aatc.config import ConfigError, load_config_file

    try:
        return load_config_file(paths.acl)
    except ConfigError as exc:
        raise BundleError(f"{exc} (make it with `aatc certs`)") from None


def _authority(paths: BundlePaths) -> tuple[certs.Authority, bool]:
    from aatc.security import certs  # cryptography: only where keys are made or read

    key, cert = Path(paths.ca_key), Path(paths.ca_cert)
    if key.exists() and cert.exists():
        try:
            return certs.load_authority(key, cert), False
        except certs.CertError as exc:
            raise BundleError(str(exc)) from None
    if key.exists() or cert.exists():
        have, lack = (key, cert) if key.exists() else (cert, key)
        raise BundleError(f"{have} exists but {lack} does not: restore it or empty the folder")
    ca = certs.new_authority()
    certs.write_key(key, ca.key)
    certs.write_cert(cert, ca.cert)
    return ca, True


def _check_leaf(ca: certs.Authority, ident: Identity, key_path: Path, cert_path: Path) -> None:
    from aatc.security import certs  # cryptography: only where keys are made or read

    try:
        key, cert = certs.load_key(key_path), certs.load_cert(cert_path)
    except certs.CertError as exc:
        raise BundleError(str(exc)) from None
    if certs.cert_cn(cert) != ident.cn:
        raise BundleError(f"{cert_path}: holds CN {certs.cert_cn(cert)!r}, expected {ident.cn!r}")
    if cert.issuer != ca.cert.subject:
        raise BundleError(f"{cert_path}: not issued by {ca.cert.subject.rfc4514_string()}")
    try:
        cert.verify_directly_issued_by(ca.cert)
    except Exception:  # cryptography raises several kinds
        raise BundleError(f"{cert_path}: its signature is not the CA's in this folder") from None
    if key.public_key().public_numbers() != cert.public_key().public_numbers():  # type: ignore[union-attr]
        raise BundleError(f"{key_path} is not the key of {cert_path}")


def write_bundle(
    out: str | os.PathLike[str],
    deployment: Deployment,
    connect: Sequence[str] = (),
    mount: str | None = None,
    revoke: Sequence[str] = (),
    embed: bool = False,
) -> BundleReport:
    """Issue what ``deployment`` lacks in ``out``; write the ACL and Zenoh configs.

    ``connect``: the routers' endpoints, written into the client configs.
    ``mount``: where ``out`` is seen by the processes using the configs (a container
    mount); default its absolute path here.  ``revoke``: names (a drone's uid, any
    other identity's name) or CNs of issued identities to drop from the ACL for good.
    ``embed``: the Zenoh configs hold the CA, certificate and key inline (base64), so
    they work wherever they are copied (written 0600, like the keys).
    """
    from aatc.security import certs  # cryptography: only where keys are made or read

    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    os.chmod(root, 0o700)
    here = BundlePaths(root)
    there = BundlePaths(PurePath(mount) if mount else root.resolve())
    ca, new_ca = _authority(here)
    try:
        old, revoked = _read_manifest(here)
        full = old.merged(deployment)
    except IdentityError as exc:
        raise BundleError(str(exc)) from None
    newly = []
    for name in revoke:
        hit = [i for i in full.identities if name in (i.cn, i.name, i.uid)]
        if not hit:
            raise BundleError(f"--revoke {name}: no identity of that name in {here.manifest}")
        newly += [i.cn for i in hit]
    revoked |= set(newly)
    for ident in full.identities:
        if ident.cn in revoked:
            Path(here.zenoh(ident)).unlink(missing_ok=True)
    full = Deployment(tuple(i for i in full.identities if i.cn not in revoked))
    issued, kept = [], []
    for ident in full.identities:
        key_path, cert_path = Path(here.key(ident)), Path(here.cert(ident))
        if key_path.exists() and cert_path.exists():
            _check_leaf(ca, ident, key_path, cert_path)
            kept.append(ident.cn)
            continue
        if key_path.exists() or cert_path.exists():
            have = key_path if key_path.exists() else cert_path
            raise BundleError(f"{have} exists without its pair: remove it to issue {ident.cn} anew")
        key, cert = certs.issue(ca, ident)
        certs.write_key(key_path, key)
        certs.write_cert(cert_path, cert)
        issued.append(ident.cn)
    acl = build_acl(full)
    _write_json(Path(here.acl), acl)
    for ident in full.identities:
        if ident.role == "router":
            doc = router_config(here if embed else there, ident, acl)
        else:
            doc = client_config(here if embed else there, ident, connect)
        if embed:
            doc = embedded(doc, lambda p: Path(p).read_bytes())
        _write_json(Path(here.zenoh(ident)), doc, private=embed)
    manifest = {"identities": [asdict(i) for i in full.identities], "revoked": sorted(revoked)}
    _write_json(Path(here.manifest), manifest)
    return BundleReport(tuple(issued), tuple(kept), new_ca, len(acl["rules"]), tuple(newly))


def _write_json(path: Path, doc: Any, private: bool = False) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600 if private else 0o644)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(json.dumps(doc, indent=1) + "\n")
    os.replace(tmp, path)
