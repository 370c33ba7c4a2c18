"""Where a cluster's routers are and how to reach them: the part of a cluster config a
health probe needs, read without the rest.

The containers' healthchecks run ``aatc node probe`` every few seconds in every
container; ``ClusterConfig.load`` builds the assignment table (numpy, geohash) and the
whole config, which costs a probe most of a second of CPU.  ``read_endpoints`` reads
only ``routers`` and ``security`` (the same checks, shared with ``ClusterConfig``), so a
probe costs about a Python start-up and one Zenoh session.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from aatc.config import ConfigError, read_json5
from aatc.security.runtime import ClusterSecurity
from aatc.security.zconfig import tls_endpoint

__all__ = ["names_of", "parse_endpoints", "read_endpoints", "router_name"]


def router_name(index: int) -> str:
    """Router ``index``'s name: its identity, log and process name."""
    return f"router-{index + 1}"


def names_of(
    doc: Mapping[str, Any], key: str, default: tuple[str, ...], where: str
) -> tuple[str, ...]:
    """``doc[key]``: a list of distinct non-empty strings (``default`` when absent)."""
    v = doc.get(key, list(default))
    if not isinstance(v, list) or not all(isinstance(x, str) and x for x in v):
        raise ConfigError(f"{where}: {key} must be a list of non-empty strings")
    if len(set(v)) != len(v):
        raise ConfigError(f"{where}: {key} lists a name twice")
    return tuple(v)


def parse_endpoints(
    doc: Mapping[str, Any], where: str, base_dir: Path | None
) -> tuple[tuple[str, ...], ClusterSecurity | None]:
    """The routers' endpoints (``tls/`` when the cluster is secured) and its security."""
    if "routers" not in doc:
        raise ConfigError(f"{where}: missing routers")
    routers = names_of(doc, "routers", (), where)
    if not routers:
        raise ConfigError(f"{where}: routers must list at least one endpoint")
    security = _security(doc.get("security"), where, base_dir)
    if security is not None:
        try:
            routers = tuple(tls_endpoint(r) for r in routers)
        except ValueError as exc:
            raise ConfigError(f"{where}: routers: {exc}") from None
    else:
        bad = [r for r in routers if r.startswith("tls/")]
        if bad:
            raise ConfigError(
                f"{where}: routers {', '.join(bad)} are tls/ but the config has no "
                "security: {certs: DIR} (aatc certs makes DIR)"
            )
    return routers, security


def read_endpoints(path: str) -> tuple[tuple[str, ...], ClusterSecurity | None]:
    """``parse_endpoints`` of the cluster config file ``path``."""
    doc = read_json5(path)
    if not isinstance(doc, Mapping):
        raise ConfigError(f"{path}: must hold an object")
    return parse_endpoints(doc, str(path), Path(path).resolve().parent)


def _security(value: Any, where: str, base_dir: Path | None) -> ClusterSecurity | None:
    if value is None:
        return None
    if not isinstance(value, Mapping) or set(value) != {"certs"}:
        raise ConfigError(f"{where}: security must be {{certs: DIR}}, got {value!r}")
    certs = value["certs"]
    if not isinstance(certs, str) or not certs:
        raise ConfigError(f"{where}: security.certs must be a directory path, got {certs!r}")
    path = Path(certs)
    if not path.is_absolute():
        path = (base_dir or Path.cwd()) / path
    return ClusterSecurity(path.resolve())
