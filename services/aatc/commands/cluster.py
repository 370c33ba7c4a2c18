"""Operating a cluster (``docs/cluster.md``): ``aatc cluster up|down|status|drill`` and
one node each: ``aatc node frontend|backend|planner|router|probe`` (formerly ``aatc
frontend``, ``backend``, ``planner``, ``cluster-router``, ``probe`` and ``drill``, which
still work).

The containers' healthchecks run ``python -m aatc node probe ...``: only this module is
imported for it, so a probe answers quickly in a fresh container."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Any

from aatc.commands.common import checkout_path, log_to_stderr
from aatc.commands.errors import ErrorRule, UserError, map_errors, translate

__all__ = [
    "add_backend",
    "add_down",
    "add_drill",
    "add_frontend",
    "add_planner",
    "add_probe",
    "add_router",
    "add_status",
    "add_store",
    "add_up",
]

#: The cluster config of a checkout, for cluster up/down/status and drills.
LOCAL_CLUSTER = "deploy/cluster.local.json5"
#: The scenario drills fly by default.
DRILL_SCENARIO = "scenarios/great_london_beehive.json"


def _add_launcher_arguments(c: argparse.ArgumentParser, action: str) -> None:
    c.add_argument(
        "--config", help=f"cluster config (json5; default {LOCAL_CLUSTER} of a checkout)"
    )
    c.add_argument("--logs", default="out/cluster", help="folder of the nodes' logs and pids")
    c.set_defaults(func=_cmd_cluster, action=action)


def add_up(c: argparse.ArgumentParser) -> None:
    _add_launcher_arguments(c, "up")


def add_down(c: argparse.ArgumentParser) -> None:
    _add_launcher_arguments(c, "down")


def add_status(c: argparse.ArgumentParser) -> None:
    _add_launcher_arguments(c, "status")


def add_store(c: argparse.ArgumentParser) -> None:
    c.add_argument(
        "--config", help=f"cluster config (json5; default {LOCAL_CLUSTER} of a checkout)"
    )
    c.add_argument("--workers", type=int, default=1, help="precompute processes (default 1)")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(func=_cmd_store)


def _cmd_store(args: argparse.Namespace) -> int:
    """The planners' store of a region cluster, made from its airspace (what ``cluster up``
    does first; compose's one-shot ``precompute`` service runs it)."""
    from aatc.nodes.cluster import ClusterConfig, prepare_store

    if args.workers < 1:
        raise UserError(f"--workers must be at least 1, not {args.workers}")
    config = str(checkout_path(args.config, LOCAL_CLUSTER, "--config"))
    with map_errors():
        cfg = ClusterConfig.load(config)
        pre = prepare_store(cfg, None if args.quiet else sys.stderr, workers=args.workers)
    print(
        f"aatc cluster: patch store {cfg.store}: {pre.computed} patches computed, "
        f"{pre.skipped} already stored ({pre.seconds:.1f} s)",
        flush=True,
    )
    return 0


def add_router(r: argparse.ArgumentParser) -> None:
    r.add_argument("--config", required=True)
    r.add_argument("--index", type=int, required=True, help="which of the config's routers")
    r.add_argument(
        "--listen",
        help="endpoint to listen on instead of the config's (e.g. tcp/0.0.0.0:7447 in a container "
        "whose name the config gives)",
    )
    r.set_defaults(func=_cmd_router)


def add_frontend(f: argparse.ArgumentParser) -> None:
    f.add_argument("--config", required=True)
    f.add_argument("--node", default="fe-1")
    f.set_defaults(func=_cmd_frontend)


def add_backend(b: argparse.ArgumentParser) -> None:
    b.add_argument("--config", required=True)
    b.add_argument("--area", required=True)
    b.add_argument("--role", choices=("active", "backup"), required=True)
    b.add_argument("--node", help="this member's name (default AREA-ROLE)")
    b.set_defaults(func=_cmd_backend)


def add_probe(h: argparse.ArgumentParser) -> None:
    h.add_argument("--config", required=True)
    h.add_argument("role", choices=("router", "frontend", "backend", "planner"))
    h.add_argument("node", help="router index, or the node's name (a backend's: its --node)")
    h.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for an answer")
    h.set_defaults(func=_cmd_probe)


def add_drill(d: argparse.ArgumentParser) -> None:
    d.add_argument("name", help="drill name (aatc cluster drill list: all of them)")
    d.add_argument("--config", help=f"cluster config (default {LOCAL_CLUSTER} of a checkout)")
    d.add_argument("--scenario", help=f"scenario to fly (default {DRILL_SCENARIO} of a checkout)")
    d.add_argument("--logs", default="out/drill")
    d.add_argument("--json", help="write the drill report here too")
    d.add_argument(
        "--after-fault-s", type=float, metavar="S",
        help="end the flight S simulated seconds after the fault (default: fly it all)",
    )  # fmt: skip
    d.set_defaults(func=_cmd_drill)


def add_planner(p: argparse.ArgumentParser) -> None:
    from aatc.nodes.planner import STORE_ENV
    from aatc.planning.longrange import DEFAULT_CACHE_PATCHES, DEFAULT_DIRECT_MAX_M

    p.add_argument(
        "--connect",
        action="append",
        default=[],
        help="router endpoint (repeat for every router; default tcp/127.0.0.1:7447)",
    )
    p.add_argument("--config", help="Zenoh json5 config file (default: $ZENOH_CONFIG)")
    p.add_argument(
        "--store",
        help=f"patch store directory (default: ${STORE_ENV}; without one, requests are refused)",
    )
    p.add_argument("--node", help="replica name (default planner-<pid>)")
    p.add_argument("--cache", type=int, default=DEFAULT_CACHE_PATCHES, help="LRU patches")
    p.add_argument(
        "--direct-max-m",
        type=float,
        default=DEFAULT_DIRECT_MAX_M,
        help="plan legs up to this long directly (m)",
    )
    p.set_defaults(func=_cmd_planner)


def _load(path: str) -> Any:
    from aatc.nodes.cluster import ClusterConfig

    with map_errors():
        return ClusterConfig.load(path)


def _client_session(cfg: Any, role: str, name: str):  # type: ignore[no-untyped-def]
    """A client session of node ``name`` (its own identity if the cluster is secured)."""
    import zenoh

    from aatc.config import zenoh_config

    conf = zenoh_config("client", connect=list(cfg.routers), extra=cfg.client_extra(role, name))
    return zenoh.open(conf)


def _join(cfg: Any, role: str, name: str):  # type: ignore[no-untyped-def]
    """A session on the cluster's routers and the live assignment table read there."""
    from aatc.config import zenoh_reason
    from aatc.nodes.cluster import fetch_table

    try:
        session = _client_session(cfg, role, name)
        return session, fetch_table(session)
    except Exception as exc:  # the table's, else zenoh's ZError: no router at those endpoints
        where = ", ".join(cfg.routers)
        raise translate(exc) or UserError(
            f"cannot reach a router at {where}: {zenoh_reason(exc)}"
        ) from None


def _issue_first_certificates(cfg: Any) -> None:
    """A secured config whose certificate folder is still empty gets its identities
    (``aatc certs --cluster CONFIG``), so ``aatc cluster up`` works on a fresh checkout.
    A folder that holds a deployment is never changed here: that is ``aatc certs``'s."""
    from pathlib import Path

    from aatc.security.bundle import write_bundle
    from aatc.security.identities import cluster_deployment

    sec = cfg.security
    if sec is None or Path(sec.paths.manifest).exists():
        return
    deployment, connect = cluster_deployment(cfg)
    report = write_bundle(sec.certs, deployment, connect)
    print(
        f"aatc cluster: no certificates in {sec.certs} yet: issued {len(report.issued)} "
        "identities and the ACL (aatc certs adds drones, fleets, operators)"
    )


def _cmd_cluster(args: argparse.Namespace) -> int:
    from aatc.nodes.cluster import ClusterLauncher
    from aatc.progress import Progress

    config = str(checkout_path(args.config, LOCAL_CLUSTER, "--config"))
    with map_errors():
        launcher = ClusterLauncher(config, args.logs)
        if args.action == "up":
            _issue_first_certificates(launcher.config)
            pre = launcher.prepare_store()
            if pre is not None:
                print(
                    f"aatc cluster: patch store {launcher.config.store}: {pre.computed} patches "
                    f"computed, {pre.skipped} already stored ({pre.seconds:.1f} s)"
                )
            with Progress("aatc cluster up", unit="") as bar:
                procs = launcher.up(progress=bar)
            print(f"aatc cluster: {len(procs)} processes up; logs in {args.logs}")
            connect = " ".join(f"--connect {r}" for r in launcher.config.routers)
            sec = launcher.config.security
            if sec is not None:  # mutual TLS: the bench needs an operator's identity
                connect += f" --config {sec.zenoh_file('operator', sec.operator().name)}"
            print(f"  fly against it: aatc run SCENARIO {connect}")
        elif args.action == "down":
            n = launcher.down()
            print(f"aatc cluster: stopped {n} processes")
        else:
            rows = launcher.status()
            if not rows:
                print(f"aatc cluster: not running (no {launcher.state_file})")
                return 1
            for row in rows:
                state = "up" if row["alive"] else "DOWN"
                print(f"  {row['name']:<14} {row['role']:<22} pid {row['pid']:<8} {state}")
            return 0 if all(r["alive"] for r in rows) else 1
    return 0


def _cmd_router(args: argparse.Namespace) -> int:
    import zenoh

    from aatc.config import ConfigError, zenoh_config, zenoh_reason
    from aatc.nodes.cluster import AssignmentServer
    from aatc.nodes.router import announce_dev_mode, wait_for_signal
    from aatc.security.zconfig import tls_endpoint

    cfg = _load(args.config)
    if not 0 <= args.index < len(cfg.routers):
        raise UserError(f"--index {args.index}: the config lists {len(cfg.routers)} routers")
    me = cfg.routers[args.index]
    others = [r for r in cfg.routers if r != me]
    listen = args.listen or me
    try:
        if cfg.security is not None:
            listen = tls_endpoint(listen)  # a secured router listens on TLS only
        extra = cfg.router_extra(args.index)
        conf = zenoh_config("router", listen=[listen], connect=others, extra=extra)
        session = zenoh.open(conf)
    except (ConfigError, Exception) as exc:
        raise UserError(f"cannot start a router on {listen}: {zenoh_reason(exc)}") from None
    if cfg.security is None:
        announce_dev_mode({"listen": {"endpoints": [listen]}})
    server = AssignmentServer(session, cfg.table)
    mode = "mutual TLS + ACL" if cfg.security else "OPEN (no security in the config)"
    print(
        f"aatc cluster-router: listening on {listen} ({mode}); table {cfg.table.version}",
        flush=True,
    )
    wait_for_signal()
    server.close()
    session.close()
    return 0


def _cmd_frontend(args: argparse.Namespace) -> int:
    from aatc.nodes.frontend import Frontend
    from aatc.nodes.router import wait_for_signal

    log_to_stderr()
    cfg = _load(args.config)
    session, table = _join(cfg, "frontend", args.node)
    fe = Frontend(session, table, args.node)
    print(f"aatc frontend {args.node}: serving {len(table.areas)} areas", flush=True)
    wait_for_signal()
    fe.close()
    session.close()
    return 0


def _cmd_backend(args: argparse.Namespace) -> int:
    from aatc.nodes.backend import AreaMember
    from aatc.nodes.router import wait_for_signal

    log_to_stderr()
    cfg = _load(args.config)
    if args.area not in cfg.table.areas:
        raise UserError(
            f"--area {args.area}: not an area of {args.config} "
            f"(areas: {', '.join(cfg.table.areas)})"
        )
    name = args.node or f"{args.area}-{args.role}"
    # The region's airspace first: a bad file is a clear error before any networking.
    whole = cfg.load_airspace()
    share = cfg.area_airspace(args.area, whole) if whole is not None else None
    del whole  # the member keeps its share only
    session, table = _join(cfg, "backend", name)
    with map_errors(also=(ErrorRule("builtins:ValueError"),)):
        member = AreaMember(session, table, args.area, args.role, name, airspace=share)
    print(
        f"aatc backend {member.node_id}: area {args.area}, {member.role}, term {member.term}"
        + (
            f", airspace {share.source}: {len(share.zones)} of {share.total_zones} zones"
            if share is not None
            else ""
        ),
        flush=True,
    )
    wait_for_signal()
    member.close()
    session.close()
    return 0


def _cmd_probe(args: argparse.Namespace) -> int:
    """Exit 0 when the node answers: a router serves the table on its own endpoint, any
    other node's liveliness token is seen through the routers.  One line either way."""
    import zenoh

    from aatc.config import endpoint_parts, zenoh_config, zenoh_reason
    from aatc.nodes.endpoints import read_endpoints, router_name
    from aatc.wire import keys

    # Only the routers and the security of the config (not the whole cluster config):
    # the probe runs every few seconds in every container.
    with map_errors():
        routers, security = read_endpoints(args.config)
    if args.role == "router":
        if not args.node.isdigit() or int(args.node) >= len(routers):
            print(f"probe: router index {args.node!r}: the config lists {len(routers)}")
            return 2
        # Inside the router's container its endpoint's port is listened on locally.
        index = int(args.node)
        proto, rest = endpoint_parts(routers[index])
        port = rest.rsplit(":", 1)[-1]
        connect, key = [f"{proto}/127.0.0.1:{port}"], keys.ASSIGN_TABLE
        role, name = "router", router_name(index)
    else:
        connect = list(routers)
        key = {
            "frontend": keys.alive_fe(args.node),
            "planner": keys.alive_planner(args.node),
            "backend": f"{keys.PREFIX}/alive/area/*/{keys.uid_chunk(args.node)}/**",
        }[args.role]
        role, name = args.role, args.node
    try:
        # The probe runs in the node's own container: with the node's own identity.
        extra = security.client_extra(role, name) if security else None
        with zenoh.open(zenoh_config("client", connect=connect, extra=extra)) as session:
            get = session.get if args.role == "router" else session.liveliness().get
            ok = any(r.ok is not None for r in get(key, timeout=args.timeout))
    except Exception as exc:  # zenoh's ZError: no router at those endpoints
        where = ", ".join(connect)
        print(f"probe {args.role} {args.node}: DOWN: cannot reach {where}: {zenoh_reason(exc)}")
        return 1
    print(f"probe {args.role} {args.node}: {'up' if ok else 'DOWN: no answer on ' + key}")
    return 0 if ok else 1


def _cmd_drill(args: argparse.Namespace) -> int:
    from aatc.harness.drill import DRILLS, format_report, run_drill

    if args.name not in DRILLS:
        raise UserError(f"unknown drill {args.name!r}; drills: {', '.join(sorted(DRILLS))}")
    after = args.after_fault_s
    if after is not None and not (math.isfinite(after) and after > 0):
        raise UserError(f"--after-fault-s: want a number of seconds > 0, got {after:g}")
    config = str(checkout_path(args.config, LOCAL_CLUSTER, "--config"))
    scenario = str(checkout_path(args.scenario, DRILL_SCENARIO, "--scenario"))
    from aatc.progress import Progress

    with map_errors(), Progress(f"aatc cluster drill {args.name}") as bar:
        report = run_drill(
            args.name, config, scenario, args.logs, progress=bar, after_fault_s=after
        )
    print(format_report(report))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(report, fh, indent=1)
    return 0 if report["passed"] else 1


def _cmd_planner(args: argparse.Namespace) -> int:
    import zenoh

    from aatc.config import zenoh_config, zenoh_reason
    from aatc.nodes.planner import STORE_ENV, PlannerNode
    from aatc.nodes.router import wait_for_signal
    from aatc.planning.store import PatchStore
    from aatc.wire import keys

    store_dir = args.store or os.environ.get(STORE_ENV) or None
    if args.cache < 1:
        raise UserError(f"--cache must be >= 1, got {args.cache}")
    node = args.node or f"planner-{os.getpid()}"
    try:
        keys.uid_chunk(node)
    except ValueError as exc:
        raise UserError(f"--node: {exc}") from None
    endpoints = args.connect or ["tcp/127.0.0.1:7447"]
    with map_errors():
        config = zenoh_config("client", connect=endpoints, config_file=args.config)
        if store_dir is not None:
            # Open the store first: a wrong directory is a clear error before any networking.
            PatchStore.open_reader(store_dir).close()
    if store_dir is None:
        print(
            f"aatc planner {node}: warning: no --store (nor ${STORE_ENV}): every route request "
            "will be refused with no_store",
            file=sys.stderr,
            flush=True,
        )
    try:
        session = zenoh.open(config)
    except Exception as exc:  # zenoh's ZError: no router there
        raise UserError(
            f"cannot reach a router at {', '.join(endpoints)}: {zenoh_reason(exc)}"
        ) from None
    try:
        with map_errors():
            node_obj = PlannerNode(session, store_dir, node, args.cache, args.direct_max_m)
    except UserError:
        session.close()
        raise
    print(
        f"aatc planner {node} ready: {keys.PLANNER_ROUTE} from store {store_dir or '(none)'} "
        f"via {', '.join(endpoints)}",
        flush=True,
    )
    try:
        wait_for_signal()
    finally:
        node_obj.close()
        session.close()
    return 0
