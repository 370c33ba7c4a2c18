"""Zenoh configuration of a secured node: TLS with mutual certificates, the ACL.

Pure builders of the maps ``aatc.config.zenoh_config`` merges (its
``extra`` layer) or ``aatc certs`` writes as json5 files.  ``BundlePaths`` says
where a certificate folder keeps each file; the paths are resolved by the
caller (the folder may be mounted elsewhere in a container).
"""

from __future__ import annotations

import base64
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import PurePath
from typing import Any

from aatc.config import endpoint_parts, on_protocol
from aatc.security.identities import Identity

__all__ = ["BundlePaths", "client_config", "embedded", "router_config", "tls_endpoint"]

TLS = "tls/"


@dataclass(frozen=True)
class BundlePaths:
    """The layout of a certificate folder (``aatc certs --out DIR``)."""

    root: PurePath

    @property
    def ca_cert(self) -> PurePath:
        return self.root / "ca.pem"

    @property
    def ca_key(self) -> PurePath:
        return self.root / "ca.key"

    @property
    def acl(self) -> PurePath:
        return self.root / "acl.json5"

    @property
    def manifest(self) -> PurePath:
        return self.root / "identities.json"

    def cert(self, ident: Identity) -> PurePath:
        return self.root / "certs" / f"{ident.stem}.pem"

    def key(self, ident: Identity) -> PurePath:
        return self.root / "keys" / f"{ident.stem}.key"

    def zenoh(self, ident: Identity) -> PurePath:
        return self.root / "zenoh" / f"{ident.stem}.json5"


def _tls(paths: BundlePaths, ident: Identity, listen: bool) -> dict[str, Any]:
    tls: dict[str, Any] = {
        "root_ca_certificate": str(paths.ca_cert),
        "connect_private_key": str(paths.key(ident)),
        "connect_certificate": str(paths.cert(ident)),
        "enable_mtls": True,
        # A link is closed when the peer's certificate expires: no stale identity lingers.
        "close_link_on_expiration": True,
    }
    if listen:
        tls["listen_private_key"] = str(paths.key(ident))
        tls["listen_certificate"] = str(paths.cert(ident))
    return {"transport": {"link": {"tls": tls}}}


def client_config(
    paths: BundlePaths, ident: Identity, connect: Sequence[str] = ()
) -> dict[str, Any]:
    """A client's config: its own certificate, the CA, mutual TLS (and the routers, if known)."""
    out = _tls(paths, ident, listen=False)
    if connect:
        out["connect"] = {"endpoints": [tls_endpoint(e) for e in connect]}
    return out


def router_config(
    paths: BundlePaths,
    ident: Identity,
    acl: Mapping[str, Any],
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
) -> dict[str, Any]:
    """A router's config: TLS listen and connect with its certificate, and the ACL."""
    if ident.role != "router":
        raise ValueError(f"{ident.cn}: a router config needs a router identity")
    out = _tls(paths, ident, listen=True)
    out["access_control"] = dict(acl)
    if listen:
        out["listen"] = {"endpoints": [tls_endpoint(e) for e in listen]}
    if connect:
        out["connect"] = {"endpoints": [tls_endpoint(e) for e in connect]}
    return out


#: The TLS options that name a file, each with its inline (base64 of the PEM) twin.
_FILE_OPTIONS = (
    "root_ca_certificate", "listen_private_key", "listen_certificate",
    "connect_private_key", "connect_certificate",
)  # fmt: skip


def embedded(doc: Mapping[str, Any], read: Callable[[str], bytes]) -> dict[str, Any]:
    """``doc`` with every TLS file inlined (``<option>_base64``): a config that works
    wherever it is copied, holding its private key (keep it 0600)."""
    out = dict(doc)
    link = dict(out.get("transport", {}).get("link", {}))
    tls = dict(link.get("tls", {}))
    for option in _FILE_OPTIONS:
        path = tls.pop(option, None)
        if path is not None:
            tls[f"{option}_base64"] = base64.b64encode(read(str(path))).decode("ascii")
    link["tls"] = tls
    out["transport"] = {**out.get("transport", {}), "link": link}
    return out


def tls_endpoint(endpoint: str) -> str:
    """``endpoint`` on TLS: ``tcp/host:port`` becomes ``tls/host:port``; ``tls/`` stays."""
    proto, _ = endpoint_parts(endpoint)
    if proto not in ("tcp", "tls"):
        raise ValueError(f"endpoint {endpoint!r}: a secured cluster uses tls/ (or tcp/, made tls/)")
    return on_protocol(endpoint, "tls")
