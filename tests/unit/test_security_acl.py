"""The pure parts of the security package: identities, the ACL, the Zenoh config builders."""

from __future__ import annotations

from pathlib import Path

import pytest

from aatc.security.acl import build_acl, drone_keys
from aatc.security.identities import Deployment, Identity, IdentityError
from aatc.security.zconfig import BundlePaths, client_config, router_config, tls_endpoint
from aatc.wire import keys


def _dep(**kw: object) -> Deployment:
    args = {
        "routers": {"router-1": ["router-1"], "router-2": []},
        "frontends": ["fe-1"],
        "backends": ["a1-a", "a1-b"],
        "planners": ["planner-1"],
        "operators": ["operator"],
        "fleets": {"loadgen": "lg", "any": ""},
        "drones": ["d1", "a/b"],
    }
    args.update(kw)
    return Deployment.build(**args)  # type: ignore[arg-type]


def _allowed(acl: dict, cn: str, message: str, flow: str, key: str) -> bool:
    """Whether ``acl`` lets ``cn`` send/receive ``message`` on ``key`` (key exprs compared
    by Zenoh's own inclusion rules)."""
    import zenoh

    subjects = {s["id"] for s in acl["subjects"] if cn in s["cert_common_names"]}
    rules = {r["id"]: r for r in acl["rules"]}
    target = zenoh.KeyExpr(key)
    for pol in acl["policies"]:
        if not subjects & set(pol["subjects"]):
            continue
        for rid in pol["rules"]:
            r = rules[rid]
            if (
                message in r["messages"]
                and flow in r["flows"]
                and r["permission"] == "allow"
                and any(zenoh.KeyExpr(k).includes(target) for k in r["key_exprs"])
            ):
                return True
    return False


def test_common_names_say_role_and_name() -> None:
    dep = _dep()
    cns = {i.cn for i in dep.identities}
    assert {"aatc-router.router-1", "aatc-frontend.fe-1", "aatc-backend.a1-a",
            "aatc-operator.operator", "aatc-fleet.loadgen", "aatc-drone.d1"} <= cns  # fmt: skip
    # A uid that is not key-safe is named by its key chunk, as its keys are.
    slash = next(i for i in dep.identities if i.uid == "a/b")
    assert slash.cn == "aatc-drone.a%2Fb" and slash.stem == "drone/a%2Fb"


def test_bad_identities_get_clear_errors() -> None:
    with pytest.raises(IdentityError, match="both a frontend and a planner"):
        _dep(planners=["fe-1"])
    with pytest.raises(IdentityError, match="frontend name 'bad name'"):
        _dep(frontends=["bad name"])
    with pytest.raises(IdentityError, match="longer than 64"):
        Identity.drone("x" * 80)
    with pytest.raises(IdentityError, match="must not be empty"):
        Identity.drone("")
    # The same uid twice (two scenarios) is one identity.
    assert len(_dep(drones=["d1", "d1"]).of_role("drone")) == 1


def test_the_acl_denies_by_default_and_every_id_is_unique() -> None:
    acl = build_acl(_dep())
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    for part in ("rules", "subjects", "policies"):
        ids = [x["id"] for x in acl[part]]
        assert len(ids) == len(set(ids)), part
    rule_ids = {r["id"] for r in acl["rules"]}
    subject_ids = {s["id"] for s in acl["subjects"]}
    for pol in acl["policies"]:
        assert set(pol["rules"]) <= rule_ids and set(pol["subjects"]) <= subject_ids
    assert all(s["cert_common_names"] for s in acl["subjects"])


D1 = "aatc-drone.d1"
#: A telemetry key's cell (central London): a drone's rule allows its reports from any cell.
CELL = "gcpvj0"


@pytest.mark.parametrize(
    ("message", "flow", "key", "ok"),
    [
        ("put", "ingress", keys.drone_telemetry("d1", CELL), True),
        ("query", "ingress", keys.drone_register("d1"), True),
        ("reply", "egress", keys.drone_register("d1"), True),
        ("declare_subscriber", "ingress", keys.drone_command("d1"), True),
        ("put", "egress", keys.drone_command("d1"), True),
        # the services' wildcard declarations, so its publisher sends at all
        ("declare_subscriber", "egress", keys.DRONE_TELEMETRY_ALL, True),
        # ... and nothing else
        ("put", "ingress", keys.drone_telemetry("d2", CELL), False),
        ("put", "ingress", keys.drone_command("d1"), False),
        ("declare_subscriber", "ingress", keys.drone_command("d2"), False),
        ("declare_subscriber", "ingress", keys.DRONE_COMMAND_ALL, False),
        ("put", "egress", keys.drone_command("d2"), False),
        ("query", "ingress", keys.drone_register("d2"), False),
        ("query", "ingress", keys.ENV, False),
        ("query", "ingress", keys.ASSIGN_TABLE, False),
        ("query", "ingress", keys.PLANNER_ROUTE, False),
        ("query", "ingress", keys.area_key("a1", "env"), False),
        ("put", "ingress", keys.area_key("a1", "halo"), False),
        ("declare_queryable", "ingress", keys.DRONE_REGISTER_ALL, False),
        ("liveliness_token", "ingress", keys.alive_fe("x"), False),
        ("liveliness_query", "ingress", keys.ALIVE_FE_ALL, False),
        ("declare_subscriber", "ingress", keys.CLOCK_TICK, False),
    ],
)
def test_a_drone_may_use_only_its_own_keys(message: str, flow: str, key: str, ok: bool) -> None:
    assert _allowed(build_acl(_dep()), D1, message, flow, key) is ok


def test_roles_get_what_the_protocol_gives_them() -> None:
    acl = build_acl(_dep())
    fe, be, op = "aatc-frontend.fe-1", "aatc-backend.a1-a", "aatc-operator.operator"
    # Frontends (lockstep, degraded mode) and area members (real time) command drones;
    # members publish area batches and take their cells' telemetry from the routers.
    assert _allowed(acl, fe, "put", "ingress", keys.drone_command("d1"))
    assert _allowed(acl, be, "put", "ingress", keys.drone_command("d1"))
    assert not _allowed(acl, op, "put", "ingress", keys.drone_command("d1"))
    cells = keys.telemetry_in_cell("gcpvj")
    assert _allowed(acl, be, "declare_subscriber", "ingress", cells)
    assert _allowed(acl, be, "put", "egress", keys.drone_telemetry("d1", "gcpvj0"))
    assert _allowed(acl, be, "put", "ingress", keys.area_key("a2", "halo"))
    assert not _allowed(acl, D1, "put", "ingress", keys.area_key("a2", "halo"))
    assert not _allowed(acl, be, "put", "ingress", keys.drone_telemetry("d1", "gcpvj0"))
    assert _allowed(acl, be, "put", "ingress", keys.area_key("a1", "cmd"))
    assert not _allowed(acl, fe, "put", "ingress", keys.area_key("a1", "cmd"))
    # An active's load report reaches the frontends; nobody else may put one.
    load = keys.area_key("a1", "load")
    assert _allowed(acl, be, "put", "ingress", load)
    assert _allowed(acl, fe, "declare_subscriber", "ingress", keys.AREA_LOAD_ALL)
    assert _allowed(acl, fe, "put", "egress", load)
    for cn in (fe, op, D1, "aatc-fleet.loadgen"):
        assert not _allowed(acl, cn, "put", "ingress", load)
    # Only operators load the environment; frontends pass it on to the pairs.
    assert _allowed(acl, op, "query", "ingress", keys.ENV)
    assert not _allowed(acl, fe, "query", "ingress", keys.ENV)
    assert not _allowed(acl, be, "query", "ingress", keys.ENV)
    assert _allowed(acl, fe, "query", "ingress", keys.AREA_ENV_ALL)
    assert not _allowed(acl, op, "query", "ingress", keys.AREA_ENV_ALL)
    assert _allowed(acl, be, "declare_queryable", "ingress", keys.area_key("a1", "env"))
    # Only operators change the live zones; the frontends (and a dev node) serve them.
    assert _allowed(acl, op, "query", "ingress", keys.AIRSPACE)
    assert _allowed(acl, op, "reply", "egress", keys.AIRSPACE)
    assert _allowed(acl, fe, "declare_queryable", "ingress", keys.AIRSPACE)
    assert _allowed(acl, fe, "reply", "ingress", keys.AIRSPACE)
    for cn in (fe, be, D1, "aatc-fleet.loadgen"):
        assert not _allowed(acl, cn, "query", "ingress", keys.AIRSPACE)
    # In a cluster the frontends pass a zone on to both members of the areas it concerns;
    # no one else may ask the members (an operator goes through a frontend).
    member_zone = keys.area_key("a1", "airspace")
    assert _allowed(acl, fe, "query", "ingress", member_zone)
    assert _allowed(acl, fe, "reply", "egress", member_zone)
    assert _allowed(acl, be, "declare_queryable", "ingress", member_zone)
    assert _allowed(acl, be, "reply", "ingress", member_zone)
    for cn in (be, op, D1, "aatc-fleet.loadgen", "aatc-planner.planner-1"):
        assert not _allowed(acl, cn, "query", "ingress", member_zone)
    # Frontends serve the front keys; the planner its route; every service reads the table.
    assert _allowed(acl, fe, "declare_queryable", "ingress", keys.DRONE_REGISTER_ALL)
    assert _allowed(acl, "aatc-planner.planner-1", "declare_queryable", "ingress",
                    keys.PLANNER_ROUTE)  # fmt: skip
    assert _allowed(acl, "aatc-planner.planner-1", "declare_queryable", "ingress",
                    keys.planner_route_of("planner-1"))  # fmt: skip
    # Area members ask the replicas for long routes, any one or one by name, and watch
    # which are alive; frontends do not.
    for key in (keys.PLANNER_ROUTE, keys.planner_route_of("planner-2")):
        assert _allowed(acl, be, "query", "ingress", key)
        assert not _allowed(acl, fe, "query", "ingress", key)
    assert _allowed(acl, be, "declare_liveliness_subscriber", "ingress", keys.ALIVE_PLANNER_ALL)
    for cn in (fe, be, op, "aatc-planner.planner-1"):
        assert _allowed(acl, cn, "query", "ingress", keys.ASSIGN_TABLE)
    # The live ADS-B feed runs as the operator; every area member hears it; no drone,
    # fleet or frontend may put live traffic.
    assert _allowed(acl, op, "put", "ingress", keys.MANNED_LIVE)
    assert _allowed(acl, be, "declare_subscriber", "ingress", keys.MANNED_LIVE)
    assert _allowed(acl, be, "put", "egress", keys.MANNED_LIVE)
    for cn in ("aatc-drone.d1", "aatc-fleet.loadgen", fe):
        assert not _allowed(acl, cn, "put", "ingress", keys.MANNED_LIVE)
    # Routers: everything.
    assert _allowed(acl, "aatc-router.router-2", "put", "ingress", keys.drone_command("d1"))


def test_a_fleet_flies_only_its_prefix() -> None:
    acl = build_acl(_dep())
    lg = "aatc-fleet.loadgen"
    assert _allowed(acl, lg, "put", "ingress", keys.drone_telemetry("lg000123", CELL))
    assert not _allowed(acl, lg, "put", "ingress", keys.drone_telemetry("d1", CELL))
    _, _, cmd = drone_keys(Identity.fleet("loadgen", "lg"))
    assert _allowed(acl, lg, "declare_subscriber", "ingress", cmd)
    assert _allowed(acl, "aatc-fleet.any", "put", "ingress", keys.drone_telemetry("d1", CELL))
    with pytest.raises(IdentityError, match="key-safe"):
        Identity.fleet("bad", "a/b")


def test_zenoh_configs_hold_mutual_tls_and_the_acl(tmp_path) -> None:  # type: ignore[no-untyped-def]
    dep = _dep()
    paths = BundlePaths(tmp_path)
    by = {i.name: i for i in dep.identities}
    c = client_config(paths, by["d1"], ["tcp/127.0.0.1:7611", "tls/router-2:7447"])
    tls = c["transport"]["link"]["tls"]
    assert tls["enable_mtls"] is True and tls["root_ca_certificate"] == str(tmp_path / "ca.pem")
    assert tls["connect_certificate"] == str(tmp_path / "certs" / "drone" / "d1.pem")
    assert "listen_private_key" not in tls
    assert c["connect"]["endpoints"] == ["tls/127.0.0.1:7611", "tls/router-2:7447"]
    r = router_config(paths, by["router-1"], build_acl(dep))
    assert r["transport"]["link"]["tls"]["listen_certificate"].endswith("certs/router-1.pem")
    assert r["access_control"]["default_permission"] == "deny"
    with pytest.raises(ValueError, match="router identity"):
        router_config(paths, by["fe-1"], {})
    with pytest.raises(ValueError, match="tls/"):
        tls_endpoint("udp/1.2.3.4:5")
    # Each builder's output is a config Zenoh itself accepts.
    from aatc.config import zenoh_config

    zenoh_config("client", extra=c)
    zenoh_config("router", listen=["tls/127.0.0.1:0"], extra=r)


def test_dev_mode_says_it_is_open(caplog: pytest.LogCaptureFixture) -> None:
    from aatc.config import is_secured
    from aatc.nodes.router import announce_dev_mode

    with caplog.at_level("WARNING", logger="aatc.router"):
        announce_dev_mode({"listen": {"endpoints": ["tcp/127.0.0.1:7447"]}})
        announce_dev_mode({"listen": {"endpoints": ["tcp/0.0.0.0:7447"]}})
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0] == "dev mode: no authentication, no access control; listening on 127.0.0.1 only"
    assert "ALL interfaces given: tcp/0.0.0.0:7447" in lines[1]
    dep = _dep()
    secured = router_config(BundlePaths(Path("/x")), dep.identities[0], build_acl(dep))
    assert is_secured(secured) and not is_secured({})
    caplog.clear()
    announce_dev_mode(secured)
    assert caplog.records == []
