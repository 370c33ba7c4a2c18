"""The identities of a deployment: who may connect to its routers, in which role.

Every process that connects to a cluster router holds one identity: an EC key
and a certificate issued by the deployment's CA.  The certificate's common name
(CN) is what the routers' access control matches (``acl``), spelled::

    aatc-<role>.<name>        e.g. aatc-router.router-1, aatc-frontend.fe-1,
                              aatc-backend.a1-a, aatc-planner.planner-1,
                              aatc-operator.operator, aatc-fleet.loadgen,
                              aatc-drone.<uid chunk>

A drone's name is its uid's key chunk (``keys.uid_chunk``), so the CN names
exactly the key chunk its rules allow.  Pure: no I/O.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from aatc.wire import keys

__all__ = [
    "CN_PREFIX",
    "ROLES",
    "Deployment",
    "Identity",
    "IdentityError",
    "cluster_deployment",
]

CN_PREFIX = "aatc"
#: Every role, in the order ``aatc certs`` lists them.
ROLES = ("router", "frontend", "backend", "planner", "operator", "fleet", "drone")
#: A service or operator name: what compose service names and node ids look like.
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,62}$")
#: The longest CN X.509 allows (ub-common-name).
_CN_MAX = 64


class IdentityError(ValueError):
    """A deployment lists a bad or clashing identity; the message names it."""


@dataclass(frozen=True, order=True)
class Identity:
    role: str
    #: The node name (a drone's: its uid's key chunk).
    name: str
    #: A drone's uid as the scenario spells it ("" for other roles).
    uid: str = ""
    #: Host names a router's certificate holds (besides ``localhost`` and 127.0.0.1).
    hosts: tuple[str, ...] = ()
    #: A fleet's uid prefix: it flies only drones whose uid starts with it ("" = any).
    prefix: str = ""

    @property
    def cn(self) -> str:
        return f"{CN_PREFIX}-{self.role}.{self.name}"

    @property
    def stem(self) -> str:
        """The file name stem of its key, certificate and Zenoh config (drones in a subfolder)."""
        return f"drone/{self.name}" if self.role == "drone" else self.name

    @classmethod
    def service(cls, role: str, name: str, hosts: Sequence[str] = ()) -> Identity:
        if role not in ROLES or role == "drone":
            raise IdentityError(f"unknown service role {role!r} (roles: {', '.join(ROLES)})")
        if not _NAME.match(name):
            raise IdentityError(
                f"{role} name {name!r}: 1..63 letters, digits, '_', '.', '-' (first a letter/digit)"
            )
        ident = cls(role, name, hosts=tuple(hosts))
        _check_cn(ident)
        return ident

    @classmethod
    def drone(cls, uid: str) -> Identity:
        try:
            chunk = keys.uid_chunk(uid)
        except ValueError as exc:
            raise IdentityError(f"drone uid {uid!r}: {exc}") from None
        ident = cls("drone", chunk, uid=uid)
        _check_cn(ident)
        return ident

    @classmethod
    def fleet(cls, name: str, prefix: str = "") -> Identity:
        base = cls.service("fleet", name)
        if prefix and keys.uid_chunk(prefix) != prefix:
            raise IdentityError(
                f"fleet {name}: uid prefix {prefix!r} must be key-safe (letters, digits, -_.~)"
            )
        return cls("fleet", base.name, prefix=prefix)


def _check_cn(ident: Identity) -> None:
    if len(ident.cn) > _CN_MAX:
        raise IdentityError(
            f"{ident.role} {ident.uid or ident.name!r}: its certificate name {ident.cn!r} is "
            f"longer than {_CN_MAX} characters"
        )


@dataclass(frozen=True)
class Deployment:
    """Every identity of one cluster, validated: names unique, routers first."""

    identities: tuple[Identity, ...] = field(default_factory=tuple)

    @classmethod
    def build(
        cls,
        routers: Mapping[str, Sequence[str]],
        frontends: Iterable[str] = (),
        backends: Iterable[str] = (),
        planners: Iterable[str] = (),
        operators: Iterable[str] = ("operator",),
        fleets: Mapping[str, str] | None = None,
        drones: Iterable[str] = (),
    ) -> Deployment:
        """``routers``: name -> its host names; ``fleets``: name -> uid prefix ("" = any)."""
        out: list[Identity] = [Identity.service("router", n, h) for n, h in routers.items()]
        out += [Identity.service("frontend", n) for n in frontends]
        out += [Identity.service("backend", n) for n in backends]
        out += [Identity.service("planner", n) for n in planners]
        out += [Identity.service("operator", n) for n in operators]
        out += [Identity.fleet(n, p) for n, p in (fleets or {}).items()]
        seen: dict[str, Identity] = {}
        for ident in out:
            if ident.name in seen:
                raise IdentityError(
                    f"name {ident.name!r} is both a {seen[ident.name].role} and a {ident.role}: "
                    "service, operator and fleet names must be unique"
                )
            seen[ident.name] = ident
        chunks: dict[str, str] = {}
        for uid in drones:
            d = Identity.drone(uid)
            if d.name in chunks:
                if chunks[d.name] == uid:
                    continue  # listed twice (two scenarios): one identity
                raise IdentityError(f"drone uids {chunks[d.name]!r} and {uid!r} share a key chunk")
            chunks[d.name] = uid
            out.append(d)
        return cls(tuple(out))

    def of_role(self, role: str) -> tuple[Identity, ...]:
        return tuple(i for i in self.identities if i.role == role)

    def merged(self, other: Deployment) -> Deployment:
        """This deployment plus the identities of ``other`` it lacks (``aatc certs`` re-run)."""
        have = {(i.role, i.name) for i in self.identities}
        extra = tuple(i for i in other.identities if (i.role, i.name) not in have)
        return Deployment(self.identities + extra)


def cluster_deployment(
    cfg: Any,
    operators: Sequence[str] = ("operator",),
    fleets: dict[str, str] | None = None,
    uids: Sequence[str] = (),
) -> tuple[Any, list[str]]:
    """The identities of cluster config ``cfg`` (an ``aatc.nodes.cluster.ClusterConfig``;
    None: none of its nodes) plus the operators, fleets and drones given; and the
    routers' endpoints for client configs."""
    routers: dict[str, list[str]] = {}
    frontends: list[str] = []
    backends: list[str] = []
    planners: list[str] = []
    connect: list[str] = []
    if cfg is not None:
        for i, endpoint in enumerate(cfg.routers):
            host = endpoint.partition("/")[2].rsplit(":", 1)[0].strip("[]")
            routers[cfg.router_name(i)] = [host] if host else []
        frontends, backends, planners = list(cfg.frontends), cfg.backend_names(), list(cfg.planners)
        connect = list(cfg.routers)
    deployment = Deployment.build(
        routers, frontends, backends, planners, operators, fleets or {}, uids
    )
    return deployment, connect
