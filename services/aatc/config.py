"""Zenoh configuration of AATC processes: json5 files, ``ZENOH_CONFIG``, flags.

Layers, each overriding the one before:

1. AATC's defaults: multicast scouting **off** (peers are found only through
   the endpoints given), and for clients ``connect/exit_on_failure`` so that a
   wrong endpoint is a clear error instead of a silent wait;
2. a json5 file in Zenoh's own config format: ``--config FILE``, else the
   file named by the ``ZENOH_CONFIG`` environment variable, if any;
3. the command-line flags: the mode, ``--listen`` and ``--connect`` endpoints.

The layers are merged as plain maps (the file is read with ``json5``) and the
result handed to ``zenoh.Config.from_json5``, so every Zenoh option a file
sets (TLS, access control, lease times...) is honoured.
"""

from __future__ import annotations

import json
import os
import re
import socket
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import json5
import zenoh

__all__ = [
    "ConfigError",
    "endpoint_parts",
    "free_port",
    "is_secured",
    "load_config_file",
    "merge_maps",
    "merged_layers",
    "on_protocol",
    "zenoh_config",
    "zenoh_reason",
]  # fmt: skip

#: The mode-independent defaults (layer 1).
DEFAULTS: dict[str, Any] = {"scouting": {"multicast": {"enabled": False}}}


class ConfigError(ValueError):
    """A configuration file or flag is wrong; the message says which and why."""


#: Zenoh's errors end with the Rust source location they were raised at, which means
#: nothing to an operator reading a container's one-line exit reason.
_RUST_LOCATION = re.compile(r"\s+at\s+\S+\.rs:\d+\.?")


def zenoh_reason(exc: BaseException) -> str:
    """The text of a Zenoh error without its Rust source locations."""
    return _RUST_LOCATION.sub("", str(exc)).strip()


def read_json(path: str | os.PathLike[str], what: str = "") -> Any:
    """The document in a JSON file (a large one: json5's parser is slow for megabytes);
    a ``ConfigError`` names the file (and ``what`` it is)."""
    return _read_doc(path, what, json.load, "not valid JSON")


def read_json5(path: str | os.PathLike[str], what: str = "") -> Any:
    """The document in a json5 file; a ``ConfigError`` names the file (and ``what`` it is)."""
    return _read_doc(path, what, json5.load, "invalid json5")


def _read_doc(path: str | os.PathLike[str], what: str, load: Callable[[Any], Any], bad: str) -> Any:
    try:
        with open(path, encoding="utf-8") as fh:
            return load(fh)
    except OSError as exc:
        raise ConfigError(
            f"{path}: cannot read{f' {what}' if what else ''}: {exc.strerror}"
        ) from None
    except ValueError as exc:
        raise ConfigError(f"{path}: {bad}: {exc}") from None


def load_config_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    data = read_json5(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a Zenoh config file must hold an object")
    return data


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


def merge_maps(*layers: Mapping[str, Any] | None) -> dict[str, Any]:
    """The layers merged as maps, each overriding the ones before (for ``extra``)."""
    out: dict[str, Any] = {}
    for layer in layers:
        if layer:
            out = _merge(out, layer)
    return out


def is_secured(config: Mapping[str, Any]) -> bool:
    """Whether a merged config authenticates its links and enforces access control."""
    acl = config.get("access_control")
    tls = (config.get("transport") or {}).get("link", {}).get("tls", {}) or {}
    return bool(isinstance(acl, Mapping) and acl.get("enabled") and tls.get("enable_mtls"))


def zenoh_config(
    mode: str,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | None = None,
    extra: Mapping[str, Any] | None = None,
) -> zenoh.Config:
    """The merged configuration (see the module docstring).

    ``extra`` is merged last, e.g. a short lease for a watched cluster member.
    """
    return _to_zenoh(merged_layers(mode, listen, connect, config_file, extra))


def merged_layers(
    mode: str,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The merged map ``zenoh_config`` hands to Zenoh (to inspect it, e.g. ``is_secured``)."""
    if mode not in ("router", "peer", "client"):
        raise ConfigError(f"mode must be router, peer or client, got {mode!r}")
    layers: dict[str, Any] = _merge({}, DEFAULTS)
    if mode == "client":
        layers = _merge(layers, {"connect": {"exit_on_failure": True}})
    path = config_file or os.environ.get("ZENOH_CONFIG") or None
    if path:
        layers = _merge(layers, load_config_file(path))
    flags: dict[str, Any] = {"mode": mode}
    if listen:
        flags["listen"] = {"endpoints": list(listen)}
    if connect:
        flags["connect"] = {"endpoints": list(connect)}
    layers = _merge(layers, flags)
    if extra:
        layers = _merge(layers, extra)
    return layers


def _to_zenoh(layers: Mapping[str, Any]) -> zenoh.Config:
    try:
        return zenoh.Config.from_json5(json.dumps(layers))
    except Exception as exc:  # zenoh reports config errors as a generic ZError
        raise ConfigError(f"invalid Zenoh configuration: {zenoh_reason(exc)}") from None


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (for tests and dev nodes)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def endpoint_parts(endpoint: str) -> tuple[str, str]:
    """``"tcp/host:port"`` -> ``("tcp", "host:port")``; ValueError if it is not PROTO/ADDRESS."""
    proto, sep, rest = endpoint.partition("/")
    if not sep or not proto or not rest:
        raise ValueError(f"endpoint {endpoint!r}: expected PROTO/HOST:PORT")
    return proto, rest


def on_protocol(endpoint: str, proto: str, only_from: Sequence[str] = ("tcp", "tls")) -> str:
    """``endpoint``'s address on ``proto`` (``tcp/h:p`` on ``tls`` is ``tls/h:p``, and the
    other way round); an endpoint whose protocol is not in ``only_from`` is a ValueError.
    The one place where the cluster's TLS and plain endpoints are rewritten."""
    have, address = endpoint_parts(endpoint)
    if have == proto:
        return endpoint
    if have not in only_from:
        raise ValueError(f"endpoint {endpoint!r}: expected one of {', '.join(only_from)}")
    return f"{proto}/{address}"
