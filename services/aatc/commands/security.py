"""``aatc certs``: the local CA and every identity of a deployment (``docs/security.md``).

    aatc certs --out DIR --cluster deploy/cluster.local.json5 [--drones SCENARIO.json ...]
               [--drone UID ...] [--operator NAME ...] [--fleet NAME[=UID_PREFIX] ...]
    aatc certs --out DIR --compose        # the identities of docker-compose.yml
    aatc certs --out DIR --revoke UID     # drop a drone (or any identity) from the ACL

Writes ``DIR`` (``aatc.security.bundle``); re-running keeps the CA and every
existing key and certificate, adds new identities and writes the ACL anew.
"""

from __future__ import annotations

import argparse
from typing import Any

from aatc.commands.common import checkout_path
from aatc.commands.errors import UserError, map_errors

__all__ = ["COMPOSE_CLUSTER", "add_certs"]

#: The cluster config of docker-compose.yml: its routers are router-1 and router-2.
COMPOSE_CLUSTER = "deploy/cluster.compose.json5"


def add_certs(c: argparse.ArgumentParser) -> None:
    c.description = __doc__
    c.formatter_class = argparse.RawDescriptionHelpFormatter
    c.add_argument("--out", required=True, help="the certificate folder (created; kept 0700)")
    src = c.add_mutually_exclusive_group()
    src.add_argument("--cluster", help="cluster config (json5): its routers, frontends, pairs")
    src.add_argument(
        "--compose",
        action="store_true",
        help=f"the identities of docker-compose.yml (= --cluster {COMPOSE_CLUSTER} of a checkout)",
    )
    c.add_argument(
        "--drones", action="append", default=[], metavar="SCENARIO",
        help="a drone identity for every drone of this scenario file (repeatable)",
    )  # fmt: skip
    c.add_argument("--drone", action="append", default=[], metavar="UID", help="one drone")
    c.add_argument(
        "--operator", action="append", metavar="NAME",
        help="an operator identity (repeatable; default: one named 'operator')",
    )  # fmt: skip
    c.add_argument(
        "--fleet", action="append", default=[], metavar="NAME[=UID_PREFIX]",
        help="a fleet gateway flying many drones (only uids with the prefix, if given)",
    )  # fmt: skip
    c.add_argument(
        "--revoke", action="append", default=[], metavar="NAME",
        help="drop an issued identity (a drone's uid, a node's name, or a CN) from the ACL",
    )  # fmt: skip
    c.add_argument(
        "--embed",
        action="store_true",
        help="put the CA, certificate and key inside each Zenoh config (base64; files 0600), "
        "so a config works wherever it is copied (containers and host alike)",
    )
    c.add_argument(
        "--mount",
        help="where DIR is seen by the processes using the configs (e.g. /etc/aatc/certs in "
        "a container); default DIR's absolute path",
    )
    c.set_defaults(func=_cmd_certs)


def _cmd_certs(args: argparse.Namespace) -> int:
    from aatc.scenario.io import load_scenarios
    from aatc.security.bundle import write_bundle
    from aatc.security.identities import cluster_deployment

    uids: list[str] = list(args.drone)
    for path in args.drones:
        with map_errors(f"--drones {path}"):
            uids += [d.uid for sc in load_scenarios(path) for d in sc.drones]
    fleets: dict[str, str] = {}
    for spec in args.fleet:
        name, _, prefix = spec.partition("=")
        if name in fleets:
            raise UserError(f"--fleet {spec}: fleet {name!r} given twice")
        fleets[name] = prefix
    cfg = None
    cluster = (
        checkout_path(
            None, COMPOSE_CLUSTER, "--compose", "--cluster FILE (your compose cluster's config)"
        )
        if args.compose
        else args.cluster
    )
    if cluster:
        with map_errors():
            cfg = _cluster(str(cluster))
    try:
        with map_errors():
            deployment, connect = cluster_deployment(
                cfg, args.operator or ["operator"], fleets, uids
            )
            report = write_bundle(
                args.out, deployment, connect, args.mount, args.revoke, embed=args.embed
            )
    except OSError as exc:
        raise UserError(f"{exc.filename or args.out}: {exc.strerror}") from None
    ca = "new CA" if report.new_ca else "kept the CA"
    print(
        f"aatc certs: {args.out}: {ca}; issued {len(report.issued)}, kept {len(report.kept)} "
        f"identities; ACL of {report.acl_rules} rules in {args.out}/acl.json5"
    )
    for cn in report.revoked:
        print(f"  revoked {cn}: restart the routers to apply the new ACL")
    for cn in report.issued[:20]:
        print(f"  issued {cn}")
    if len(report.issued) > 20:
        print(f"  ... and {len(report.issued) - 20} more")
    return 0


def _cluster(path: str) -> Any:
    """The cluster config's nodes; its ``security`` section is not needed to make certs."""
    from aatc.config import on_protocol, read_json5
    from aatc.nodes.cluster import ClusterConfig

    doc = read_json5(path, "the cluster config")
    if isinstance(doc, dict):
        doc.pop("security", None)
        # Without security a tls/ router is refused: read its address as tcp/ here.
        if isinstance(doc.get("routers"), list):
            doc["routers"] = [
                on_protocol(r, "tcp") if isinstance(r, str) and r.startswith("tls/") else r
                for r in doc["routers"]
            ]
    return ClusterConfig.from_dict(doc, path)
