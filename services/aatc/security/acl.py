"""The routers' access control: a deployment's Zenoh ``access_control`` object.

Pure (no I/O).  ``default_permission`` is deny, so a message passes a router
only if a rule allows it for the certificate common name (``identities``) of the
link it arrives on (``ingress``) or leaves on (``egress``).  A rule allows a
message when one of its key expressions *includes* the message's key (Zenoh's
``nodes_including``): a subscriber on ``aatc/t/**`` needs a rule on
that expression or a wider one.

What each role may do, derived from who puts, queries and serves what in
``aatc.wire.keys`` (the table in ``docs/security.md``):

* a drone: put its own telemetry, query its own registration (and get the
  reply), subscribe to its own commands (and get them); nothing else;
* a fleet: the same for every drone whose uid starts with its prefix;
* an operator (bench, ``aatc run --connect``, cluster tools): load the
  environment, add, change or remove live no-fly zones (``aatc airspace``), drive the
  lock-step clock, read status, the assignment table,
  routes and liveliness, fly drones as a fleet of any uid, publish the live manned
  traffic (``aatc adsb-feed``); it may not publish commands nor anything between the
  cluster's own nodes;
* frontend, backend, planner: their part of the protocol;
* routers: everything, between routers.

Per-drone rules are five rules and one subject per drone; ``docs/security.md``
gives the measured load and routing cost for 10,000 drones.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from aatc.security.identities import Deployment, Identity
from aatc.wire import keys

__all__ = ["ROLE_RULES", "build_acl", "drone_keys"]

IN, OUT = "ingress", "egress"
PUT, SUB, QUERY, REPLY = "put", "declare_subscriber", "query", "reply"
QUERYABLE, TOKEN = "declare_queryable", "liveliness_token"
LIVE_QUERY, LIVE_SUB = "liveliness_query", "declare_liveliness_subscriber"
ALL_MESSAGES = ("put", "delete", SUB, QUERY, REPLY, QUERYABLE, TOKEN, LIVE_QUERY, LIVE_SUB)

# Wildcard patterns composed from keys.py's own constants (the layout lives there).
_AREA_BASE = keys.AREA_TICK_ALL.rsplit("/", 1)[0]  # aatc/area/*
ALIVE_ALL = f"{keys.PREFIX}/alive/**"
ALIVE_AREA_ALL = keys.alive_area_all()


def _area_all(*kinds: str) -> list[str]:
    for kind in kinds:
        if kind not in keys.AREA_KINDS:
            raise ValueError(f"unknown area key kind {kind!r}")
    return [f"{_AREA_BASE}/{kind}" for kind in kinds]


#: Served by a pair's members, queried by the frontends (``airspace``: the operator's live
#: zones, which only a frontend passes on).
_MEMBER_SERVES = ("env", "register", "ingest", "tick", "takeover", "snapshot", "airspace")
#: What the frontends ask the pairs.
_FRONT_ASKS = ("env", "register", "ingest", "tick", "takeover", "airspace")
#: What the frontends (and a dev node's service) serve to operators and drones; the live
#: zones (``keys.AIRSPACE``) are the operator's alone, as the environment is.
_FRONT_SERVES = [keys.DRONE_REGISTER_ALL, keys.ENV, keys.LOCKSTEP_INGEST, keys.LOCKSTEP_TICK,
                 keys.STATUS, keys.AIRSPACE]  # fmt: skip

Rule = tuple[str, Sequence[str], Sequence[str], Sequence[str]]  # suffix, messages, flows, keys


def _serve(suffix: str, key_exprs: Sequence[str]) -> list[Rule]:
    """Declare a queryable, receive its queries, answer them."""
    return [
        (f"{suffix}-decl", [QUERYABLE], [IN], key_exprs),
        (f"{suffix}-query", [QUERY], [OUT], key_exprs),
        (f"{suffix}-reply", [REPLY], [IN], key_exprs),
    ]


def _ask(suffix: str, key_exprs: Sequence[str]) -> list[Rule]:
    """Send queries, receive the replies (and learn the matching queryables, see _publish)."""
    return [
        (f"{suffix}-query", [QUERY], [IN], key_exprs),
        (f"{suffix}-reply", [REPLY], [OUT], key_exprs),
        (f"{suffix}-qbls", [QUERYABLE], [OUT], key_exprs),
    ]


def _listen(suffix: str, key_exprs: Sequence[str]) -> list[Rule]:
    """Subscribe, receive the publications."""
    return [
        (f"{suffix}-sub", [SUB], [IN], key_exprs),
        (f"{suffix}-put", [PUT], [OUT], key_exprs),
    ]


def _publish(suffix: str, key_exprs: Sequence[str]) -> list[Rule]:
    """Put, and learn the matching subscribers: a Zenoh publisher filters on the writer
    side, so one told of no subscriber (its router denied it their declarations) drops
    its puts.  Knowing that an area member subscribes to ``aatc/t/*/g/c/p/v/j/*`` tells a
    drone nothing it may not know."""
    return [
        (f"{suffix}-put", [PUT], [IN], key_exprs),
        (f"{suffix}-subs", [SUB], [OUT], key_exprs),
    ]


def _alive(suffix: str, own: Sequence[str], watch: Sequence[str]) -> list[Rule]:
    """Hold a liveliness token on ``own``; watch (subscribe to, query) tokens on ``watch``."""
    out: list[Rule] = [(f"{suffix}-watch", [LIVE_SUB, LIVE_QUERY], [IN], watch)]
    out.append((f"{suffix}-tokens", [TOKEN], [OUT], watch))
    if own:
        out.append((f"{suffix}-token", [TOKEN], [IN], own))
    return out


#: The rules of every service role (a drone's and a fleet's are per identity).
ROLE_RULES: dict[str, list[Rule]] = {
    "router": [("all", ALL_MESSAGES, [IN, OUT], ["**"])],
    "frontend": [
        *_listen(
            "in", [keys.DRONE_TELEMETRY_ALL, keys.AREA_CMD_ALL, keys.AREA_LOAD_ALL, keys.FE_SESSION]
        ),
        *_publish("out", [keys.DRONE_COMMAND_ALL, keys.FE_SESSION]),
        *_serve("front", _FRONT_SERVES),
        *_ask("area", [*_area_all(*_FRONT_ASKS), keys.ASSIGN_TABLE, keys.PLANNER_AIRSPACE]),
        *_alive("alive", [keys.ALIVE_FE_ALL], [keys.ALIVE_FE_ALL, ALIVE_AREA_ALL]),
    ],
    "backend": [
        # Real time: each member takes its cells' telemetry from the routers and commands
        # its drones itself; the active sends its border drones' rows to the neighbours.
        *_publish("out", [*_area_all("cmd", "handover", "halo", "load"), keys.DRONE_COMMAND_ALL]),
        *_listen("in", [*_area_all("handover", "halo"), keys.DRONE_TELEMETRY_ALL]),
        *_listen("manned", [keys.MANNED_LIVE]),
        *_serve("member", _area_all(*_MEMBER_SERVES)),
        *_ask("catchup", [*_area_all("snapshot"), keys.ASSIGN_TABLE]),
        # Long routes at registration (``aatc.nodes.routes``): any replica, or one by name.
        *_ask("planner", [keys.PLANNER_ROUTE, keys.PLANNER_NODE_ROUTE_ALL]),
        *_alive("alive", [ALIVE_AREA_ALL], [ALIVE_AREA_ALL, keys.ALIVE_PLANNER_ALL]),
    ],
    "planner": [
        *_serve("route", [keys.PLANNER_ROUTE, keys.PLANNER_NODE_ROUTE_ALL, keys.PLANNER_AIRSPACE]),
        *_ask("table", [keys.ASSIGN_TABLE]),
        *_alive("alive", [keys.ALIVE_PLANNER_ALL], [keys.ALIVE_PLANNER_ALL]),
    ],
    "operator": [
        *_ask("svc", [*_FRONT_SERVES, keys.ASSIGN_TABLE, keys.PLANNER_ROUTE]),
        *_publish("tel", [keys.DRONE_TELEMETRY_ALL]),
        # The live ADS-B feed (``aatc adsb-feed``) runs as the operator.
        *_publish("manned", [keys.MANNED_LIVE]),
        *_listen("in", [keys.DRONE_COMMAND_ALL, keys.CLOCK_TICK, keys.AREA_CMD_ALL]),
        *_alive("alive", [], [ALIVE_ALL]),
    ],
}


def drone_keys(ident: Identity) -> tuple[str, str, str]:
    """(telemetry, register, command) key expressions a drone or fleet identity may use."""
    if ident.role == "drone":
        uid = ident.uid or ident.name
        tel = keys.drone_telemetry_of(keys.uid_chunk(uid))
        return tel, keys.drone_register(uid), keys.drone_command(uid)
    if ident.role == "fleet":
        if not ident.prefix:
            return keys.DRONE_TELEMETRY_ALL, keys.DRONE_REGISTER_ALL, keys.DRONE_COMMAND_ALL
        # ``$*`` completes the chunk: every uid that starts with the prefix (as fleet.py).
        chunk = keys.uid_chunk(ident.prefix)
        reg, cmd = (
            k.replace(f"/{chunk}/", f"/{chunk}$*/", 1)
            for k in (keys.drone_register(ident.prefix), keys.drone_command(ident.prefix))
        )
        return keys.drone_telemetry_of(f"{chunk}$*"), reg, cmd
    raise ValueError(f"{ident.role} {ident.name}: not a drone or fleet identity")


def _flyer_rules(ident: Identity) -> list[Rule]:
    tel, reg, cmd = drone_keys(ident)
    return [
        ("tel", [PUT], [IN], [tel]),
        ("reg", [QUERY], [IN], [reg]),
        ("reg-reply", [REPLY], [OUT], [reg]),
        ("cmd-sub", [SUB], [IN], [cmd]),
        ("cmd", [PUT], [OUT], [cmd]),
    ]


#: What every drone and fleet is told: the services' wildcard subscriber on telemetry and
#: queryable on registration (see ``_publish``).  One subject lists them all: the rules
#: are shared, not repeated per drone.
_FLYERS_RULES: list[Rule] = [
    ("subs", [SUB], [OUT], [keys.DRONE_TELEMETRY_ALL]),
    ("qbls", [QUERYABLE], [OUT], [keys.DRONE_REGISTER_ALL]),
]


def _emit(
    group: str, cns: Iterable[str], rules: list[Rule], doc: dict[str, list[dict[str, Any]]]
) -> None:
    cns = sorted(cns)
    if not cns:
        return
    ids = []
    for suffix, messages, flows, key_exprs in rules:
        if not key_exprs:
            continue
        rid = f"{group}:{suffix}"
        ids.append(rid)
        doc["rules"].append(
            {
                "id": rid,
                "messages": list(messages),
                "flows": list(flows),
                "permission": "allow",
                "key_exprs": list(key_exprs),
            }
        )
    doc["subjects"].append({"id": group, "cert_common_names": cns})
    doc["policies"].append({"id": group, "rules": ids, "subjects": [group]})


def build_acl(deployment: Deployment) -> dict[str, Any]:
    """The ``access_control`` object of ``deployment`` (deny unless a rule allows)."""
    doc: dict[str, list[dict[str, Any]]] = {"rules": [], "subjects": [], "policies": []}
    for role, rules in ROLE_RULES.items():
        _emit(role, (i.cn for i in deployment.of_role(role)), rules, doc)
    for ident in (*deployment.of_role("fleet"), *deployment.of_role("drone")):
        rules = _flyer_rules(ident)
        if ident.role == "fleet":
            # A fleet gateway also reads the status (its load reports) and routes.
            rules += _ask("svc", [keys.STATUS])
        _emit(f"{ident.role}:{ident.name}", [ident.cn], rules, doc)
    flyers = (*deployment.of_role("fleet"), *deployment.of_role("drone"))
    _emit("flyers", (i.cn for i in flyers), _FLYERS_RULES, doc)
    return {"enabled": True, "default_permission": "deny", **doc}
