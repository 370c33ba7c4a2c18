"""Every Zenoh key expression of the AATC protocol, and nowhere else spelled.

Nodes, the client library and tests build keys only through this module
(``docs/protocol.md`` documents each one).  Layout::

    aatc/drone/<uid>/register      query     drone -> service: registration
    aatc/t/<uid>/<c1>/.../<c6>     put       drone -> service: telemetry, keyed by the
                                             geohash cell of its position (one chunk a
                                             character, ``TELEMETRY_CELL_PRECISION``)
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
    aatc/area/<area>/halo          put       neighbour's active -> both members: the rows of
                                             its drones within this area's halo (real time)
    aatc/area/<area>/tick          query     frontend -> every member (``aatc/area/*/tick``)
    aatc/area/<area>/takeover      query     frontend -> backup: the active is gone, command now
    aatc/area/<area>/snapshot      query     member -> active: the whole state, to catch up
    aatc/area/<area>/cmd           put       active -> frontends: the tick's command batch
    aatc/area/<area>/handover      put       neighbour's active -> both members: route records
    aatc/area/<area>/airspace      query     frontend -> both members: add or remove a live zone
    aatc/area/<area>/load          put       active -> frontends: its load, once a second (real
                                             time; a loaded area's new drones are refused)
    aatc/alive/area/<area>/<node>/<role>/<term>   liveliness token of an area member
    aatc/alive/fe/<node>           liveliness token of a frontend
    aatc/fe/session                put       frontend -> frontends: a new session (epoch, clock)

Telemetry carries its position's cell in its key so that Zenoh, not a Python
process, routes each report to the nodes that serve that airspace: an area
member subscribes to its own cells (``telemetry_in_cell``) and gets exactly
the reports of the drones inside them.  The uid comes first so that a drone's
access rule (``aatc/t/<uid>/**``) is one prefix.  Receivers check the report's
position against the key's cell (``cell_of_key``), so a drone cannot have its
report delivered to another area by lying in its key.

A drone's uid may hold any characters (scenario uids are free-form), but a
key chunk may not hold ``/ * $ ? #``: the uid is percent-encoded into its
chunk (``uid_chunk``), and the payload carries the uid itself, which the
service checks against the key.
"""

from __future__ import annotations

import re
from urllib.parse import quote, unquote

__all__ = [
    "AIRSPACE",
    "ALIVE_FE_ALL",
    "ALIVE_SVC_ALL",
    "AREA_CMD_ALL",
    "AREA_LOAD_ALL",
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
    "TELEMETRY_CELL_PRECISION",
    "alive_area",
    "alive_area_all",
    "alive_fe",
    "alive_svc",
    "area_key",
    "drone_command",
    "drone_register",
    "drone_telemetry",
    "drone_telemetry_at",
    "drone_telemetry_of",
    "parse_alive_area",
    "parse_telemetry_key",
    "telemetry_in_cell",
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
_TELEMETRY = f"{PREFIX}/t"
DRONE_TELEMETRY_ALL = f"{_TELEMETRY}/**"
#: Characters of the geohash cell a telemetry key carries: cells of about 1.2 km x 0.6 km,
#: fine enough to route by for any assignment table of precision <= 6.
TELEMETRY_CELL_PRECISION = 6
DRONE_COMMAND_ALL = f"{_DRONE}/*/command"
ALIVE_SVC_ALL = f"{PREFIX}/alive/svc/*"

#: The geohash alphabet (``aatc.geo.geohash.ALPHABET``, spelled here so keys needs no numpy).
_GEOHASH = frozenset("0123456789bcdefghjkmnpqrstuvwxyz")

#: A telemetry key: the uid's chunk, then one chunk per character of the cell.
_TELEMETRY_KEY = re.compile(
    rf"{PREFIX}/t/([^/]+)((?:/[0-9bcdefghjkmnpqrstuvwxyz]){{{TELEMETRY_CELL_PRECISION}}})"
)

#: Characters a uid keeps as they are in its key chunk; all others are %XX.
_SAFE = "-_.~"


def uid_chunk(uid: str) -> str:
    """The key chunk of ``uid``: percent-encoded UTF-8, never empty."""
    if not uid:
        raise ValueError("a uid must not be empty")
    return quote(uid, safe=_SAFE)


def drone_register(uid: str) -> str:
    return f"{_DRONE}/{uid_chunk(uid)}/register"


def drone_telemetry(uid: str, cell: str) -> str:
    """The telemetry key of ``uid`` at the geohash ``cell`` (``TELEMETRY_CELL_PRECISION``
    characters: ``aatc.geo.geohash.encode`` of the report's lng/lat)."""
    if len(cell) != TELEMETRY_CELL_PRECISION or not all(c in _GEOHASH for c in cell):
        raise ValueError(
            f"telemetry cell must be a geohash of {TELEMETRY_CELL_PRECISION} characters, "
            f"got {cell!r}"
        )
    return f"{_TELEMETRY}/{uid_chunk(uid)}/{'/'.join(cell)}"


def drone_telemetry_at(uid: str, lng: float, lat: float) -> str:
    """The telemetry key of ``uid`` reporting from (``lng``, ``lat``)."""
    from aatc.geo.geohash import encode  # keys stays importable without numpy's cost

    return drone_telemetry(uid, str(encode([lng], [lat], TELEMETRY_CELL_PRECISION)[0]))


def drone_telemetry_of(uid_expr: str) -> str:
    """Every telemetry key of ``uid_expr`` (a uid chunk, or a chunk pattern such as
    ``mp-$*``), wherever the drone is: what a drone's access rule allows."""
    return f"{_TELEMETRY}/{uid_expr}/**"


def telemetry_in_cell(cell: str) -> str:
    """Every drone's telemetry from inside the geohash ``cell`` (a prefix of at most
    ``TELEMETRY_CELL_PRECISION`` characters): what an area member subscribes to."""
    if not 1 <= len(cell) <= TELEMETRY_CELL_PRECISION or not all(c in _GEOHASH for c in cell):
        raise ValueError(f"not a geohash cell of 1..{TELEMETRY_CELL_PRECISION} chars: {cell!r}")
    rest = TELEMETRY_CELL_PRECISION - len(cell)
    return "/".join([_TELEMETRY, "*", *cell, *(["*"] * rest)])


def parse_telemetry_key(key: str) -> tuple[str, str] | None:
    """(uid, cell) of a telemetry key, or None if it is not one."""
    m = _TELEMETRY_KEY.fullmatch(str(key))
    if m is None:
        return None
    chunk = m.group(1)
    if "%" in chunk:  # the common uid needs no decoding: a node parses every report's key
        try:
            chunk = unquote(chunk, errors="strict")
        except UnicodeDecodeError:
            return None
    return chunk, m.group(2)[1::2]


def drone_command(uid: str) -> str:
    return f"{_DRONE}/{uid_chunk(uid)}/command"


def alive_svc(node: str) -> str:
    return f"{PREFIX}/alive/svc/{uid_chunk(node)}"


def uid_from_key(key: str) -> str | None:
    """The uid in a drone key (``aatc/drone/<chunk>/...`` or a telemetry key), or None
    if it is not one."""
    parts = str(key).split("/")
    if len(parts) > 1 and parts[1] == "t":
        parsed = parse_telemetry_key(key)
        return parsed[0] if parsed is not None else None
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
    "env", "register", "ingest", "halo", "tick", "takeover", "snapshot", "cmd", "handover",
    "airspace", "load",
)  # fmt: skip
AREA_TICK_ALL = f"{_AREA}/*/tick"
AREA_ENV_ALL = f"{_AREA}/*/env"
AREA_CMD_ALL = f"{_AREA}/*/cmd"
AREA_LOAD_ALL = f"{_AREA}/*/load"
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
