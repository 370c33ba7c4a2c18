"""Failover drills: fly a scenario against a fresh local cluster while doing one fault.

``aatc drill NAME [--config deploy/cluster.local.json5] [--scenario ...]``

Each drill starts the cluster (``ClusterLauncher``, one process per node),
flies the scenario through it with the lockstep bench, and does its fault
once the service has commanded ``FAULT_TICK`` ticks.  A watcher session
records, on the wall clock: the fault, the liveliness change that reveals
it (detection), and the first command batch after it from the affected
area at a new term, or the next tick (resumption).  The report lists
commands missed per drone (from the bench), the longest run of consecutive
missed ticks, losses of separation, and whether the drill passed the
targets of ``docs/cluster.md``: no drone more than one tick without a valid
command (none at all for ``kill-active``) and no loss of separation.
"""

from __future__ import annotations

import itertools
import os
import signal
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from aatc.config import ConfigError, zenoh_config
from aatc.harness.lockstep import fly_zenoh
from aatc.nodes.cluster import ClusterLauncher
from aatc.progress import Progress
from aatc.scenario.io import load_scenario
from aatc.wire import keys
from aatc.wire.cluster import CommandBatchMsg
from aatc.wire.messages import WireError

__all__ = [
    "DRILLS",
    "FAULT_TICK",
    "SHORT_AFTER_FAULT_S",
    "Drill",
    "fly_with_fault",
    "format_report",
    "run_drill",
]

#: The fault happens once this many ticks have been commanded.
FAULT_TICK = 40.0
STOP_S = 5.0
#: A short drill flies this many simulated seconds after its fault is done (and a
#: restarted member is back), then ends the flight: long enough for detection, the
#: takeover, the first commands at the new term and half a minute of normal service, without
#: flying the rest of a long scenario whose outcome the fault no longer touches.  The
#: tests use it; ``aatc cluster drill`` flies the whole scenario unless told otherwise.
SHORT_AFTER_FAULT_S = 30.0
#: How long a drill waits for a restarted member's token before it ends the flight.
REJOIN_WAIT_S = 60.0


@dataclass(frozen=True)
class Drill:
    description: str
    #: Largest run of consecutive ticks a drone may go without a command.
    max_missed_run: int
    #: The cluster keeps serving every area (False: one area is meant to go down).
    degraded: bool = False


DRILLS: dict[str, Drill] = {
    "kill-active": Drill("kill -9 the active member of the busiest area pair", 0),
    "stop-active": Drill(
        f"SIGSTOP the active of the busiest pair for {STOP_S:g} s, then SIGCONT", 1
    ),
    "kill-router": Drill("kill -9 the first router", 1),
    "kill-frontend": Drill("kill -9 the first frontend", 1),
    "kill-backup-then-active": Drill(
        "kill -9 the backup of the busiest pair, then its active 5 ticks later", 1, True
    ),
    "kill-planner": Drill(
        "kill -9 a planner replica while drones ask for their routes before leaving", 1
    ),
}


class _Watcher:
    """Wall-clock times of liveliness changes and command batches, per area."""

    def __init__(self, endpoints: list[str], config: zenoh.Config | None = None) -> None:
        self.session = zenoh.open(config or zenoh_config("client", connect=endpoints))
        self.t0 = time.monotonic()
        self.lock = threading.Lock()
        self.alive_events: list[tuple[float, str, str]] = []  # (wall, PUT/DELETE, key)
        self.batches: list[tuple[float, str, int, float, int]] = []  # wall, area, term, t, n
        # history=True: the tokens alive at the start arrive as PUTs too, so the events
        # alone tell who holds which role now.  (A one-off liveliness get beside this
        # subscriber came back empty now and then, though the router held the tokens.)
        self._subs = [
            self.session.liveliness().declare_subscriber(
                "aatc/alive/**", self._on_alive, history=True
            ),
            self.session.declare_subscriber(keys.AREA_CMD_ALL, self._on_cmd),
        ]

    def now(self) -> float:
        return time.monotonic() - self.t0

    def _on_alive(self, sample: zenoh.Sample) -> None:
        kind = "PUT" if sample.kind == zenoh.SampleKind.PUT else "DELETE"
        with self.lock:
            self.alive_events.append((self.now(), kind, str(sample.key_expr)))

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        try:
            msg = CommandBatchMsg.decode(sample.payload.to_bytes())
        except WireError:
            return
        with self.lock:
            self.batches.append((self.now(), msg.area, msg.term, msg.t, len(msg.uids)))

    def roles(self, area: str) -> dict[str, str]:
        """{node: "active" | "backup"} of ``area``'s members alive now."""
        with self.lock:
            events = list(self.alive_events)
        return roles_from_events(events, area)

    def last_tick(self) -> float:
        with self.lock:
            return max((b[3] for b in self.batches), default=0.0)

    def busiest_area(self) -> str:
        with self.lock:
            recent = self.batches[-20:]
        counts: dict[str, int] = defaultdict(int)
        for b in recent:
            counts[b[1]] += b[4]
        return max(counts, key=lambda a: counts[a]) if counts else ""

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


def run_drill(
    name: str,
    config_path: str,
    scenario_path: str,
    logs: str | os.PathLike[str] | None = None,
    progress: Progress | None = None,
    after_fault_s: float | None = None,
) -> dict[str, Any]:
    """Start the cluster of ``config_path``, fly ``scenario_path`` with the fault ``name``
    and stop it; ``progress`` is told of the start and of the ticks commanded.
    ``after_fault_s``: end the flight that many simulated seconds after the fault (None:
    fly the whole scenario)."""
    drill = DRILLS[name]
    logs = Path(logs or tempfile.mkdtemp(prefix=f"aatc-drill-{name}-"))
    launcher = ClusterLauncher(config_path, logs)
    if name == "kill-planner" and (len(launcher.config.planners) < 2 or not launcher.config.store):
        raise ConfigError(
            f"{config_path}: the kill-planner drill needs at least 2 planners and a store "
            "(aatc precompute) in the config"
        )
    scenario = load_scenario(scenario_path)
    launcher.up(progress=progress)
    routers = list(launcher.config.routers)
    # A secured cluster (``security`` in its config) admits the drill as its operator.
    sec = launcher.config.security
    op_file = str(sec.zenoh_file("operator", sec.operator().name)) if sec else None
    routes = _RouteStream(routers, scenario, op_file) if name == "kill-planner" else None
    watcher = _Watcher(routers, launcher.config.operator_config())
    fault: dict[str, Any] = {}
    try:
        flight = _Flight(scenario, routers, op_file)

        def show(what: str) -> None:
            if progress is not None:
                progress.status(f"drill {name}: tick {watcher.last_tick()} commanded; {what}")

        while flight.is_alive() and watcher.last_tick() < FAULT_TICK:
            show(f"the fault comes at tick {FAULT_TICK}")
            time.sleep(0.02)
        if flight.is_alive():
            fault = _do_fault(name, launcher, watcher, routes)
            if "restarted_s" in fault:
                _wait_for_rejoin(watcher, fault, flight)
            if after_fault_s is not None:
                flight.end_after(watcher.last_tick(), after_fault_s)
        while flight.is_alive():
            show(f"{name} done, flying on")
            flight.join(0.2)
        if progress is not None:
            progress.close()
        if routes is not None:
            fault["routes"] = routes.stop()
        return _report(name, drill, scenario_path, flight.run(name), fault, watcher, logs)
    finally:
        if routes is not None and not routes.stopped:
            routes.stop()
        watcher.close()
        launcher.down()


def fly_with_fault(
    name: str,
    drill: Drill,
    scenario_path: str,
    endpoints: list[str],
    action: Callable[[dict[str, Any]], None],
    logs: str = "-",
    config_file: str | None = None,
    after_fault_s: float | None = None,
) -> dict[str, Any]:
    """A drill against a cluster someone else runs (e.g. containers: ``tests/compose``).

    Flies ``scenario_path`` through the routers at ``endpoints`` and, once
    ``FAULT_TICK`` ticks are commanded, calls ``action(fault)`` with ``fault``
    holding the busiest ``area`` and its current ``active`` and ``backup``
    (from the live tokens); the action does the fault (``docker kill`` ...),
    sets ``fault["target"]`` and returns.  The report is ``run_drill``'s.
    ``config_file``: the Zenoh config of both sessions (an operator's identity on a
    secured cluster).  ``after_fault_s``: as ``run_drill``'s, counted from the action's
    return.
    """
    scenario = load_scenario(scenario_path)
    watcher = _Watcher(
        endpoints, zenoh_config("client", connect=endpoints, config_file=config_file)
    )
    fault: dict[str, Any] = {}
    try:
        flight = _Flight(scenario, endpoints, config_file)
        while flight.is_alive() and watcher.last_tick() < FAULT_TICK:
            time.sleep(0.02)
        if flight.is_alive():
            area = watcher.busiest_area()
            roles = {role: node for node, role in watcher.roles(area).items()}
            fault.update(area=area, at_tick=watcher.last_tick(), wall_s=watcher.now())
            fault.update(active=roles.get("active", ""), backup=roles.get("backup", ""))
            action(fault)
            if after_fault_s is not None:
                flight.end_after(watcher.last_tick(), after_fault_s)
        flight.join()
        return _report(name, drill, scenario_path, flight.run(name), fault, watcher, Path(logs))
    finally:
        watcher.close()


class _Flight:
    """The drill's lockstep flight, in a thread of its own while the drill does its fault."""

    def __init__(self, scenario: Any, endpoints: list[str], config_file: str | None) -> None:
        self._end_t = float("inf")
        self._result: dict[str, Any] = {}
        self._thread = threading.Thread(
            target=self._fly, args=(scenario, endpoints, config_file), name="drill-bench",
            daemon=True,
        )  # fmt: skip
        self._thread.start()

    def _fly(self, scenario: Any, endpoints: list[str], config_file: str | None) -> None:
        try:
            self._result["run"] = fly_zenoh(
                scenario, endpoints, config_file=config_file, stop=lambda t: t >= self._end_t
            )
        except Exception as exc:  # reported by run(), not raised from a thread
            self._result["error"] = f"{type(exc).__name__}: {exc}"

    def end_after(self, tick_t: float, after_s: float) -> None:
        """End the flight ``after_s`` simulated seconds after tick ``tick_t``."""
        self._end_t = tick_t + after_s

    def is_alive(self) -> bool:
        return self._thread.is_alive()

    def join(self, timeout_s: float | None = None) -> None:
        self._thread.join(timeout_s)

    def run(self, drill: str) -> Any:
        """The flown ``ScenarioRun`` (after ``join``); the bench's failure raised."""
        if "error" in self._result:
            raise RuntimeError(f"drill {drill}: the bench failed: {self._result['error']}")
        return self._result["run"]


def _wait_for_rejoin(watcher: _Watcher, fault: dict[str, Any], flight: _Flight) -> None:
    """Until the restarted member's token is seen (or ``REJOIN_WAIT_S``), while the flight
    goes on: a short drill must not end before the rejoin it checks has happened."""
    deadline = time.monotonic() + REJOIN_WAIT_S
    while flight.is_alive() and time.monotonic() < deadline:
        with watcher.lock:
            back = any(
                kind == "PUT" and w >= fault["restarted_s"]
                and (parsed := keys.parse_alive_area(key)) and parsed[1] == fault["target"]
                for w, kind, key in watcher.alive_events
            )  # fmt: skip
        if back:
            return
        time.sleep(0.1)


def _do_fault(
    name: str, launcher: ClusterLauncher, watcher: _Watcher, routes: _RouteStream | None
) -> dict[str, Any]:
    area = watcher.busiest_area() or launcher.config.table.areas[0]
    fault: dict[str, Any] = {"area": area, "at_tick": watcher.last_tick()}

    def kill(node: str) -> None:
        os.kill(launcher.pid_of(node), signal.SIGKILL)

    active, backup = _pair(area, watcher, launcher)
    fault["wall_s"] = watcher.now()
    if name == "kill-active":
        fault["target"] = active
        kill(active)
        # A restarted member rejoins as backup and catches up.
        time.sleep(3.0)
        launcher.restart(active)
        fault["restarted_s"] = watcher.now()
    elif name == "stop-active":
        fault["target"] = active
        pid = launcher.pid_of(active)
        os.kill(pid, signal.SIGSTOP)
        time.sleep(STOP_S)
        os.kill(pid, signal.SIGCONT)
        fault["resumed_process_s"] = watcher.now()
    elif name == "kill-router":
        fault["target"] = "router-1"
        kill("router-1")
    elif name == "kill-frontend":
        fault["target"] = launcher.config.frontends[0]
        kill(launcher.config.frontends[0])
    elif name == "kill-planner":
        assert routes is not None
        fault["area"] = "-"
        routes.wait_for(20)
        # The replica that has been answering: killing an idle one would prove nothing.
        with routes.lock:
            busiest = max(routes.by_node, key=routes.by_node.__getitem__, default="")
        fault["target"] = (
            busiest if busiest in launcher.config.planners else launcher.config.planners[0]
        )
        fault["wall_s"] = watcher.now()
        kill(fault["target"])
        routes.wait_for(routes.count() + 40)
    elif name == "kill-backup-then-active":
        fault["target"] = f"{backup}, then {active}"
        kill(backup)
        start = watcher.last_tick()
        while watcher.last_tick() < start + 5:
            time.sleep(0.02)
        fault["second_wall_s"] = watcher.now()
        kill(active)
    return fault


class _RouteStream:
    """Drones asking the planner replicas for their routes, one after another, until stopped."""

    def __init__(self, endpoints: list[str], scenario: Any, config_file: str | None) -> None:
        from aatc.client.core import Client

        self.client = Client(endpoints, config_file)
        self.missions = [[(w.lng, w.lat, w.alt) for w in d.waypoints] for d in scenario.drones]
        self.lock = threading.Lock()
        self.answered = 0
        self.after_fault = 0
        self.fault_at: float | None = None
        self.errors: list[str] = []
        self.max_ms = 0.0
        self.by_node: dict[str, int] = defaultdict(int)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="drill-routes", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from aatc.client.planner import request_route

        i = 0
        while not self._stop.is_set():
            wps = self.missions[i % len(self.missions)]
            i += 1
            t0 = time.monotonic()
            try:
                rep = request_route(self.client, wps, uid=f"drill-{i}", timeout_s=10.0)
                ok = rep.status == "ok"
                why = f"{rep.status}: {rep.message}"
            except Exception as exc:  # a refused or unanswered request: counted
                ok, why, rep = False, f"{type(exc).__name__}: {exc}", None
            ms = (time.monotonic() - t0) * 1000
            with self.lock:
                if ok and rep is not None:
                    self.answered += 1
                    self.by_node[rep.node] += 1
                    if self.fault_at is not None:
                        self.after_fault += 1
                else:
                    self.errors.append(why)
                self.max_ms = max(self.max_ms, ms)

    def count(self) -> int:
        with self.lock:
            return self.answered + len(self.errors)

    def wait_for(self, n: int, timeout_s: float = 120.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.count() < n and time.monotonic() < deadline:
            time.sleep(0.01)
        with self.lock:
            if self.fault_at is None:
                self.fault_at = time.monotonic()

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def stop(self) -> dict[str, Any]:
        self._stop.set()
        self._thread.join(15.0)
        self.client.close()
        with self.lock:
            return {
                "answered": self.answered,
                "failed": len(self.errors),
                "after_fault": self.after_fault,
                "max_ms": self.max_ms,
                "by_node": dict(self.by_node),
                "errors": self.errors[:10],
            }


def roles_from_events(events: list[tuple[float, str, str]], area: str) -> dict[str, str]:
    """{node: role} of ``area`` after the liveliness ``events`` (wall, PUT/DELETE, key).

    A member that changes role holds its new token before it drops the old one
    (``backend.py``), so the latest PUT names its role; a DELETE of a token it no
    longer holds must not erase the newer one.
    """
    # node -> {(role, term): wall of its PUT}: a token is one role at one term.
    held: dict[str, dict[tuple[str, int], float]] = defaultdict(dict)
    for wall, kind, key in events:
        parsed = keys.parse_alive_area(key)
        if parsed and parsed[0] == area:
            node, token = parsed[1], (parsed[2], parsed[3])
            if kind == "PUT":
                held[node][token] = wall
            else:
                held[node].pop(token, None)
    return {node: max(t, key=t.__getitem__)[0] for node, t in held.items() if t}


def _pair(area: str, watcher: _Watcher, launcher: ClusterLauncher) -> tuple[str, str]:
    """(active, backup) node names of ``area`` now, from the liveliness tokens."""
    roles = watcher.roles(area)
    # Before the members' tokens reach the watcher, fall back on the launch roles.
    active = next((n for n, r in roles.items() if r == "active"), f"{area}-a")
    fallback = f"{area}-b" if active != f"{area}-b" else f"{area}-a"
    backup = next((n for n, r in roles.items() if r == "backup"), fallback)
    return active, backup


def _report(
    name: str,
    drill: Drill,
    scenario_path: str,
    run: Any,
    fault: dict[str, Any],
    watcher: _Watcher,
    logs: Path,
) -> dict[str, Any]:
    rep = run.report
    missed_by_drone = {
        d["uid"]: d["missed_commands"] for d in rep["drones"] if d["missed_commands"]
    }
    longest = _longest_missed_run(run.log["events"])
    t_fault = fault.get("wall_s")
    detected = resumed = None
    if t_fault is not None:
        with watcher.lock:
            alive = list(watcher.alive_events)
            batches = list(watcher.batches)
        deletes = [w for w, kind, _ in alive if kind == "DELETE" and w >= t_fault]
        if "restarted_s" in fault:
            # The restarted member must come back as a backup, not fight the new active.
            back = [
                parsed
                for w, kind, key in alive
                if kind == "PUT" and w >= fault["restarted_s"]
                and (parsed := keys.parse_alive_area(key)) and parsed[1] == fault["target"]
            ]  # fmt: skip
            fault["rejoined_as"] = back[0][2] if back else None
        detected = round((deletes[0] - t_fault) * 1000, 1) if deletes else None
        area = fault.get("area")
        after = [b for b in batches if b[0] > t_fault]
        # An active's loss is over when its area's batches come at a new term.
        if name in ("kill-active", "stop-active", "kill-backup-then-active") or fault.get(
            "by_term"
        ):
            old_term = max((b[2] for b in batches if b[1] == area and b[0] <= t_fault), default=0)
            new = [b for b in after if b[1] == area and b[2] > old_term]
            resumed = round((new[0][0] - t_fault) * 1000, 1) if new else None
        else:
            resumed = round((after[0][0] - t_fault) * 1000, 1) if after else None
    losses = rep["losses_of_separation"]
    passed = losses == 0 and longest <= drill.max_missed_run and bool(fault)
    if "restarted_s" in fault:
        passed = passed and fault.get("rejoined_as") == "backup"
    if "routes" in fault:
        passed = passed and fault["routes"]["failed"] == 0 and fault["routes"]["after_fault"] > 0
    return {
        "drill": name,
        "description": drill.description,
        "scenario": scenario_path,
        "fault": fault,
        "detected_after_ms": detected,
        "resumed_after_ms": resumed,
        "missed_commands_total": int(sum(missed_by_drone.values())),
        "missed_commands_by_drone": missed_by_drone,
        "longest_missed_run_ticks": longest,
        "missed_at_ticks": sorted(
            {float(e["t"]) for e in run.log["events"] if e.get("type") == "missed_command"}
        ),
        "allowed_missed_run_ticks": drill.max_missed_run,
        "losses_of_separation": losses,
        "nfz_intrusions": rep["nfz_intrusions"],
        "drones_landed": rep["drones_landed"],
        "drones_total": rep["drones_total"],
        "degraded_mode": drill.degraded,
        "passed": passed,
        "logs": str(logs),
    }


def _longest_missed_run(events: list[dict[str, Any]]) -> int:
    """The longest run of consecutive ticks in which one drone got no command."""
    by_drone: dict[str, list[float]] = defaultdict(list)
    for e in events:
        if e.get("type") == "missed_command":
            by_drone[e["uid"]].append(float(e["t"]))
    longest = 0
    for times in by_drone.values():
        times.sort()
        run = 1
        longest = max(longest, 1)
        for a, b in itertools.pairwise(times):
            run = run + 1 if abs(b - a - 1.0) < 1e-6 else 1
            longest = max(longest, run)
    return longest


def format_report(report: dict[str, Any]) -> str:
    f = report["fault"]
    lines = [
        f"== drill {report['drill']}: {report['description']} ==",
        f"scenario: {report['scenario']}",
        f"fault: {f.get('target', '-')} (area {f.get('area', '-')}) at tick "
        f"{f.get('at_tick', '-')}, {f.get('wall_s', 0):.2f} s after the watcher started",
        f"detected after: {report['detected_after_ms']} ms; service resumed after: "
        f"{report['resumed_after_ms']} ms",
        f"missed commands: {report['missed_commands_total']} "
        f"(longest run {report['longest_missed_run_ticks']} tick(s), allowed "
        f"{report['allowed_missed_run_ticks']})",
        f"losses of separation: {report['losses_of_separation']}; NFZ intrusions: "
        f"{report['nfz_intrusions']}; landed {report['drones_landed']}/{report['drones_total']}",
    ]
    if "restarted_s" in f:
        lines.append(f"restarted {f['target']}: rejoined as {f.get('rejoined_as')}")
    if "routes" in f:
        r = f["routes"]
        lines.append(
            f"route requests: {r['answered']} answered, {r['failed']} failed, "
            f"{r['after_fault']} after the fault; slowest {r['max_ms']:.0f} ms; "
            f"answered by {r['by_node']}"
        )
        for why in r["errors"][:3]:
            lines.append(f"  failure: {why}")
    if report["missed_at_ticks"]:
        lines.append(f"ticks with missed commands: {_ranges(report['missed_at_ticks'])}")
    if report["missed_commands_by_drone"]:
        worst = sorted(report["missed_commands_by_drone"].items(), key=lambda kv: -kv[1])[:10]
        lines.append("missed per drone: " + ", ".join(f"{u} {n}" for u, n in worst))
    if report["degraded_mode"]:
        lines.append(
            "degraded mode: the pair is gone; its drones are told to HOLD (hover) with the "
            "reason, and stay there until a member of the pair is back"
        )
    lines.append("PASSED" if report["passed"] else "FAILED")
    return "\n".join(lines)


def _ranges(ticks: list[float]) -> str:
    out: list[list[float]] = []
    for t in ticks:
        if out and abs(t - out[-1][1] - 1.0) < 1e-6:
            out[-1][1] = t
        else:
            out.append([t, t])
    return ", ".join(f"{a:g}" if a == b else f"{a:g}-{b:g}" for a, b in out)
