"""The local cluster: its config file, the assignment service, and the launcher.

A cluster config (``deploy/cluster.local.json5``; ``docs/cluster.md``)::

    {
      routers: ["tcp/127.0.0.1:7611", "tcp/127.0.0.1:7612"],
      frontends: ["fe-1", "fe-2"],
      planners: ["planner-1", "planner-2"],
      lease_ms: 500,            // lease of every watched process (failure detection)
      precision: 5,             // geohash precision of the cells
      bbox: [W, S, E, N],       // the served region: every cell in it is assigned once
      halo_m: 400,              // how far beyond its border an area sees traffic
      areas: { a1: ["gcpuu", ...], ... },
      security: { certs: "certs" },   // optional: mutual TLS + ACL (docs/security.md)
      airspace: "airspace.geojson",   // optional: the region's airspace (aatc.service.airspace)
      store: "out/store",             // optional: the planners' patch store
    }

With ``security`` (the folder of ``aatc certs``, relative to the config file)
every router listens on ``tls/`` (a ``tcp/`` endpoint of ``routers`` is taken as
``tls/`` on the same address) with its certificate and the ACL, and every node
connects with its own identity.

The routers serve the assignment table on ``aatc/assign/table``; every other
node fetches it from there (``fetch_table``).  ``ClusterLauncher`` starts
every node as its own process (``aatc cluster up``), logs under one folder,
and records their pids in ``<logs>/cluster.json`` for ``down`` and ``status``.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import zenoh

from aatc.config import ConfigError, merge_maps, read_json, read_json5, zenoh_config
from aatc.geo.areas import AssignmentError, AssignmentTable
from aatc.nodes.endpoints import names_of, parse_endpoints, router_name
from aatc.progress import Progress
from aatc.security.runtime import ClusterSecurity
from aatc.service.airspace import (
    AirspaceError,
    AreaAirspace,
    DeploymentAirspace,
    area_airspace,
    region_fence,
)
from aatc.service.environment import GRID_MAX_SIDE_M, GRID_PADDING_M
from aatc.wire import keys

if TYPE_CHECKING:
    from aatc.planning.precompute import PrecomputeResult

__all__ = [
    "AssignmentServer",
    "ClusterConfig",
    "ClusterLauncher",
    "fetch_table",
    "member_extra",
    "prepare_store",
]

DEFAULT_CONFIG = "deploy/cluster.local.json5"
_KEYS = {
    "routers", "frontends", "planners", "store", "lease_ms", "precision", "bbox", "halo_m", "areas",
    "security", "airspace",
}  # fmt: skip


@dataclass(frozen=True)
class ClusterConfig:
    path: str
    routers: tuple[str, ...]
    frontends: tuple[str, ...]
    planners: tuple[str, ...]
    lease_ms: int
    table: AssignmentTable
    #: The planners' patch store (``aatc precompute``), if any.
    store: str | None = None
    #: Mutual TLS and access control (``security: {certs: DIR}``), if any.
    security: ClusterSecurity | None = None
    #: The region's airspace file (``airspace``, relative to the config file), if any: each
    #: area then plans by its own share of it, not by a posted scenario's zones.
    airspace: str | None = None

    def router_name(self, index: int) -> str:
        """Router ``index``'s name: its identity, log and process name."""
        return router_name(index)

    def backend_names(self) -> list[str]:
        """Every area member's name, as the launcher and compose name them."""
        return [f"{a}-{s}" for a in self.table.areas for s in ("a", "b")]

    def client_extra(self, role: str, name: str) -> dict[str, Any]:
        """The Zenoh ``extra`` layer of node ``name``: its lease and, if secured, its identity."""
        sec = self.security.client_extra(role, name) if self.security else None
        return merge_maps(member_extra(self.lease_ms), sec)

    def router_extra(self, index: int) -> dict[str, Any]:
        sec = self.security.router_extra(self.router_name(index)) if self.security else None
        return merge_maps(member_extra(self.lease_ms), sec)

    def operator_config(self) -> Any:
        """A Zenoh client config for the cluster tools (an operator identity if secured)."""
        extra = self.security.operator_extra() if self.security else None
        return zenoh_config("client", connect=list(self.routers), extra=extra)

    def load_airspace(self) -> DeploymentAirspace | None:
        """The region's airspace, read and checked against the region (None: no
        ``airspace``, the areas plan by the posted scenario's zones)."""
        if self.airspace is None:
            return None
        doc = read_json(self.airspace, f"the airspace of {self.path}")
        try:
            airspace = DeploymentAirspace.parse(doc, self.airspace)
            airspace.check_covers(self.table.bbox)
        except AirspaceError as exc:
            raise ConfigError(str(exc)) from None
        return airspace

    def area_airspace(self, area: str, airspace: DeploymentAirspace) -> AreaAirspace:
        """Area ``area``'s share of ``airspace``: its zones within the halo and the grid's
        padding of its cells, in its own frame."""
        try:
            return area_airspace(
                airspace, self.table, area, self.table.halo_m + GRID_PADDING_M, GRID_MAX_SIDE_M
            )
        except AirspaceError as exc:
            raise ConfigError(f"{self.path}: {exc}") from None

    def check_identities(self) -> None:
        """Raise (naming the first missing one) unless every node has its identity."""
        if self.security is None:
            return
        for i in range(len(self.routers)):
            self.security.identity("router", self.router_name(i))
        for role, names in (
            ("frontend", self.frontends),
            ("backend", self.backend_names()),
            ("planner", self.planners),
        ):
            for name in names:
                self.security.identity(role, name)
        self.security.operator()

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ClusterConfig:
        doc = read_json5(path, "the cluster config")
        return cls.from_dict(doc, str(path), Path(path).resolve().parent)

    @classmethod
    def from_dict(
        cls, doc: Any, where: str = "cluster config", base_dir: Path | None = None
    ) -> ClusterConfig:
        """``base_dir``: what a relative ``security.certs`` is relative to (default: cwd)."""
        if not isinstance(doc, Mapping):
            raise ConfigError(f"{where}: must hold an object")
        unknown = sorted(set(doc) - _KEYS)
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}")
        for key in ("routers", "areas", "precision", "bbox"):
            if key not in doc:
                raise ConfigError(f"{where}: missing {key}")

        def names(key: str, default: tuple[str, ...]) -> tuple[str, ...]:
            return names_of(doc, key, default, where)

        routers, security = parse_endpoints(doc, where, base_dir)
        lease = doc.get("lease_ms", 500)
        if not isinstance(lease, int) or isinstance(lease, bool) or not 100 <= lease <= 60_000:
            raise ConfigError(f"{where}: lease_ms must be a whole number 100..60000, got {lease!r}")
        try:
            table = AssignmentTable.build(
                doc["precision"], doc["bbox"], doc["areas"], float(doc.get("halo_m", 400)), where
            )
        except (AssignmentError, TypeError) as exc:
            raise ConfigError(str(exc)) from None
        store = doc.get("store")
        if store is not None and (not isinstance(store, str) or not store):
            raise ConfigError(f"{where}: store must be a directory path, got {store!r}")
        airspace = doc.get("airspace")
        if airspace is not None:
            if not isinstance(airspace, str) or not airspace:
                raise ConfigError(f"{where}: airspace must be a file path, got {airspace!r}")
            airspace = str((base_dir or Path.cwd()) / airspace)
        return cls(
            where,
            routers,
            names("frontends", ("fe-1",)),
            names("planners", ()),
            lease,
            table,
            store,
            security,
            airspace,
        )


def member_extra(lease_ms: int) -> dict[str, Any]:
    """Zenoh config of a watched process: its own lease, so a frozen one is noticed fast."""
    return {"transport": {"link": {"tx": {"lease": lease_ms, "keep_alive": 4}}}}


class AssignmentServer:
    """Serve the assignment table on ``aatc/assign/table`` (hosted by each router)."""

    def __init__(self, session: zenoh.Session, table: AssignmentTable) -> None:
        self._payload = json.dumps(table.to_dict()).encode()
        self._q = session.declare_queryable(keys.ASSIGN_TABLE, self._on_query, complete=True)

    def _on_query(self, query: zenoh.Query) -> None:
        # Answering from the callback is safe here: a reply is a local send, no wait.
        with query:
            query.reply(query.key_expr, self._payload)

    def close(self) -> None:
        self._q.undeclare()


def fetch_table(session: zenoh.Session, timeout_s: float = 10.0) -> AssignmentTable:
    """The live assignment table, from the routers (retried until ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    last = "no router answered"
    while time.monotonic() < deadline:
        for reply in session.get(keys.ASSIGN_TABLE, timeout=2.0):
            if reply.ok is None:
                continue
            try:
                doc = json.loads(reply.ok.payload.to_bytes())
                return AssignmentTable.from_dict(doc, f"{keys.ASSIGN_TABLE} reply")
            except (ValueError, AssignmentError) as exc:
                last = str(exc)
        time.sleep(0.2)
    raise ConfigError(f"cannot read the assignment table from {keys.ASSIGN_TABLE}: {last}")


# --- the launcher ------------------------------------------------------------------------


@dataclass
class Proc:
    name: str
    role: str
    argv: list[str]
    pid: int = 0


def prepare_store(
    cfg: ClusterConfig, progress: TextIO | None = sys.stderr, workers: int = 1
) -> PrecomputeResult:
    """Precompute the planners' store (``cfg.store``) from the region's airspace plus the
    fence round the region, over the region: the first run computes every patch
    (progress on ``progress``), a later one only what changed (the store keeps finished
    patches).  ``aatc cluster up`` and compose's one-shot ``precompute`` service
    (``aatc cluster store``) both call it."""
    if cfg.store is None or cfg.airspace is None:
        missing = " and ".join(
            k for k, v in (("airspace", cfg.airspace), ("store", cfg.store)) if v is None
        )
        raise ConfigError(
            f"{cfg.path}: names no {missing}: a store is made from the region's airspace "
            "(or by aatc precompute --nfz FILE --bbox ... --store DIR)"
        )
    import shapely

    from aatc.planning.nfzset import NfzError, load_nfz_file
    from aatc.planning.patches import PatchParams
    from aatc.planning.precompute import precompute

    cfg.load_airspace()  # a bad file, or one that misses the region: its own error
    try:
        zones = load_nfz_file(cfg.airspace)
    except NfzError as exc:
        raise ConfigError(f"{cfg.path}: {exc}") from None
    # The fence round the region too: no replica route detours out of it.
    zones += [shapely.Polygon(z.exterior) for z in region_fence(cfg.table)]
    return precompute(
        cfg.store, cfg.table.bbox, zones, PatchParams(), workers=workers, progress=progress
    )


class ClusterLauncher:
    """Start, stop and inspect a local cluster: each node its own process."""

    def __init__(self, config_path: str, logs: str | os.PathLike[str]) -> None:
        self.config_path = str(config_path)
        self.config = ClusterConfig.load(config_path)
        self.logs = Path(logs)
        self.state_file = self.logs / "cluster.json"

    def plan(self) -> list[Proc]:
        """Every process of the cluster, in start order."""
        aatc = [sys.executable, "-m", "aatc", "node"]
        cfg = ["--config", self.config_path]
        procs = [
            Proc(f"router-{i + 1}", "router", [*aatc, "router", *cfg, "--index", str(i)])
            for i in range(len(self.config.routers))
        ]
        for area in self.config.table.areas:
            for role, suffix in (("active", "a"), ("backup", "b")):
                name = f"{area}-{suffix}"
                procs.append(
                    Proc(
                        name,
                        f"backend:{area}:{role}",
                        [*aatc, "backend", *cfg, "--area", area, "--role", role, "--node", name],
                    )
                )
        for fe in self.config.frontends:
            procs.append(Proc(fe, "frontend", [*aatc, "frontend", *cfg, "--node", fe]))
        store = ["--store", self.config.store] if self.config.store else []
        for pl in self.config.planners:
            sec = self.config.security
            # The planner reads a plain Zenoh config: its identity's ready file.
            zconf = ["--config", str(sec.zenoh_file("planner", pl))] if sec else []
            procs.append(
                Proc(
                    pl,
                    "planner",
                    [*aatc, "planner", *self._connect_args(), *zconf, *store, "--node", pl],
                )
            )
        return procs

    def prepare_store(self, progress: TextIO | None = sys.stderr) -> PrecomputeResult | None:
        """The planners' store from the region's airspace (``prepare_store``), if the
        config names both an airspace and a store; None otherwise."""
        cfg = self.config
        if cfg.store is None or cfg.airspace is None:
            return None
        return prepare_store(cfg, progress)

    def _connect_args(self) -> list[str]:
        out = []
        for r in self.config.routers:
            out += ["--connect", r]
        return out

    def up(self, wait_s: float = 60.0, progress: Progress | None = None) -> list[Proc]:
        """Start every process, then wait until every node is up; ``progress`` is told of
        the processes started, then of the nodes ready."""
        if self.state_file.exists() and any(_alive(p["pid"]) for p in self._state()):
            raise ConfigError(
                f"a cluster is already running from {self.state_file}: `aatc cluster down` first"
            )
        self.config.check_identities()
        self.logs.mkdir(parents=True, exist_ok=True)
        procs = self.plan()
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        for i, p in enumerate(procs):
            log = open(self.logs / f"{p.name}.log", "ab")  # noqa: SIM115 (the child owns it)
            child = subprocess.Popen(
                p.argv, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
            )
            log.close()
            p.pid = child.pid
            if progress is not None:
                progress.update(i + 1, len(procs), extra=f"started {p.name}")
            if p.role == "router" and i == len(self.config.routers) - 1:
                # Clients give up at once on a router that is not there yet (exit on
                # failure), and a router's start (TLS, a large ACL) takes a while on a
                # loaded machine: wait until every router accepts connections.
                self._wait_routers_listening(procs[: i + 1], wait_s)
            if p.role.endswith(":active"):
                time.sleep(0.3)  # the active first, so that its pair's backup finds it
        self._save(procs)
        self.wait_ready(wait_s, progress)
        return procs

    def _wait_routers_listening(self, routers: list[Proc], wait_s: float) -> None:
        deadline = time.monotonic() + wait_s
        for proc, endpoint in zip(routers, self.config.routers, strict=True):
            host, _, port = endpoint.partition("/")[2].rpartition(":")
            while True:
                try:
                    with socket.create_connection((host.strip("[]"), int(port)), timeout=0.5):
                        break
                except OSError:
                    pass
                if not _alive(proc.pid):
                    raise ConfigError(
                        f"router {proc.name} exited at start (see {self.logs / proc.name}.log)"
                    )
                if time.monotonic() > deadline:
                    raise ConfigError(f"router {proc.name} does not listen on {endpoint}")
                time.sleep(0.1)

    def wait_ready(self, wait_s: float, progress: Progress | None = None) -> None:
        """Until every node's liveliness token is up (or raise, naming the missing ones)."""
        deadline = time.monotonic() + wait_s
        want = {f"fe:{fe}" for fe in self.config.frontends}
        want |= {f"planner:{pl}" for pl in self.config.planners}
        # Every member of every pair, not just the actives: an environment loaded
        # before a backup is up would reach the active alone.
        want |= {f"member:{p.name}" for p in self.plan() if p.role.startswith("backend:")}
        config = self.config.operator_config()
        missing = want
        session = None
        while session is None:
            try:
                session = zenoh.open(config)
            except Exception as exc:  # the routers are still starting
                if time.monotonic() > deadline:
                    raise ConfigError(f"no cluster router is reachable: {exc}") from None
                time.sleep(0.3)
        with session as s:
            while time.monotonic() < deadline:
                seen = set()
                for reply in s.liveliness().get("aatc/alive/**", timeout=2.0):
                    if reply.ok is None:
                        continue
                    key = str(reply.ok.key_expr)
                    fe = keys.parse_alive_fe(key)
                    if fe:
                        seen.add(f"fe:{fe}")
                    if key.startswith(keys.PREFIX + "/alive/planner/"):
                        seen.add("planner:" + key.rsplit("/", 1)[-1])
                    member = keys.parse_alive_area(key)
                    if member:
                        seen.add(f"member:{member[1]}")
                missing = want - seen
                if progress is not None:
                    progress.update(len(want) - len(missing), len(want), extra="nodes ready")
                if not missing:
                    return
                dead = [p["name"] for p in self._state() if not _alive(p["pid"])]
                if dead:
                    raise ConfigError(
                        f"cluster node(s) exited at start: {', '.join(dead)} "
                        f"(see {self.logs}/<name>.log)"
                    )
                time.sleep(0.3)
        raise ConfigError(f"cluster not ready after {wait_s:g} s: missing {sorted(missing)}")

    def down(self) -> int:
        procs = self._state()
        for p in procs:
            _signal(p["pid"], signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and any(_alive(p["pid"]) for p in procs):
            time.sleep(0.1)
        for p in procs:
            _signal(p["pid"], signal.SIGKILL)
        if self.state_file.exists():
            self.state_file.unlink()
        return len(procs)

    def status(self) -> list[dict[str, Any]]:
        return [{**p, "alive": _alive(p["pid"])} for p in self._state()]

    def pid_of(self, name: str) -> int:
        for p in self._state():
            if p["name"] == name:
                return int(p["pid"])
        raise KeyError(name)

    def restart(self, name: str) -> int:
        """Start node ``name`` again (after a drill killed it); returns its new pid."""
        procs = self._state()
        for p in procs:
            if p["name"] == name:
                log = open(self.logs / f"{name}.log", "ab")  # noqa: SIM115
                child = subprocess.Popen(
                    p["argv"],
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    env={**os.environ, "PYTHONUNBUFFERED": "1"},
                    start_new_session=True,
                )
                log.close()
                p["pid"] = child.pid
                self.state_file.write_text(json.dumps(procs, indent=1))
                return child.pid
        raise KeyError(name)

    def _save(self, procs: list[Proc]) -> None:
        doc = [{"name": p.name, "role": p.role, "argv": p.argv, "pid": p.pid} for p in procs]
        self.state_file.write_text(json.dumps(doc, indent=1))

    def _state(self) -> list[dict[str, Any]]:
        if not self.state_file.exists():
            return []
        return list(json.loads(self.state_file.read_text()))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # A zombie (exited, not yet reaped by its parent) counts as dead.
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ")[-1][:1] != "Z"
    except OSError:
        return False


def _signal(pid: int, sig: int) -> None:
    try:
        os.killpg(pid, sig)
    except (ProcessLookupError, PermissionError):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, sig)
