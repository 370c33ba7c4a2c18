"""A secured cluster's nodes at start-up: which identity, which Zenoh config layer.

A cluster config with ``security: {certs: DIR}`` (``aatc.nodes.cluster``) names
the folder ``aatc certs`` wrote.  Each node finds its identity there by role and
name and gets the ``extra`` layer of ``aatc.config.zenoh_config``: TLS
with its own certificate (and, for a router, the ACL).  Paths are resolved from
where the folder is now, so a folder mounted elsewhere in a container works.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aatc.config import ConfigError
from aatc.security.bundle import BundleError, load_acl, load_manifest
from aatc.security.identities import Deployment, Identity
from aatc.security.zconfig import BundlePaths, client_config, router_config

__all__ = ["ClusterSecurity", "SecurityError"]


class SecurityError(ConfigError):
    """A secured node cannot find its identity; the message says which and where."""


@dataclass(frozen=True)
class ClusterSecurity:
    #: The certificate folder (absolute).
    certs: Path

    @property
    def paths(self) -> BundlePaths:
        return BundlePaths(self.certs)

    def deployment(self) -> Deployment:
        try:
            return load_manifest(self.paths)
        except BundleError as exc:
            raise SecurityError(str(exc)) from None

    def identity(self, role: str, name: str) -> Identity:
        """The identity of node ``name`` in ``role``, with its key and certificate present."""
        dep = self.deployment()
        if not dep.identities:
            raise SecurityError(
                f"{self.certs}: no certificates (make them: aatc certs --out {self.certs} "
                "--cluster CONFIG)"
            )
        for ident in dep.of_role(role):
            if ident.name == name:
                for p in (self.paths.key(ident), self.paths.cert(ident), self.paths.ca_cert):
                    if not Path(p).exists():
                        raise SecurityError(f"{p}: missing (re-run aatc certs)")
                return ident
        have = ", ".join(i.name for i in dep.of_role(role)) or "none"
        raise SecurityError(
            f"{self.certs}: no {role} identity named {name!r} ({role}s: {have}); "
            "add it with aatc certs"
        )

    def operator(self) -> Identity:
        ops = self.deployment().of_role("operator")
        if not ops:
            raise SecurityError(f"{self.certs}: no operator identity (aatc certs --operator NAME)")
        return self.identity("operator", ops[0].name)

    def client_extra(self, role: str, name: str) -> dict[str, Any]:
        return client_config(self.paths, self.identity(role, name))

    def operator_extra(self) -> dict[str, Any]:
        return client_config(self.paths, self.operator())

    def router_extra(self, name: str) -> dict[str, Any]:
        ident = self.identity("router", name)
        try:
            acl = load_acl(self.paths)
        except BundleError as exc:
            raise SecurityError(str(exc)) from None
        return router_config(self.paths, ident, acl)

    def zenoh_file(self, role: str, name: str) -> Path:
        """The ready json5 config of a client node (for commands that take ``--config``)."""
        return Path(self.paths.zenoh(self.identity(role, name)))
