"""A whole cluster in one process, for fast tests: each node its own Zenoh session.

The process-per-node cluster (``aatc cluster up``) is what the drills use;
this one runs the same classes (router + assignment server, area members,
frontends) on threads, so a test can look inside every member's ``Area``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import json5
import zenoh

from aatc.config import free_port, zenoh_config
from aatc.geo.geohash import cell_bounds
from aatc.nodes.backend import AreaMember
from aatc.nodes.cluster import AssignmentServer, ClusterConfig, fetch_table, member_extra
from aatc.nodes.frontend import Frontend
from aatc.nodes.router import open_router

LOCAL_CONFIG = Path(__file__).resolve().parents[2] / "deploy" / "cluster.local.json5"
#: Two neighbouring cells of central London, side by side (the border at lng
#: -0.087890625), and a region of just them, one area each, with a 400 m halo.
WEST, EAST = "gcpvj", "gcpvn"
TWO_CELLS: dict[str, Any] = {
    "precision": 5,
    "bbox": [
        cell_bounds(WEST)[0] + 1e-6, cell_bounds(WEST)[1] + 1e-6,
        cell_bounds(EAST)[2] - 1e-6, cell_bounds(WEST)[3] - 1e-6,
    ],
    "halo_m": 400,
    "areas": {"west": [WEST], "east": [EAST]},
}  # fmt: skip


def local_areas() -> dict[str, Any]:
    """The shipped local config's region and areas (its routers are replaced)."""
    with open(LOCAL_CONFIG, encoding="utf-8") as fh:
        doc = json5.load(fh)
    return {k: doc[k] for k in ("precision", "bbox", "halo_m", "areas")}


def write_config(path: Path, planners: int = 0, **over: Any) -> Path:
    """A copy of the local config on free loopback ports, for one test."""
    doc = {
        **local_areas(),
        "routers": [f"tcp/127.0.0.1:{free_port()}" for _ in range(2)],
        "frontends": ["fe-1", "fe-2"],
        "planners": [f"planner-{i + 1}" for i in range(planners)],
        "lease_ms": 500,
        **over,
    }
    path.write_text(json.dumps(doc, indent=1))
    return path


def write_secured_config(path: Path, **over: Any) -> Path:
    """``write_config`` with mutual TLS and the ACL: ``certs/`` beside it (``aatc certs``)."""
    from aatc.security.bundle import write_bundle
    from aatc.security.identities import Deployment

    write_config(path, **over)
    doc = json.loads(path.read_text())
    doc["routers"] = [r.replace("tcp/", "tls/", 1) for r in doc["routers"]]
    doc["security"] = {"certs": "certs"}
    path.write_text(json.dumps(doc, indent=1))
    cfg = ClusterConfig.load(path)
    dep = Deployment.build(
        {cfg.router_name(i): [] for i in range(len(cfg.routers))},
        cfg.frontends,
        cfg.backend_names(),
        cfg.planners,
    )
    write_bundle(path.parent / "certs", dep, cfg.routers)
    return path


class InProcessCluster:
    def __init__(
        self,
        frontends: int = 1,
        pairs: bool = True,
        doc: dict[str, Any] | None = None,
        governors: dict[str, Any] | None = None,
        **member_args: Any,
    ):
        """``member_args``: given to every ``AreaMember`` (e.g. ``route_timeout_s``);
        ``governors``: a member's load governor by its name (``<area>-a``, ``<area>-b``)."""
        port = free_port()
        self.endpoints = [f"tcp/127.0.0.1:{port}"]
        body = dict(doc or local_areas())
        self.config = ClusterConfig.from_dict(
            {
                **body,
                "routers": self.endpoints,
                "frontends": [f"fe-{i + 1}" for i in range(frontends)],
            }
        )
        self.router = open_router(self.endpoints)
        self.server = AssignmentServer(self.router, self.config.table)
        #: A region cluster's airspace (``airspace`` in ``doc``): each member gets its share.
        self.airspace = self.config.load_airspace()
        self.sessions: list[zenoh.Session] = []
        self.members: dict[str, AreaMember] = {}
        self.frontends: dict[str, Frontend] = {}
        for area in self.config.table.areas:
            for role in ("active", "backup") if pairs else ("active",):
                name = f"{area}-{role[0]}"
                gov = (governors or {}).get(name)
                self.start_member(
                    area, role, name, **member_args, **({"governor": gov} if gov else {})
                )
        for fe in self.config.frontends:
            s = self._session()
            self.frontends[fe] = Frontend(s, fetch_table(s), fe)

    def _session(self) -> zenoh.Session:
        conf = zenoh_config("client", connect=self.endpoints, extra=member_extra(500))
        s = zenoh.open(conf)
        self.sessions.append(s)
        return s

    def start_member(
        self, area: str, role: str, name: str | None = None, **member_args: Any
    ) -> AreaMember:
        name = name or f"{area}-{role[0]}"
        s = self._session()
        share = (
            self.config.area_airspace(area, self.airspace) if self.airspace is not None else None
        )
        m = AreaMember(s, fetch_table(s), area, role, name, airspace=share, **member_args)
        self.members[name] = m
        return m

    def close(self) -> None:
        for fe in self.frontends.values():
            fe.close()
        for m in self.members.values():
            m.close()
        for s in self.sessions:
            s.close()
        self.server.close()
        self.router.close()

    def __enter__(self) -> InProcessCluster:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()
