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
    aatc/svc/airspace              query     operator -> service: add, change or remove a live zone
    aatc/svc/clock/tick            put       service -> anyone: real-time clock ticks
    aatc/manned/live               put       adsb-feed -> services: live manned positions
    aatc/alive/svc/<node>          liveliness token of a running service node

Cluster mode (``docs/cluster.md``) adds, between its own nodes::

    aatc/assign/table              query     anyone -> routers: the area assignment table
    aatc/area/<area>/env           query     frontend -> both members of the pair
    aatc/area/<area>/register      query     frontend -> both members: plan a drone's route
    aatc/area/<area>/ingest        query     frontend -> both members: a telemetry batch
    aatc/area/<area>/rows          put       frontend -> both members: a batch (real-time clock)
    aatc/area/<area>/tick          query     frontend -> every member (``aatc/area/*/tick``)
    aatc/area/<area>/takeover      query     frontend -> backup: the active is gone, command now
    aatc/area/<area>/snapshot      query     member -> active: the whole state, to catch up
    aatc/area/<area>/cmd           put       active -> frontends: the tick's command batch
    aatc/area/<area>/handover      put       neighbour's active -> both members: route records
    aatc/area/<area>/airspace      query     frontend -> both members: add or remove a live zone
    aatc/alive/area/<area>/<node>/<role>/<term>   liveliness token of an area member
    aatc/alive/fe/<node>           liveliness token of a frontend
    aatc/fe/session                put       frontend -> frontends: a new session (epoch, clock)

A drone's uid may hold any characters (scenario uids are free-form), but a
key chunk may not hold ``/ * $ ? #``: the uid is percent-encoded into its
chunk (``uid_chunk``), and the payload carries the uid itself, which the
service checks against the key.
"""

from __future__ import annotations

from urllib.parse import quote, unquote

__all__ = [
    "AIRSPACE",
    "ALIVE_FE_ALL",
    "ALIVE_SVC_ALL",
    "AREA_CMD_ALL",
    "AREA_TICK_ALL",
    "ASSIGN_TABLE",
    "CLOCK_TICK",
    "DRONE_COMMAND_ALL",
    "DRONE_REGISTER_ALL",
    "DRONE_TELEMETRY_ALL",
    "ENV",
    "LOCKSTEP_INGEST",
    "LOCKSTEP_TICK",
    "MANNED_LIVE",
    "PREFIX",
    "STATUS",
    "alive_area",
    "alive_area_all",
    "alive_fe",
    "alive_svc",
    "area_key",
    "drone_command",
    "drone_register",
    "drone_telemetry",
    "parse_alive_area",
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
#: Live geofences: an operator adds, changes or removes a no-fly zone at run time.
AIRSPACE = f"{_SVC}/airspace"
CLOCK_TICK = f"{_SVC}/clock/tick"
#: Live manned traffic (``aatc adsb-feed``, message in ``aatc.wire.live_manned``).
MANNED_LIVE = f"{PREFIX}/manned/live"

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


# --- cluster mode ----------------------------------------------------------------

ASSIGN_TABLE = f"{PREFIX}/assign/table"
_AREA = f"{PREFIX}/area"
#: What an area pair serves or receives: ``area_key(area, kind)``.
AREA_KINDS = (
    "env", "register", "ingest", "rows", "tick", "takeover", "snapshot", "cmd", "handover",
    "airspace",
)  # fmt: skip
AREA_TICK_ALL = f"{_AREA}/*/tick"
AREA_ENV_ALL = f"{_AREA}/*/env"
AREA_CMD_ALL = f"{_AREA}/*/cmd"
ALIVE_FE_ALL = f"{PREFIX}/alive/fe/*"
#: Frontend -> frontends: a new cluster session (its epoch and clock).
FE_SESSION = f"{PREFIX}/fe/session"
#: Roles of the two members of an area pair.
ROLES = ("active", "backup")


def area_key(area: str, kind: str) -> str:
    if kind not in AREA_KINDS:
        raise ValueError(f"unknown area key kind {kind!r}")
    return f"{_AREA}/{uid_chunk(area)}/{kind}"


def area_from_key(key: str) -> str | None:
    parts = str(key).split("/")
    if len(parts) != 4 or parts[0] != PREFIX or parts[1] != "area":
        return None
    return unquote(parts[2])


def alive_area(area: str, node: str, role: str, term: int) -> str:
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    return f"{PREFIX}/alive/area/{uid_chunk(area)}/{uid_chunk(node)}/{role}/{int(term)}"


def alive_area_all(area: str | None = None) -> str:
    return f"{PREFIX}/alive/area/{uid_chunk(area) if area else '*'}/**"


def parse_alive_area(key: str) -> tuple[str, str, str, int] | None:
    """(area, node, role, term) of a member's liveliness key, or None."""
    parts = str(key).split("/")
    if len(parts) != 7 or parts[:3] != [PREFIX, "alive", "area"] or parts[5] not in ROLES:
        return None
    try:
        return unquote(parts[3]), unquote(parts[4]), parts[5], int(parts[6])
    except ValueError:
        return None


def alive_fe(node: str) -> str:
    return f"{PREFIX}/alive/fe/{uid_chunk(node)}"


def parse_alive_fe(key: str) -> str | None:
    parts = str(key).split("/")
    if len(parts) != 4 or parts[:3] != [PREFIX, "alive", "fe"]:
        return None
    return unquote(parts[3])


# --- Global planner replicas (``docs/protocol.md``, "Global planner replicas") ----------
#
#     aatc/planner/route             query     anyone -> one planner replica: a route
#     aatc/planner/node/<node>/route query     anyone -> that replica: a route
#     aatc/planner/airspace          query     frontend -> every replica: a live zone
#     aatc/alive/planner/<node>      liveliness token of a planner replica
#
# Every replica declares the route queryable ``complete``: Zenoh's default query target
# (BEST_MATCHING) then sends a query to one complete queryable, so exactly one live replica
# answers, and another once that one is gone.  Each also answers on its own key, so that a
# service asking for a drone's long route can retry on *another* replica when one is slow
# (``aatc.nodes.routes``).

__all__ += [
    "ALIVE_PLANNER_ALL",
    "PLANNER_AIRSPACE",
    "PLANNER_NODE_ROUTE_ALL",
    "PLANNER_ROUTE",
    "alive_planner",
    "parse_alive_planner",
    "planner_route_of",
]

PLANNER_ROUTE = f"{PREFIX}/planner/route"
PLANNER_NODE_ROUTE_ALL = f"{PREFIX}/planner/node/*/route"
#: A live zone for every replica (``aatc.nodes.planner``): queried with target ALL.
PLANNER_AIRSPACE = f"{PREFIX}/planner/airspace"
ALIVE_PLANNER_ALL = f"{PREFIX}/alive/planner/*"


def planner_route_of(node: str) -> str:
    """The route queryable of replica ``node`` alone."""
    return f"{PREFIX}/planner/node/{uid_chunk(node)}/route"


def parse_alive_planner(key: str) -> str | None:
    """The replica's name in its liveliness key, or None."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[:3] != [PREFIX, "alive", "planner"] or not parts[3]:
        return None
    return unquote(parts[3])


def alive_planner(node: str) -> str:
    return f"{PREFIX}/alive/planner/{uid_chunk(node)}"
