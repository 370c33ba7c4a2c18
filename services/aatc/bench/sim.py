"""The test bench: a whole scenario in discrete time against a drone service.

Simulated drones obey the drone model (``aatc.drone``), send
telemetry from their start time, follow the service's commands (or their
scripted ``actions`` while one is active), and manned aircraft fly their
tracks.  Every sub-step the bench checks, on continuous motion:

* separation: two drones, or a drone and a manned aircraft, closer than
  ``SEPARATION_M`` centre to centre at any moment -> both drones die (as in
  the 2017 system; a manned aircraft flies on);
* no-fly zones: a drone's body touching an NFZ polygon within the zone's
  altitude band (if it has one) -> an intrusion;
* stuck: a drone that stays within ``stuck_radius_m`` of one point for the
  scenario's ``stuck_timeout_s`` without a scripted action -> stuck, grounded.

The run ends at ``timeLimit`` or when no drone is pending or flying.  The
service is anything with ``register``/``ingest``/``tick``/``drain_events``
(``ServiceLink``): the in-process ``Area`` or, over Zenoh, a client.

``run_scenario`` flies a whole scenario at once.  ``open_bench`` returns the
same bench to drive tick by tick (``start``, ``step`` until it returns False,
``finish``), which is how live mode paces it by wall time; between ticks
``set_external`` hands a drone to an outside controller (a person steering it
in the visualiser): it then flies that direction at full speed within the
drone model, keeps sending telemetry, and ignores the service's commands (a
rogue drone, as far as the service can tell) until it is handed back.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, Protocol

import numpy as np
import shapely
from scipy.spatial import cKDTree

from aatc.constants import DRONE_RADIUS_M, SEPARATION_M, TICK_S
from aatc.drone import clip_speed, closest_approach, link_loss_target, power_w, step
from aatc.geo.bands import zone_bands
from aatc.scenario.local import LocalScenario, waypoints_array
from aatc.scenario.model import Scenario
from aatc.service.types import (
    ROUTE_PENDING,
    CommandBatch,
    CommandKind,
    IngestReport,
    Registration,
    RegistrationResult,
    TelemetryBatch,
)

__all__ = [
    "COMMAND_KIND_NAMES",
    "BenchConfig",
    "DroneState",
    "ScenarioRun",
    "ServiceLink",
    "open_bench",
    "run_scenario",
]


class ServiceLink(Protocol):
    def register(self, reg: Registration) -> RegistrationResult: ...
    def ingest(self, batch: TelemetryBatch) -> IngestReport: ...
    def tick(self, now_s: float) -> CommandBatch: ...
    def drain_events(self) -> list[dict[str, Any]]: ...


class DroneState(IntEnum):
    PENDING = 0
    FLYING = 1
    LANDED = 2
    DEAD = 3
    STUCK = 4
    #: The service found no route at registration: the drone never departed.
    UNROUTED = 5


STATE_NAMES = tuple(s.name.lower() for s in DroneState)
#: Names of the command kinds logged per tick (``cmd_kind`` codes; -1 = none).
COMMAND_KIND_NAMES = tuple(k.name.lower() for k in sorted(CommandKind))
# Plain ints for the per-tick array comparisons (enum attribute access is slow).
_PENDING, _FLYING, _LANDED, _DEAD, _STUCK, _UNROUTED = (int(s) for s in DroneState)


@dataclass(frozen=True)
class BenchConfig:
    #: Physics sub-steps per tick.  Separation is checked on the continuous
    #: motion within each, so five (0.2 s) lose nothing against ten.
    substeps: int = 5
    stuck_radius_m: float = 20.0
    #: Keep every tick's positions for the event log.
    record_frames: bool = True


@dataclass
class ScenarioRun:
    """What a bench run produces: the report (``report``) and the event log entry."""

    report: dict[str, Any]
    log: dict[str, Any]
    events: list[dict[str, Any]] = field(default_factory=list)


def run_scenario(
    scenario: Scenario,
    service: ServiceLink,
    config: BenchConfig | None = None,
    local: LocalScenario | None = None,
) -> ScenarioRun:
    """Fly ``scenario`` against ``service``; see the module docstring."""
    return _Bench(scenario, service, config or BenchConfig(), local).run()


def open_bench(
    scenario: Scenario,
    service: ServiceLink,
    config: BenchConfig | None = None,
    local: LocalScenario | None = None,
) -> _Bench:
    """The bench for ``scenario``, to drive tick by tick (see the module docstring)."""
    return _Bench(scenario, service, config or BenchConfig(), local)


class _Bench:
    def __init__(
        self,
        scenario: Scenario,
        service: ServiceLink,
        config: BenchConfig,
        local: LocalScenario | None,
    ) -> None:
        self.s = scenario
        self.service = service
        self.cfg = config
        self.local = local or LocalScenario.build(scenario)
        self.frame = self.local.frame
        self.uids = [d.uid for d in scenario.drones]
        n = len(self.uids)
        self.index = {u: i for i, u in enumerate(self.uids)}
        self.start_time = np.array([d.start_time_s for d in scenario.drones], float)
        self.goals = self.local.drone_waypoints_m
        self.goal_count = np.array([len(w) for w in self.goals], np.int64)
        self.goal_start = np.concatenate([[0], np.cumsum(self.goal_count)[:-1]]).astype(np.int64)
        self.goal_flat = np.concatenate(self.goals) if n else np.zeros((0, 3))
        self.state = np.full(n, _PENDING, np.int8)
        self.pos = np.array([w[0] for w in self.goals]).reshape(n, 3)
        self.vel = np.zeros((n, 3))
        self.cmd_kind = np.full(n, -1, np.int8)
        self.cmd_vel = np.zeros((n, 3))
        self.cmd_time = np.full(n, -np.inf)
        self.next_goal = np.ones(n, np.int64)
        self.anchor = self.pos.copy()
        self.anchor_t = np.zeros(n)
        self.distance = np.zeros(n)
        self.energy = np.zeros(n)
        self.min_sep = np.full(n, np.inf)
        self.t_start = np.full(n, np.nan)
        self.t_end = np.full(n, np.nan)
        self.in_nfz = np.zeros(n, bool)
        self.intrusions = np.zeros(n, np.int64)
        self.missed = np.zeros(n, np.int64)
        self.reached = np.zeros(n, bool)
        self.dead_reason: list[str | None] = [None] * n
        self.dead_with: list[str | None] = [None] * n
        self.route_status = ["pending"] * n
        self.route_message = [""] * n
        self.route_length = np.zeros(n)
        self.routes: list[list[list[float]]] = [[] for _ in range(n)]
        #: Registered with ``route_pending``: the service holds it until the planner
        #: replicas' route comes (a ``route`` event); not stuck meanwhile.
        self.route_wait = np.zeros(n, bool)
        self.events: list[dict[str, Any]] = []
        self.frames: list[dict[str, Any]] = []
        self.losses = 0
        self.radius = scenario.settings.waypoint_radius_m
        # Zones with an altitude band count only where the band (plus the body) covers the
        # drone (aatc.geo.bands).
        self.nfz_lower, self.nfz_upper = zone_bands(
            self.local.nfz_bands_m, len(self.local.nfz_polygons)
        )
        self.nfz_banded = bool(
            np.isfinite(self.nfz_lower).any() or np.isfinite(self.nfz_upper).any()
        )
        self.nfz_tree = shapely.STRtree(list(self.local.nfz_polygons))
        self._build_actions()
        self._init_control()

    # --- the run -------------------------------------------------------------

    def run(self) -> ScenarioRun:
        self.start()
        while self.step():
            pass
        return self.finish()

    def _init_control(self) -> None:
        """Stepping state and the external-control hook (live mode)."""
        n = len(self.uids)
        #: Drones steered from outside, and the velocity each is told to fly.
        self.external = np.zeros(n, bool)
        self.external_vel = np.zeros((n, 3))
        self.external_by: list[str | None] = [None] * n
        #: The command each drone heard this tick (-1: none) and its velocity.
        self.tick_cmd_kind = np.full(n, -1, np.int8)
        self.tick_cmd_vel = np.zeros((n, 3))
        self.t = 0.0
        self.done = False
        self.last_frame: dict[str, Any] | None = None
        self._wall0 = 0.0

    def start(self) -> None:
        """Frame 0; then ``step`` once per tick."""
        self._wall0 = time.perf_counter()
        self.t = 0.0
        self.done = False
        self._record_frame(0.0)

    def _active(self) -> bool:
        return bool(((self.state == _FLYING) | (self.state == _PENDING)).any())

    def step(self) -> bool:
        """One tick; False once the run is over (time limit, nobody left to fly)."""
        if self.done or self.t >= self.s.time_limit_s:
            self.done = True
            return False
        t = self.t = round(self.t + TICK_S, 9)
        self._spawn(t)
        if not self._active():
            self.done = True
            return False
        mode_move, move_target, silenced = self._active_actions(t)
        self._exchange(t, silenced)
        desired = self._desired_velocity(t, mode_move, move_target, silenced)
        self._fly(t, desired)
        self._check_progress(t, mode_move | silenced | self.external)
        self._record_frame(t)
        for ev in self.service.drain_events():
            self._take_route(t, ev)
            # ``source`` in the log is who emitted the event; a route's own ``source`` (the
            # planner replica that planned it) is kept as ``planner``.
            extra = {"planner": ev["source"]} if ev.get("source") else {}
            self.events.append(self._with_route({**ev, "source": "service", **extra}))
        self._release_grounded(t)
        self.done = not self._active() or t >= self.s.time_limit_s
        return not self.done

    def finish(self) -> ScenarioRun:
        """The report and the log, once ``step`` has returned False (or to stop early)."""
        end_t = self.t
        for i in np.nonzero(self.external)[0]:
            self.set_external(self.uids[i], None)
        flying = self.state == _FLYING
        for i in np.nonzero(flying)[0]:
            self._event(end_t, "timeout", self.uids[i])
        self.t_end[flying] = end_t
        report = self._report(end_t, time.perf_counter() - self._wall0)
        return ScenarioRun(report, self._log(report), self.events)

    def is_flying(self, uid: str) -> bool:
        return self.state[self.index[uid]] == _FLYING

    def set_external(
        self, uid: str, velocity_enu_mps: np.ndarray | None, by: str | None = None
    ) -> None:
        """Steer ``uid`` from outside at ``velocity_enu_mps`` (None hands it back).

        The velocity is what the drone is told to fly; the drone model limits
        it (speed, acceleration) as it does the service's commands.  Taking
        and releasing are logged as ``hijack_start`` / ``hijack_end`` events.
        """
        i = self.index[uid]
        if velocity_enu_mps is None:
            if self.external[i]:
                self.external[i] = False
                self.external_vel[i] = 0.0
                self._event(self.t, "hijack_end", uid, by=self.external_by[i])
                self.external_by[i] = None
            return
        v = np.asarray(velocity_enu_mps, float).reshape(3)
        if not np.isfinite(v).all():
            raise ValueError(f"external velocity for {uid!r} must be finite, got {v.tolist()}")
        v = clip_speed(v)
        if self.external[i] and by != self.external_by[i]:
            # Handed straight from one controller to another: log both ends.
            self.set_external(uid, None)
        if not self.external[i]:
            self.external[i] = True
            self.external_by[i] = by
            self._event(self.t, "hijack_start", uid, by=by)
        self.external_vel[i] = v

    def _release_grounded(self, t: float) -> None:
        """A steered drone that died, landed or got stuck is nobody's any more."""
        gone = np.nonzero(self.external & (self.state != _FLYING))[0]
        for i in gone:
            self.set_external(self.uids[i], None)

    def _take_route(self, t: float, ev: dict[str, Any]) -> None:
        """A ``route_pending`` drone's route (``route`` event), or that there is none."""
        i = self.index.get(ev.get("uid"))  # type: ignore[arg-type]
        if i is None or not self.route_wait[i]:
            return
        if ev.get("type") == "route" and "route" in ev:
            self.route_wait[i] = False
            self.route_status[i] = "ok"
            self.route_length[i] = float(ev.get("length_m", 0.0))
            self.routes[i] = ev["route"]
        elif ev.get("type") == "no_route":
            self.route_wait[i] = False
            self.route_status[i] = str(ev.get("status", "unreachable"))
            self.route_message[i] = str(ev.get("message", ""))
            if self.state[i] == _FLYING:
                self.state[i] = _UNROUTED
                self._event(t, "unroutable", self.uids[i], status=self.route_status[i],
                            message=self.route_message[i])  # fmt: skip

    def _with_route(self, ev: dict[str, Any]) -> dict[str, Any]:
        """A ``replan`` event with the new route's points, when the service has them.

        The in-process ``Area`` answers ``route_of``; a service that puts
        ``route`` in the event itself needs nothing from here.
        """
        if ev.get("type") != "replan" or "route" in ev:
            return ev
        route_of = getattr(self.service, "route_of", None)
        if route_of is None:
            return ev
        try:
            route = route_of(ev["uid"])
        except (KeyError, TypeError):
            return ev
        if route is None:
            return ev
        return {**ev, "route": np.round(route.points_lla, 7).tolist()}

    def _spawn(self, t: float) -> None:
        due = np.nonzero((self.state == _PENDING) & (self.start_time <= t))[0]
        for i in due:  # registration is one request per drone, by nature
            spec = self.s.drones[i]
            res = self.service.register(
                Registration(
                    spec.uid,
                    waypoints_array(spec.waypoints),
                    time_s=t,
                    drone_class=spec.drone_class,
                )
            )
            self.route_status[i] = res.status
            self.route_message[i] = res.message
            if res.routed:
                self.state[i] = _FLYING
                self.t_start[i] = t
                self.anchor_t[i] = t
                self.route_length[i] = res.route_length_m
                self.routes[i] = np.round(res.route, 7).tolist()
                self._event(t, "takeoff", spec.uid, route_length_m=round(res.route_length_m, 1))
            elif res.accepted and res.status == ROUTE_PENDING:
                # Told to HOLD until its route comes from the planner replicas.
                self.state[i] = _FLYING
                self.t_start[i] = t
                self.anchor_t[i] = t
                self.route_wait[i] = True
                self._event(t, "takeoff", spec.uid, route_pending=True)
            else:
                self.state[i] = _UNROUTED
                self._event(t, "unroutable", spec.uid, status=res.status, message=res.message)

    def _exchange(self, t: float, silenced: np.ndarray) -> None:
        """Telemetry from every linked flying drone; its command back."""
        talk = np.nonzero((self.state == _FLYING) & ~silenced)[0]
        if len(talk):
            lla = self.frame.to_lnglatalt(self.pos[talk])
            batch = TelemetryBatch(
                tuple(self.uids[i] for i in talk), np.full(len(talk), t), lla, self.vel[talk]
            )
            rep = self.service.ingest(batch)
            for uid, why in rep.rejected:
                self._event(t, "telemetry_rejected", uid, reason=why)
        cmds = self.service.tick(t)
        got = np.zeros(len(self.uids), bool)
        self.tick_cmd_kind[:] = -1
        self.tick_cmd_vel[:] = 0.0
        if len(cmds):
            idx = np.array([self.index.get(u, -1) for u in cmds.uids], np.int64)
            ok = idx >= 0
            idx, kind, vel = idx[ok], cmds.kind[ok], cmds.vel_enu_mps[ok]
            # A drone whose link is down hears nothing, even if the service talks.
            hear = ~silenced[idx] & (self.state[idx] == _FLYING)
            idx, kind, vel = idx[hear], kind[hear], vel[hear]
            got[idx] = True
            self.tick_cmd_kind[idx] = kind
            self.tick_cmd_vel[idx] = np.where(np.isfinite(vel), vel, 0.0)
            self.cmd_kind[idx] = kind
            self.cmd_vel[idx] = np.where((kind == CommandKind.VELOCITY)[:, None], vel, 0.0)
            self.cmd_time[idx] = t
            # A drone steered from outside ignores the service, LAND included.
            for i in idx[(kind == CommandKind.LAND) & ~self.external[idx]]:
                self._land(t, int(i))
        missed = np.nonzero((self.state == _FLYING) & ~silenced & ~got)[0]
        self.missed[missed] += 1
        for i in missed:
            self._event(t, "missed_command", self.uids[i])

    def _desired_velocity(
        self, t: float, mode_move: np.ndarray, move_target: np.ndarray, silenced: np.ndarray
    ) -> np.ndarray:
        # Without a fresh command a drone keeps its last one for the link-loss
        # hold time, then hovers (the drone contract the service relies on).
        desired = link_loss_target(self.cmd_vel, self.cmd_time, t)
        # A rogue flies straight at its target at full speed, slowing to arrive
        # (within one second's flight of it, the speed is the distance).
        rogue = clip_speed(move_target - self.pos)
        desired = np.where(mode_move[:, None], rogue, desired)
        # Steered from outside (live mode): that velocity, whatever the service says.
        return np.where(self.external[:, None], self.external_vel, desired)

    def _fly(self, t: float, desired: np.ndarray) -> None:
        """Fly every flying drone through one tick of sub-steps, then check it.

        The desired velocities are fixed for the tick, so the sub-step motion
        is integrated first for all drones and the checks then run once over
        the whole tick's trajectory, sub-step by sub-step in time order.
        """
        rows = np.nonzero(self.state == _FLYING)[0]
        if not len(rows):
            return
        sub = self.cfg.substeps
        dt = TICK_S / sub
        n = len(rows)
        traj = np.empty((n, sub + 1, 3))
        vel = np.empty((n, sub, 3))
        acc = np.empty((n, sub, 3))
        traj[:, 0] = p = self.pos[rows]
        v, want = self.vel[rows], desired[rows]
        for k in range(sub):
            p, v, acc[:, k] = step(p, v, want, dt)
            traj[:, k + 1] = p
            vel[:, k] = v
        t0 = t - TICK_S
        # Sub-step at which each drone dies (``sub`` = survives the tick).  Entering a
        # no-fly zone is fatal, as in 2017 ("if any collision check fails, the drone is
        # set as dead"): a drone dead in a zone at sub-step e meets nobody after it.
        entry, zone = self._nfz_entries(rows, traj)
        death = entry.copy()
        hits = self._separation_hits(t0, dt, rows, traj)
        hits += [(int(e), "nfz", int(r), -1, 0.0) for r, e in enumerate(entry) if e < sub]
        # At one sub-step a loss of separation comes before the zone's entry.
        order = {"separation": 0, "manned_separation": 0, "nfz": 1}
        for k, kind, a, b, d in sorted(hits, key=lambda h: (h[0], order[h[1]])):
            if kind == "nfz":
                if death[a] >= k and self.state[rows[a]] == _FLYING:
                    death[a] = k
                    ts = t0 + (k + 1) * dt
                    self._event(ts, "nfz_intrusion", self.uids[rows[a]], zone=zone[a])
                    self.intrusions[rows[a]] += 1
                    self._die(ts, int(rows[a]), "nfz", zone[a], 0.0)
                continue
            if death[a] < k or (kind == "separation" and death[b] < k):
                continue  # already dead before this sub-step
            ts = t0 + (k + 1) * dt
            self.losses += 1
            if kind == "separation":
                for me, other in ((a, b), (b, a)):
                    death[me] = min(death[me], k)
                    self._die(ts, int(rows[me]), kind, self.uids[rows[other]], d)
            else:
                death[a] = min(death[a], k)
                self._die(ts, int(rows[a]), kind, self.local.manned.uids[b], d)
        alive = np.arange(sub)[None, :] <= death[:, None]  # (n, sub) sub-steps flown
        step_len = np.linalg.norm(np.diff(traj, axis=1), axis=2)
        self.distance[rows] += (step_len * alive).sum(axis=1)
        power = power_w(vel.reshape(-1, 3), acc.reshape(-1, 3)).reshape(n, sub)
        self.energy[rows] += (power * alive).sum(axis=1) * dt
        last = np.minimum(death, sub - 1)
        self.pos[rows] = traj[np.arange(n), last + 1]
        self.vel[rows] = np.where((death < sub)[:, None], 0.0, vel[np.arange(n), last])
        self._nearest_neighbours()

    def _separation_hits(
        self, t0: float, dt: float, rows: np.ndarray, traj: np.ndarray
    ) -> list[tuple[int, str, int, int, float]]:
        """Losses of separation over a tick: (sub-step, kind, row a, b, distance).

        Closest approach is exact on the straight motion within each
        sub-step.  Drone pairs come from a k-d tree over the tick's start
        positions, within separation plus both drones' path lengths.
        """
        n, sub = traj.shape[0], traj.shape[1] - 1
        a0, a1 = traj[:, :-1], traj[:, 1:]
        hits: list[tuple[int, str, int, int, float]] = []
        if n >= 2:
            reach = float(np.linalg.norm(a1 - a0, axis=2).sum(axis=1).max())
            pairs = cKDTree(traj[:, 0]).query_pairs(
                SEPARATION_M + 2 * reach + 1e-6, output_type="ndarray"
            )
            if len(pairs):
                i, j = pairs[:, 0], pairs[:, 1]
                _, dmin = closest_approach(a0[i], a1[i], a0[j], a1[j])  # (P, sub)
                np.minimum.at(self.min_sep, rows[i], dmin.min(axis=1))
                np.minimum.at(self.min_sep, rows[j], dmin.min(axis=1))
                pi, ks = np.nonzero(dmin < SEPARATION_M)
                first = np.unique(pi, return_index=True)[1]  # first sub-step per pair
                for q, k in zip(pi[first], ks[first], strict=True):
                    hits.append((int(k), "separation", int(i[q]), int(j[q]), float(dmin[q, k])))
        tracks = self.local.manned
        if len(tracks):
            times = t0 + dt * np.arange(sub + 1)
            mpos, _, air = tracks.state_at(times)  # (sub+1, A, 3), (sub+1, A)
            flying = air[:-1] | air[1:]  # (sub, A)
            if flying.any():
                m0 = np.transpose(mpos[:-1], (1, 0, 2))[None]  # (1, A, sub, 3)
                m1 = np.transpose(mpos[1:], (1, 0, 2))[None]
                _, dmin = closest_approach(a0[:, None], a1[:, None], m0, m1)  # (n, A, sub)
                dmin = np.where(flying.T[None], dmin, np.inf)
                np.minimum.at(self.min_sep, rows, dmin.min(axis=(1, 2)))
                for di, ai in zip(*np.nonzero((dmin < SEPARATION_M).any(axis=2)), strict=True):
                    k = int(np.argmax(dmin[di, ai] < SEPARATION_M))
                    hits.append((k, "manned_separation", int(di), int(ai), float(dmin[di, ai, k])))
        return hits

    def _nearest_neighbours(self) -> None:
        """Nearest other drone at the tick's end, for ``min_separation_m``."""
        rows = np.nonzero(self.state == _FLYING)[0]
        if len(rows) >= 2:
            dist, _ = cKDTree(self.pos[rows]).query(self.pos[rows], k=2)
            np.minimum.at(self.min_sep, rows, dist[:, 1])

    def _die(self, t: float, i: int, reason: str, other: str, d: float) -> None:
        if self.state[i] != _FLYING:
            return
        self.state[i] = _DEAD
        self.t_end[i] = t
        self.dead_reason[i] = reason
        self.dead_with[i] = other
        self._event(t, "dead", self.uids[i], reason=reason, other=other, distance_m=round(d, 2))

    def _nfz_entries(self, rows: np.ndarray, traj: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Per drone of the tick: the sub-step at which its 1 m body first enters a zone
        (the tick's sub-step count if it does not), and that zone's name ("" if none).

        A drone already inside (it started in one, validated scenarios excepted) has not
        entered; it enters again only after leaving."""
        n, sub = traj.shape[0], traj.shape[1] - 1
        entry = np.full(n, sub, np.int64)
        names = [""] * n
        if not self.local.nfz_polygons:
            return entry, names
        pts = traj[:, 1:, :2].reshape(-1, 2)
        pi, zi = self.nfz_tree.query(
            shapely.points(pts), predicate="dwithin", distance=DRONE_RADIUS_M
        )
        if self.nfz_banded:
            alt = traj[:, 1:, 2].reshape(-1)
            hit = (alt[pi] >= self.nfz_lower[zi] - DRONE_RADIUS_M) & (
                alt[pi] <= self.nfz_upper[zi] + DRONE_RADIUS_M
            )
            pi, zi = pi[hit], zi[hit]
        inside = np.zeros(len(pts), dtype=bool)
        inside[pi] = True
        which = np.full(len(pts), -1, np.int64)
        which[pi] = zi
        inside = inside.reshape(n, sub)
        before = np.concatenate([self.in_nfz[rows, None], inside[:, :-1]], axis=1)
        entered = inside & ~before
        has = entered.any(axis=1)
        first = np.argmax(entered, axis=1)
        entry[has] = first[has]
        for r in np.nonzero(has)[0]:  # the few drones that entered a zone this tick
            names[r] = self.local.nfz_names[which.reshape(n, sub)[r, first[r]]]
        # Whether each ends the tick inside a zone, for the next tick's "entered".
        self.in_nfz[rows] = inside[:, -1]
        return entry, names

    def _land(self, t: float, i: int) -> None:
        self.state[i] = _LANDED
        self.t_end[i] = t
        self.vel[i] = 0.0
        final = self.goals[i][-1]
        self.reached[i] = bool(
            self.next_goal[i] >= len(self.goals[i]) - 1
            and np.linalg.norm(self.pos[i] - final) <= self.radius + 0.1
        )
        kind = "landed" if self.reached[i] else "landed_off_goal"
        self._event(t, kind, self.uids[i])

    def _check_progress(self, t: float, scripted: np.ndarray) -> None:
        """Goals passed (bench's own view) and the stuck rule."""
        flying = self.state == _FLYING
        rows = np.nonzero(flying)[0]
        if not len(rows):
            return
        last = self.goal_count[rows] - 1
        goal_pts = self.goal_flat[self.goal_start[rows] + np.minimum(self.next_goal[rows], last)]
        at_goal = np.linalg.norm(self.pos[rows] - goal_pts, axis=1) <= self.radius + 0.1
        adv = at_goal & (self.next_goal[rows] < last)
        self.next_goal[rows[adv]] += 1
        moved = np.linalg.norm(self.pos[rows] - self.anchor[rows], axis=1) > self.cfg.stuck_radius_m
        reset = rows[moved | at_goal | scripted[rows] | self.route_wait[rows]]
        self.anchor[reset] = self.pos[reset]
        self.anchor_t[reset] = t
        stuck = rows[(t - self.anchor_t[rows]) >= self.s.settings.stuck_timeout_s]
        for i in stuck:
            self.state[i] = _STUCK
            self.t_end[i] = t
            self._event(t, "stuck", self.uids[i], since_s=float(self.anchor_t[i]))

    # --- scripted actions --------------------------------------------------------

    def _build_actions(self) -> None:
        rows, kinds, starts, ends, targets = [], [], [], [], []
        for i, d in enumerate(self.s.drones):
            for a in d.actions:
                rows.append(i)
                kinds.append(a.action)
                starts.append(a.start_time_s)
                ends.append(a.start_time_s + a.ttl_s)
                if a.target is not None:
                    targets.append(self.frame.to_local(a.target.lng, a.target.lat, a.target.alt))
                else:
                    targets.append(np.zeros(3))
        self.act_row = np.array(rows, np.int64)
        self.act_move = np.array([k == "move" for k in kinds], bool)
        self.act_start = np.array(starts, float)
        self.act_end = np.array(ends, float)
        self.act_target = np.array(targets, float).reshape(-1, 3)
        self.act_on = np.zeros(len(rows), bool)

    def _active_actions(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = len(self.uids)
        on = (self.act_start <= t) & (t < self.act_end)
        for k in np.nonzero(on != self.act_on)[0]:  # action starts/ends: rare events
            what = "move" if self.act_move[k] else "silence"
            self._event(t, f"{what}_{'start' if on[k] else 'end'}", self.uids[self.act_row[k]])
        self.act_on = on
        mode_move = np.zeros(n, bool)
        target = np.zeros((n, 3))
        silenced = np.zeros(n, bool)
        mv = on & self.act_move
        mode_move[self.act_row[mv]] = True
        target[self.act_row[mv]] = self.act_target[mv]
        silenced[self.act_row[on & ~self.act_move]] = True
        return mode_move, target, silenced

    # --- outputs -------------------------------------------------------------------

    def _event(self, t: float, kind: str, uid: str, **fields: Any) -> None:
        self.events.append({"t": t, "type": kind, "uid": uid, **fields})

    def _record_frame(self, t: float) -> None:
        if not self.cfg.record_frames:
            return
        lla = self.frame.to_lnglatalt(self.pos)
        # The command each drone heard this tick: kind (-1 none) and velocity.
        cmd_kind = self.tick_cmd_kind.tolist() if t > 0 else [-1] * len(self.uids)
        cmd_vel = np.round(self.tick_cmd_vel, 2).tolist() if t > 0 else [[0.0] * 3] * len(self.uids)
        rows = np.column_stack(
            [np.round(lla[:, :2], 7), np.round(lla[:, 2:], 2), np.round(self.vel, 2)]
        )
        frame: dict[str, Any] = {
            "t": t,
            "drones": rows.tolist(),
            "state": self.state.tolist(),
            "cmd_kind": cmd_kind,
            "cmd_vel": cmd_vel,
        }
        tracks = self.local.manned
        if len(tracks):
            mp, _, air = tracks.state_at(t)
            mlla = self.frame.to_lnglatalt(mp)
            frame["manned"] = [
                [round(x, 7) for x in mlla[k, :2]] + [round(float(mlla[k, 2]), 1)]
                if air[k]
                else None
                for k in range(len(tracks))
            ]
        self.frames.append(frame)
        self.last_frame = frame

    def _report(self, end_t: float, wall_s: float) -> dict[str, Any]:
        drones = []
        for i, uid in enumerate(self.uids):
            flown = float(self.distance[i])
            started = not np.isnan(self.t_start[i])
            eff = self.route_length[i] / flown if self.reached[i] and flown > 0 else None
            drones.append(
                {
                    "uid": uid,
                    "state": STATE_NAMES[self.state[i]],
                    "reached": bool(self.reached[i]),
                    "dead_reason": self.dead_reason[i],
                    "dead_with": self.dead_with[i],
                    "route_status": self.route_status[i],
                    "expect_unreachable": self.s.drones[i].expect_unreachable,
                    "route_message": self.route_message[i],
                    "flight_time_s": float(self.t_end[i] - self.t_start[i]) if started else 0.0,
                    "distance_m": round(flown, 3),
                    "route_length_m": round(float(self.route_length[i]), 3),
                    "path_efficiency": round(float(eff), 4) if eff is not None else None,
                    "energy_j": round(float(self.energy[i]), 1),
                    "min_separation_m": round(float(self.min_sep[i]), 3)
                    if np.isfinite(self.min_sep[i])
                    else None,
                    "nfz_intrusions": int(self.intrusions[i]),
                    "missed_commands": int(self.missed[i]),
                }
            )
        effs = [d["path_efficiency"] for d in drones if d["path_efficiency"] is not None]
        count = lambda st: int((self.state == st).sum())  # noqa: E731
        report = {
            "name": self.s.name,
            "duration_s": end_t,
            "wall_time_s": round(wall_s, 3),
            "drones_total": len(self.uids),
            "losses_of_separation": self.losses,
            "nfz_intrusions": int(self.intrusions.sum()),
            "drones_landed": count(_LANDED),
            "drones_reached": int(self.reached.sum()),
            "drones_dead": count(_DEAD),
            "drones_stuck": count(_STUCK),
            "drones_unreachable": count(_UNROUTED),
            "drones_timeout": count(_FLYING),
            "missed_commands": int(self.missed.sum()),
            "mean_path_efficiency": round(float(np.mean(effs)), 4) if effs else None,
            "total_distance_m": round(float(self.distance.sum()), 1),
            "total_energy_j": round(float(self.energy.sum()), 1),
            "drones": drones,
        }
        if self.s.settings.region:
            # A region scenario's one frame spans far more than 40 km: say how far from
            # metric it is over the scenario (40 km scenarios' reports stay as they were).
            report["frame"] = self.local.frame_summary()
        return report

    def _log(self, report: dict[str, Any]) -> dict[str, Any]:
        from aatc.scenario.io import scenario_to_json

        return {
            "name": self.s.name,
            "scenario": scenario_to_json(self.s),
            "state_names": list(STATE_NAMES),
            "command_kinds": list(COMMAND_KIND_NAMES),
            "drones": [
                {"uid": u, "route": self.routes[i], "route_status": self.route_status[i]}
                for i, u in enumerate(self.uids)
            ],
            "manned": list(self.local.manned.uids),
            "frames": self.frames,
            "events": self.events,
            "report": report,
        }
