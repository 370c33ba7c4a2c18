"""Every Zenoh key expression of the AATC protocol, and nowhere else spelled.

Nodes, the client library and tests build keys only through this module
(``docs/protocol.md`` documents each one).  Layout::

    aatc/drone/<uid>/register      query     drone -> service: registration
    aatc/drone/<uid>/telemetry     put       drone -> service: telemetry
    aatc/drone/<uid>/command       put       service -> drone: command
    aatc/svc/env                   query     operator/bench -> service: load the environment
    aatc/svc/lockstep/ingest       query     bench -> service: take this tick's telemetry
    aatc/svc/lockstep/tick         query     bench -> service: run one tick
    aatc/svc/status                query     anyone -> service: status and counters
    aatc/svc/clock/tick            put       service -> anyone: real-time clock ticks
    aatc/alive/svc/<node>          liveliness token of a running service node

A drone's uid may hold any characters (scenario uids are free-form), but a
key chunk may not hold ``/ * $ ? #``: the uid is percent-encoded into its
chunk (``uid_chunk``), and the payload carries the uid itself, which the
service checks against the key.
"""

from __future__ import annotations

from urllib.parse import quote, unquote

__all__ = [
    "ALIVE_SVC_ALL",
    "CLOCK_TICK",
    "DRONE_COMMAND_ALL",
    "DRONE_REGISTER_ALL",
    "DRONE_TELEMETRY_ALL",
    "ENV",
    "LOCKSTEP_INGEST",
    "LOCKSTEP_TICK",
    "PREFIX",
    "STATUS",
    "alive_svc",
    "drone_command",
    "drone_register",
    "drone_telemetry",
    "uid_chunk",
    "uid_from_key",
]

PREFIX = "aatc"

_DRONE = f"{PREFIX}/drone"
_SVC = f"{PREFIX}/svc"

ENV = f"{_SVC}/env"
LOCKSTEP_INGEST = f"{_SVC}/lockstep/ingest"
LOCKSTEP_TICK = f"{_SVC}/lockstep/tick"
STATUS = f"{_SVC}/status"
CLOCK_TICK = f"{_SVC}/clock/tick"

DRONE_REGISTER_ALL = f"{_DRONE}/*/register"
DRONE_TELEMETRY_ALL = f"{_DRONE}/*/telemetry"
DRONE_COMMAND_ALL = f"{_DRONE}/*/command"
ALIVE_SVC_ALL = f"{PREFIX}/alive/svc/*"

#: Characters a uid keeps as they are in its key chunk; all others are %XX.
_SAFE = "-_.~"


def uid_chunk(uid: str) -> str:
    """The key chunk of ``uid``: percent-encoded UTF-8, never empty."""
    if not uid:
        raise ValueError("a uid must not be empty")
    return quote(uid, safe=_SAFE)


def drone_register(uid: str) -> str:
    return f"{_DRONE}/{uid_chunk(uid)}/register"


def drone_telemetry(uid: str) -> str:
    return f"{_DRONE}/{uid_chunk(uid)}/telemetry"


def drone_command(uid: str) -> str:
    return f"{_DRONE}/{uid_chunk(uid)}/command"


def alive_svc(node: str) -> str:
    return f"{PREFIX}/alive/svc/{uid_chunk(node)}"


def uid_from_key(key: str) -> str | None:
    """The uid in a drone key (``aatc/drone/<chunk>/...``), or None if it is not one."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[0] != PREFIX or parts[1] != "drone" or not parts[2]:
        return None
    try:
        return unquote(parts[2], errors="strict")
    except UnicodeDecodeError:
        return None
