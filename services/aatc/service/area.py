"""The drone service core: one area's drones, routes and per-tick commands.

An ``Area`` is pure: no I/O, no clock of its own, no Zenoh.  The bench drives
it in-process; the Zenoh nodes wrap it.  Its life cycle per drone:

    register (route planned once by the global layer)
      -> telemetry each tick -> a command each tick (VELOCITY, LAND or HOLD)
      -> LAND after the last goal  (or LOST after a long silence)

Every drone it has heard from stays an obstacle for all the others, whether
it follows its commands or not: a *rogue* drone (flying against its commands)
is detected and given no braking credit; a *silent* drone (no telemetry) is
dead-reckoned by the drone link-loss contract with a growing uncertainty
until it reports again or is declared lost.

State is kept as arrays indexed by a row per drone, so a tick is array work
over every drone of the area.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np
import shapely
from scipy.spatial import cKDTree

from aatc.constants import LINK_LOSS_HOLD_S, MAX_ACCEL_MPS2, MAX_SPEED_MPS, TICK_S
from aatc.drone import dead_reckon, nearest_on_segments, track_velocity
from aatc.geo.bands import VERTICAL_MARGIN_M
from aatc.planning import PlanStatus, RoutePlanner
from aatc.planning.result import LegPlanner
from aatc.reactive.apf import (
    DroneObstacles,
    Guidance,
    MannedObstacles,
    command_velocities,
    find_obstacles,
)
from aatc.reactive.constants import APFConstants, ConstantsBook, drone_class_problem
from aatc.service.environment import Environment
from aatc.service.geofence import LiveZone, ZoneError, live_zone, lnglat_ring
from aatc.service.live_manned import LiveManned
from aatc.service.types import (
    ROUTE_PENDING,
    CommandBatch,
    CommandKind,
    IngestReport,
    Registration,
    RegistrationResult,
    RouteAsk,
    TelemetryBatch,
)

__all__ = ["OVERLOAD_REASON", "Area", "AreaConfig", "DroneStatus", "Route"]


class DroneStatus(IntEnum):
    #: Registered with a route, no telemetry yet.
    REGISTERED = 0
    #: Flying its route.
    ACTIVE = 1
    #: Registered, but there is no route to its goals: told to HOLD.
    NO_ROUTE = 2
    #: Told to LAND at its last goal.
    LANDED = 3
    #: Silent for longer than ``lost_after_s``: forgotten.
    LOST = 4
    #: Owned by a neighbouring area and seen in this one's halo (cluster
    #: mode): an obstacle to this area's drones, never commanded here.  Its
    #: route, when the owner has sent a hand-over record, is kept so that the
    #: drone can be taken over the moment it crosses the border.
    HALO = 5
    #: Registered; its waypoints leave the area's planning box, so its route comes from
    #: the planner replicas (``Area(remote_routes=True)``): told to HOLD until it does.
    ROUTE_PENDING = 6


_TERMINAL = (DroneStatus.LANDED, DroneStatus.LOST)
#: Statuses of drones this area holds on the spot: no route (yet).
_HOLDING = (DroneStatus.NO_ROUTE, DroneStatus.ROUTE_PENDING)
#: The reason of a HOLD given to a drone held while its worker sheds load.
OVERLOAD_REASON = "overload: the service is at capacity; hover until told otherwise"
#: A route point within this of a goal waypoint is that goal (a replica's route passes
#: every goal exactly, up to the lng/lat round trip).
_GOAL_MATCH_M = 1.0
#: Numbers route asks across every ``Area`` of the process: an answer to an ask of an area
#: since replaced (a new environment, a snapshot taken over) can never match a new one.
_ASK_NUMBERS = itertools.count(1)


@dataclass(frozen=True)
class AreaConfig:
    """Service-side behaviour; scenario ``settings`` feed the first fields."""

    waypoint_radius_m: float = 2.0
    #: Route corners (inserted by the planner) count as passed within this.
    corner_radius_m: float = 15.0
    #: Telemetry older than this makes a drone silent.
    stale_after_s: float = 1.5 * TICK_S
    #: A silent drone is forgotten after this long.
    lost_after_s: float = 120.0
    #: Growth of a silent drone's position uncertainty, and its cap.
    silent_growth_mps: float = 1.0
    silent_max_inflate_m: float = 60.0
    #: Reported velocity this far from what the last command allows: rogue...
    rogue_tolerance_mps: float = 1.0
    #: ...for this many consecutive ticks.
    rogue_ticks: int = 2
    #: Farther than this from its route segment, a drone gets a new route.
    stray_m: float = 60.0
    replan_cooldown_s: float = 10.0
    max_speed_mps: float = MAX_SPEED_MPS
    max_accel_mps2: float = MAX_ACCEL_MPS2

    @classmethod
    def from_settings(cls, env: Environment, **overrides: Any) -> AreaConfig:
        return cls(waypoint_radius_m=env.settings.waypoint_radius_m, **overrides)


@dataclass(frozen=True)
class Route:
    """A drone's global route in local metres; point 0 is where it started."""

    points_m: np.ndarray  # (P, 3)
    is_goal: np.ndarray  # (P,) bool: a scenario goal (else a planner corner)
    #: Distance along the route from each point to the next goal at or after it.
    goal_rem_m: np.ndarray  # (P,)
    #: The same points in lng/lat/alt, for commands and replies.
    points_lla: np.ndarray  # (P, 3)

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.points_m, axis=0), axis=1).sum())


#: A drone's last steering counts as its "previous time step" (the 2017 return
#: term) for at most this long: a drone commanded after a gap starts afresh.
PREVIOUS_STEP_MAX_S = 2.0 * TICK_S


class Area:
    """One area's drones.  See the module docstring."""

    def __init__(
        self,
        env: Environment,
        config: AreaConfig | None = None,
        constants: APFConstants | ConstantsBook | None = None,
        planner: LegPlanner | None = None,
        remote_routes: bool = False,
    ) -> None:
        """``remote_routes``: a registration (or replan) whose waypoints leave the planning
        box (the grid's extent; every one when there is no grid) is not planned here but
        asked of the planner replicas: the drone holds (``ROUTE_PENDING``) until the node
        delivers the route (``take_route_asks``, ``deliver_route``)."""
        self.env = env
        self.remote_routes = remote_routes
        self.config = config or AreaConfig.from_settings(env)
        #: The APF constants per drone class; ``constants`` is the default set.
        self.book = ConstantsBook.of(constants).validate()
        self.constants = self.book.default
        #: A row's class index (``_cls``) -> its set: 0 is the default set.
        self._class_sets = (self.book.default, *self.book.classes.values())
        self._class_index = {name: i + 1 for i, name in enumerate(self.book.classes)}
        #: The route planner (the environment's grid planner unless one is given, e.g. the
        #: long-range planner of a region scenario: ``aatc.planning.region``).
        self.planner: LegPlanner | None = planner or (
            None if remote_routes and env.grid is None else env.planner()
        )
        #: Live geofences (``add_zone``): the scenario's environment, every zone by id,
        #: the ids in force (``env`` holds them), drones to replan on the next tick for a
        #: zone, and the time of the last tick (zones' start and end times against it).
        self._own_planner = planner is None and self.planner is not None
        self._base_env = env
        self._zones: dict[str, LiveZone] = {}
        self._zones_on: tuple[str, ...] = ()
        self._now_s = -math.inf
        #: Routes to ask of the planner replicas (drained by ``take_route_asks``), and the
        #: outstanding ask of each drone: uid -> (ask number, its goals in local metres).
        self._asks: list[RouteAsk] = []
        self._asked: dict[str, tuple[int, np.ndarray, bool]] = {}
        #: Halo drones whose hand-over record says their route is still being planned
        #: (uid -> start and goals, lng/lat/alt): asked for here if they cross in.
        self._handed_asks: dict[str, np.ndarray] = {}
        #: Manned aircraft heard live (``aatc adsb-feed``), avoided beside the scenario's
        #: tracks; a node on the real-time clock sets it, with the Unix time of t = 0.
        self.live_manned: LiveManned | None = None
        self.live_epoch_s = 0.0
        self._events: list[dict[str, Any]] = []
        self._uids: list[str] = []
        self._row: dict[str, int] = {}
        self._routes: list[Route | None] = []
        self._flat_dirty = True
        cap = 64
        self._pos = np.zeros((cap, 3))
        self._vel = np.zeros((cap, 3))
        self._t_seen = np.full(cap, -np.inf)
        self._status = np.zeros(cap, np.int8)
        self._wp = np.zeros(cap, np.int64)
        self._cmd_vel = np.zeros((cap, 3))
        self._cmd_basis_vel = np.zeros((cap, 3))
        self._cmd_valid = np.zeros(cap, bool)
        self._rogue_count = np.zeros(cap, np.int64)
        self._rogue = np.zeros(cap, bool)
        self._last_replan = np.full(cap, -np.inf)
        #: Replan on the next tick, cool-down or not: a live zone came onto the route.
        self._zone_mark = np.zeros(cap, bool)
        self._cls = np.zeros(cap, np.int32)
        #: Where each drone was when last steered, and when (-inf: never): the
        #: 2017 return term repels a drone from its position at the previous tick.
        self._prev_pos = np.zeros((cap, 3))
        self._prev_t = np.full(cap, -np.inf)
        self._reason: list[str] = []
        #: Bumped whenever a drone's route changes: hand-over records carry it.
        self._route_ver: list[int] = []

    # --- public interface ------------------------------------------------

    def add_zone(
        self,
        zone_id: str,
        polygon_lnglat: object = None,
        *,
        polygon_m: object = None,
        lower_m: float | None = None,
        upper_m: float | None = None,
        start_s: float | None = None,
        end_s: float | None = None,
    ) -> LiveZone:
        """Add (or, for a known id, change) a live no-fly zone; returns it.

        The outer ring is ``polygon_lnglat`` ((K, 2) lng/lat) or ``polygon_m`` ((K, 2)
        local metres), closed (last point = first) and simple.  ``lower_m`` / ``upper_m``:
        its altitude band (None = ground / sky); ``start_s`` / ``end_s``: when it is in
        force (None = now / until removed), on the ticks' clock.  A bad zone is a
        ``ZoneError`` naming it, and nothing changes.

        Once in force (at once, or on the first tick at or after ``start_s``) the
        planner's grid and the reactive layer's NFZ index hold it, and every routed drone
        whose remaining route (or its leg from where it is) comes within the NFZ margin
        of it is replanned on its next tick, cooldown or not; a drone inside it is led
        out to the nearest point outside it plus the margin, and on to its goals.
        """
        if (polygon_lnglat is None) == (polygon_m is None):
            raise ZoneError(f"zone {zone_id!r}: give exactly one of polygon_lnglat, polygon_m")
        if not self._own_planner:
            raise ZoneError(
                f"zone {zone_id!r}: this area's routes come from a planner it was given "
                "(or from the planner replicas): live zones need its own grid planner"
            )
        ring = polygon_m
        if polygon_lnglat is not None:
            ll = lnglat_ring(zone_id, polygon_lnglat)
            try:
                ring = self.env.frame.to_local(ll[:, 0], ll[:, 1], np.zeros(len(ll)))[:, :2]
            except ValueError as exc:  # outside the frame's projection (near a pole)
                raise ZoneError(f"zone {zone_id!r}: {exc}") from None
        zone = live_zone(zone_id, ring, lower_m, upper_m, start_s, end_s)
        zones = {**self._zones, zone_id: zone}
        self._apply_zones(zones, self._now_s, changed=zone)
        return zone

    def remove_zone(self, zone_id: str) -> None:
        """Remove a live zone (``ZoneError`` if there is none by that id).  Routes keep
        their detours; later replans may cross where it was."""
        if zone_id not in self._zones:
            raise ZoneError(f"zone {zone_id!r}: no such live zone")
        zones = {k: z for k, z in self._zones.items() if k != zone_id}
        self._apply_zones(zones, self._now_s)

    @property
    def zones(self) -> dict[str, LiveZone]:
        """The live zones by id, in force or waiting for their start."""
        return dict(self._zones)

    def zones_in_force(self) -> tuple[str, ...]:
        return self._zones_on

    def register(self, reg: Registration) -> RegistrationResult:
        """Plan the drone's route once; a bad registration changes nothing."""
        problem = _registration_problem(reg)
        if problem is None and reg.uid in self._row:
            row = self._row[reg.uid]
            if self._status[row] not in (*_TERMINAL, DroneStatus.HALO):
                problem = f"drone {reg.uid!r} is already registered and flying"
        if problem is not None:
            return RegistrationResult(reg.uid, False, "invalid", problem)
        wps = np.asarray(reg.waypoints, dtype=np.float64)
        local = self.env.frame.to_local(wps[:, 0], wps[:, 1], wps[:, 2])
        remote = self._leaves_box(local)
        if remote:
            route, status = None, ROUTE_PENDING
            message = (
                "the route leaves this area's planning box: the planner replicas plan it; "
                "HOLD until it comes"
            )
        else:
            route, status, message = self._plan(local)
        row = self._allocate(reg.uid)
        self._asked.pop(reg.uid, None)
        self._pos[row] = local[0]
        self._vel[row] = 0.0
        self._t_seen[row] = -np.inf
        self._cmd_valid[row] = False
        self._rogue[row] = False
        self._rogue_count[row] = 0
        self._last_replan[row] = reg.time_s
        self._prev_t[row] = -np.inf
        self._set_route(row, route)
        self._route_ver[row] += 1
        self._wp[row] = 1
        self._cls[row] = self._class_index.get(reg.drone_class, 0)
        if reg.drone_class is not None and not self._cls[row]:
            # Flown anyway, with the default set: say so in the reply and the log.
            note = f"drone class {reg.drone_class!r} has no constants here: flying the default set"
            message = f"{message}; {note}" if message else note
            self._emit(reg.time_s, "class_unknown", reg.uid, drone_class=reg.drone_class)
        if remote:
            self._status[row] = DroneStatus.ROUTE_PENDING
            self._reason[row] = f"{ROUTE_PENDING}: waiting for a planner replica"
            self._ask(row, wps, local, replan=False)
            self._emit(reg.time_s, ROUTE_PENDING, reg.uid, message=message)
            return RegistrationResult(reg.uid, True, status, message)
        if route is None:
            self._status[row] = DroneStatus.NO_ROUTE
            self._reason[row] = f"no route: {message}"
            self._emit(reg.time_s, "no_route", reg.uid, status=status, message=message)
            return RegistrationResult(reg.uid, True, status, message)
        self._status[row] = DroneStatus.REGISTERED
        self._reason[row] = ""
        self._emit(reg.time_s, "route", reg.uid, length_m=round(route.length_m, 2))
        return RegistrationResult(reg.uid, True, "ok", message, route.points_lla, route.length_m)

    def ingest(self, batch: TelemetryBatch, owned: np.ndarray | None = None) -> IngestReport:
        """Take the latest position/velocity of each drone in the batch.

        ``owned`` (cluster mode) flags the rows of drones this area owns; the
        others are its halo: drones of neighbouring areas near the border,
        tracked as obstacles (a first sight creates a ``HALO`` row) and never
        commanded here.  A drone of this area reported as halo has crossed
        out: it becomes ``HALO``.  A ``HALO`` drone reported as owned has
        crossed in: it flies on with the route and progress of its hand-over
        record, or, with none yet, holds (``NO_ROUTE``) until the record comes.
        """
        n = len(batch)
        if n == 0:
            return IngestReport(0)
        rows = np.array([self._row.get(u, -1) for u in batch.uids], dtype=np.int64)
        if owned is not None:
            owned = np.asarray(owned, dtype=bool).reshape(n)
            first_sight = np.nonzero(~owned & (rows < 0))[0]
            for i in first_sight:  # drones seen here for the first time only
                rows[i] = self._new_halo_row(batch.uids[i])
            # A neighbour's drone forgotten here (out of sight too long) is back
            # in the halo: it is alive and near, so it is an obstacle again.
            back = rows[~owned & (rows >= 0)]
            back = back[self._status[back] == DroneStatus.LOST]
            self._status[back] = DroneStatus.HALO
        t = np.asarray(batch.time_s, dtype=np.float64).reshape(n)
        pos = np.asarray(batch.pos, dtype=np.float64).reshape(n, 3)
        vel = np.asarray(batch.vel_enu_mps, dtype=np.float64).reshape(n, 3)
        finite = np.isfinite(pos).all(axis=1) & np.isfinite(vel).all(axis=1) & np.isfinite(t)
        in_range = (np.abs(pos[:, 0]) <= 180.0) & (np.abs(pos[:, 1]) <= 90.0)
        known = rows >= 0
        safe_rows = np.where(known, rows, 0)
        live = known & ~np.isin(self._status[safe_rows], _TERMINAL)
        fresh = t > self._t_seen[safe_rows]
        ok = finite & in_range & live & fresh
        # A batch holding one drone twice keeps its last row only.
        if ok.any():
            last = np.zeros(len(self._uids), np.int64) - 1
            last[rows[ok]] = np.nonzero(ok)[0]
            dup = ok.copy()
            dup[last[rows[ok]]] = False
            ok &= ~dup
        else:
            dup = np.zeros(n, bool)
        rejected: list[tuple[str, str]] = []
        for i in np.nonzero(~ok)[0]:
            uid = batch.uids[i]
            if not known[i]:
                why = "unknown uid: drone is not registered"
            elif not live[i]:
                why = f"drone is {DroneStatus(self._status[rows[i]]).name.lower()}"
            elif not finite[i]:
                why = "non-finite position, velocity or time"
            elif not in_range[i]:
                why = "position out of range (lng -180..180, lat -90..90)"
            elif dup[i]:
                why = "duplicate row in batch (the last one was taken)"
            else:
                why = "out-of-order telemetry (older than the last report)"
            rejected.append((uid, why))
        r = rows[ok]
        if len(r):
            self._pos[r] = self.env.frame.to_local(pos[ok, 0], pos[ok, 1], pos[ok, 2])
            self._vel[r] = vel[ok]
            self._t_seen[r] = t[ok]
            started = self._status[r] == DroneStatus.REGISTERED
            self._status[r[started]] = DroneStatus.ACTIVE
            if owned is not None:
                self._apply_ownership(r, owned[ok], float(t[ok].max()))
        return IngestReport(int(ok.sum()), tuple(rejected))

    def _manned_prediction(self, now_s: float, horizon_s: float) -> MannedObstacles:
        """The scenario's manned tracks and the live ones, predicted over the horizon."""
        pred = self.env.manned_prediction(now_s, horizon_s)
        if self.live_manned is None:
            return pred
        live = self.live_manned.prediction(self.live_epoch_s + now_s, horizon_s)
        if not len(live.track_m):
            return pred
        if not len(pred.track_m):
            return live
        return MannedObstacles(
            np.concatenate([pred.track_m, live.track_m]),
            np.concatenate([pred.vel_mps, live.vel_mps]),
        )

    def tick(
        self, now_s: float, uids: Sequence[str] | None = None, hold: Sequence[str] = ()
    ) -> CommandBatch:
        """One command for every drone that reported within ``stale_after_s``.

        With ``uids``, only those of them get a command (the rest of the area
        still counts as obstacles, every drone at its position extrapolated to
        ``now_s``): a real-time service answers each drone soon after its own
        report instead of everyone at one whole-second tick.  Rogue detection
        and waypoint progress then run for the commanded drones only, so a
        drone's state advances once per command, as it does on a full tick.

        The drones of ``hold`` that are due a command are told HOLD with the reason
        ``OVERLOAD_REASON`` instead of being steered (a worker shedding load,
        ``aatc.service.admission``): no guidance for them, their route progress
        waits, and they stay obstacles for everyone else.
        """
        if self._zones:
            self._zone_clock(now_s)
        n = len(self._uids)
        if n == 0 or (uids is not None and not len(uids)):
            return CommandBatch.empty(now_s)
        cfg = self.config
        status = self._status[:n]
        age = now_s - self._t_seen[:n]
        heard = np.isfinite(age) & ~np.isin(status, _TERMINAL)
        fresh = heard & (age <= cfg.stale_after_s)
        silent = heard & ~fresh
        lost = silent & (age > cfg.lost_after_s)
        for row in np.nonzero(lost)[0]:
            if self._status[row] != DroneStatus.HALO:  # a neighbour's drone out of sight
                self._emit(now_s, "lost", self._uids[row], silent_s=round(float(age[row]), 1))
            self._status[row] = DroneStatus.LOST
        silent &= ~lost
        due = fresh if uids is None else fresh & self._rows_mask(uids, n)
        self._detect_rogues(due, now_s)

        # Every drone heard from is an obstacle, at its best-known position.
        obstacle_rows = np.nonzero(fresh | silent)[0]
        obs_pos, obs_vel, inflate = self._obstacle_state(obstacle_rows, age)
        coop = fresh[obstacle_rows] & ~self._rogue[obstacle_rows]
        drones = DroneObstacles(obs_pos, obs_vel, inflate, coop)
        obstacle_of_row = np.full(n, -1, np.int64)
        obstacle_of_row[obstacle_rows] = np.arange(len(obstacle_rows))

        held = due & (status == DroneStatus.ACTIVE)
        held &= self._rows_mask(hold, n) if len(hold) else False
        flying = due & (status == DroneStatus.ACTIVE) & ~held
        rows = np.nonzero(flying)[0]
        self._ensure_flat()
        land = self._advance_waypoints(rows)
        self._replan_strays(rows[~land], now_s)
        self._ensure_flat()
        # A replan that found no way (a live zone over the goal) holds the drone from
        # this tick on: it is among the holding drones below, and must not be steered
        # too (two commands of one tick, and the drone would keep the first).
        steer = rows[~land]
        steer = steer[self._status[steer] == DroneStatus.ACTIVE]

        vel_cmd = np.zeros((len(steer), 3))
        if len(steer):
            # Each drone where it is now (its report may be a fraction of a tick
            # old), in the same frame of time as the obstacles around it.
            lead = np.clip(age[steer], 0.0, cfg.stale_after_s)
            tree = cKDTree(obs_pos) if len(obs_pos) else None
            cls = self._cls[steer]
            # One APF pass per drone class, with that class's constants: a loop
            # over the (few) classes present, never over drones.
            for ci in np.unique(cls):
                c = self._class_sets[ci]
                sel = cls == ci
                g = self._guidance(steer[sel], obstacle_of_row, lead[sel], now_s)
                manned = self._manned_prediction(now_s, c.manned_horizon_s)
                terms = find_obstacles(
                    g.pos_m, g.obstacle_row, drones, manned, self.env.nfz, c, drone_tree=tree
                )
                vel_cmd[sel] = command_velocities(g, terms, c, cfg.max_speed_mps)
                self._prev_pos[steer[sel]] = g.pos_m
            self._prev_t[steer] = now_s

        # Assemble: steered drones, drones landing now, drones with no route.
        landing = rows[land]
        holding = np.nonzero((due & np.isin(status, _HOLDING)) | held)[0]
        out_rows = np.concatenate([steer, landing, holding])
        kinds = np.concatenate(
            [
                np.full(len(steer), CommandKind.VELOCITY, np.int8),
                np.full(len(landing), CommandKind.LAND, np.int8),
                np.full(len(holding), CommandKind.HOLD, np.int8),
            ]
        )
        vel = np.concatenate([vel_cmd, np.zeros((len(landing) + len(holding), 3))])
        self._cmd_vel[out_rows] = vel
        self._cmd_basis_vel[out_rows] = self._vel[out_rows]
        self._cmd_valid[out_rows] = kinds == CommandKind.VELOCITY
        # A drone not steered this tick has no previous step to be repelled from next time.
        self._prev_t[out_rows[len(steer) :]] = -np.inf
        self._status[landing] = DroneStatus.LANDED
        for row in landing:
            self._emit(now_s, "land", self._uids[row])
        wp = self._wp[out_rows].copy()
        nxt = np.full((len(out_rows), 3), np.nan)
        has_route = self._flat_len[out_rows] > 0
        if has_route.any():
            idx = self._flat_start[out_rows[has_route]] + np.minimum(
                wp[has_route], self._flat_len[out_rows[has_route]] - 1
            )
            nxt[has_route] = self._flat_lla[idx]
        reasons = tuple(OVERLOAD_REASON if held[r] else self._reason[r] for r in out_rows)
        return CommandBatch(
            now_s, tuple(self._uids[r] for r in out_rows), kinds, vel, nxt, wp, reasons
        )

    # --- cluster mode: hand-over records and snapshots ----------------------------

    def handover_record(self, uid: str) -> dict[str, Any]:
        """What a neighbouring area needs to take ``uid`` over: route, progress, status.

        Plain numbers and lists (the wire layer packs them).  ``ver`` orders
        records of one drone: (route version, waypoint index).
        """
        row = self._row[uid]
        route = self._routes[row]
        return {
            "uid": uid,
            "status": int(self._status[row]),
            "route": None if route is None else route.points_lla.tolist(),
            "goal": None if route is None else route.is_goal.tolist(),
            "wp": int(self._wp[row]),
            "ver": [self._route_ver[row], int(self._wp[row])],
            "last_replan": float(self._last_replan[row]),
            "reason": self._reason[row],
            # The class's name, not its index: the areas' books may list classes
            # in any order (a class this area does not know flies its default set).
            "cls": self._class_name(row),
            # Still waiting for its route from the planner replicas: where it asked from
            # and its goals, so that an area taking it over asks for the route itself.
            **({"ask": ask} if (ask := self._first_ask_lla(uid)) is not None else {}),
        }

    def _first_ask_lla(self, uid: str) -> list[list[float]] | None:
        entry = self._asked.get(uid)
        if entry is None or entry[2]:  # none, or a replan (the drone has a route)
            return None
        return self.env.frame.to_lnglatalt(entry[1]).tolist()

    def _class_name(self, row: int) -> str | None:
        idx = int(self._cls[row])
        return None if idx == 0 else list(self._class_index)[idx - 1]

    def record_version(self, uid: str) -> tuple[int, int]:
        row = self._row[uid]
        return self._route_ver[row], int(self._wp[row])

    def import_record(self, rec: dict[str, Any]) -> bool:
        """Take a neighbour's hand-over record; False (and no change) if it is stale.

        A drone this area flies itself keeps its own state: the record is for
        drones that are, or are about to be, handed over.
        """
        uid = rec["uid"]
        row = self._row.get(uid)
        if row is None:
            row = self._new_halo_row(uid)
        status = DroneStatus(self._status[row])
        if status in (DroneStatus.ACTIVE, DroneStatus.REGISTERED, DroneStatus.ROUTE_PENDING):
            return False
        if status == DroneStatus.NO_ROUTE and not self._reason[row].startswith("hand-over"):
            return False
        rec_status = DroneStatus(int(rec["status"]))
        if rec_status in _TERMINAL:
            self._status[row] = rec_status
            return True
        if status == DroneStatus.LOST:
            # A drone that left this area and its halo long ago, coming back.
            self._status[row] = DroneStatus.HALO
        if rec["route"] is not None:
            lla = np.asarray(rec["route"], dtype=np.float64).reshape(-1, 3)
            is_goal = np.asarray(rec["goal"], dtype=bool).reshape(len(lla))
            pts = self.env.frame.to_local(lla[:, 0], lla[:, 1], lla[:, 2])
            self._set_route(row, Route(pts, is_goal, _goal_remaining(pts, is_goal), lla))
            self._wp[row] = min(max(int(rec["wp"]), 1), len(lla) - 1)
            self._route_ver[row] = int(rec["ver"][0])
        self._last_replan[row] = float(rec["last_replan"])
        self._cls[row] = self._class_index.get(rec.get("cls"), 0)
        if rec.get("ask") is not None and rec["route"] is None:
            self._handed_asks[uid] = np.asarray(rec["ask"], dtype=np.float64).reshape(-1, 3)
        else:
            self._handed_asks.pop(uid, None)
        if status == DroneStatus.NO_ROUTE and uid in self._handed_asks and self.remote_routes:
            # Held for want of this record, which says its route is still being planned.
            self._ask_handed(row, float(self._t_seen[row]))
            return True
        if status == DroneStatus.NO_ROUTE and self._routes[row] is not None:
            # Held for want of this record: it flies on now.
            self._status[row] = DroneStatus.ACTIVE
            self._reason[row] = ""
            self._emit(float(self._t_seen[row]), "handover_in", uid)
        return True

    def export_state(self) -> dict[str, Any]:
        """The whole per-drone state, for a backup catching up (``import_state``)."""
        n = len(self._uids)
        arrays = {name: getattr(self, name)[:n].copy() for name in _STATE_ARRAYS}
        routes = [
            None if r is None else (r.points_lla.tolist(), r.is_goal.tolist()) for r in self._routes
        ]
        return {
            "uids": list(self._uids),
            "arrays": arrays,
            "routes": routes,
            "reason": list(self._reason),
            "route_ver": list(self._route_ver),
            # Routes asked of the planner replicas and not come yet: asked again by the
            # member that takes this state (its own asks; the replicas give the same route).
            "asks": [
                [uid, self.env.frame.to_lnglatalt(local).tolist(), replan]
                for uid, (_, local, replan) in self._asked.items()
            ],
            # Live zones (``add_zone``), their rings in lng/lat, and the zones' clock.
            "zones": [
                [
                    z.zone_id,
                    self.env.frame.to_lnglatalt(
                        np.column_stack(
                            [
                                shapely.get_coordinates(z.polygon_m.exterior),
                                np.zeros(len(z.polygon_m.exterior.coords)),
                            ]
                        )
                    )[:, :2].tolist(),
                    z.lower_m,
                    z.upper_m,
                    z.start_s,
                    z.end_s,
                ]
                for z in self._zones.values()
            ],
            "zones_now_s": self._now_s,
        }

    def import_state(self, state: dict[str, Any]) -> None:
        """Replace every drone's state by ``state`` (from ``export_state``)."""
        uids = list(state["uids"])
        n = len(uids)
        self._uids, self._row = [], {}
        self._routes, self._reason, self._route_ver = [], [], []
        cap = max(64, 1 << max(n - 1, 1).bit_length())
        for name in _STATE_ARRAYS:
            old = getattr(self, name)
            fill = -np.inf if name in _NEG_INF_ARRAYS else 0
            setattr(self, name, np.full((cap, *old.shape[1:]), fill, dtype=old.dtype))
        for name in _STATE_ARRAYS:
            if name in state["arrays"]:  # a snapshot of an older version may lack some
                getattr(self, name)[:n] = np.asarray(state["arrays"][name])
        for i, uid in enumerate(uids):
            self._uids.append(uid)
            self._row[uid] = i
            rt = state["routes"][i]
            if rt is None:
                self._routes.append(None)
            else:
                lla = np.asarray(rt[0], dtype=np.float64).reshape(-1, 3)
                is_goal = np.asarray(rt[1], dtype=bool).reshape(len(lla))
                pts = self.env.frame.to_local(lla[:, 0], lla[:, 1], lla[:, 2])
                self._routes.append(Route(pts, is_goal, _goal_remaining(pts, is_goal), lla))
            self._reason.append(str(state["reason"][i]))
            self._route_ver.append(int(state["route_ver"][i]))
        self._flat_dirty = True
        if "zones" in state:  # the drones' marks came with the arrays
            zones: dict[str, LiveZone] = {}
            for zid, ring, lo, hi, t0, t1 in state["zones"]:
                ll = np.asarray(ring, dtype=np.float64).reshape(-1, 2)
                local = self.env.frame.to_local(ll[:, 0], ll[:, 1], np.zeros(len(ll)))[:, :2]
                local[-1] = local[0]  # closed exactly, whatever the round trip did
                zones[str(zid)] = live_zone(str(zid), local, lo, hi, t0, t1)
            self._now_s = float(state.get("zones_now_s", -math.inf))
            self._apply_zones(zones, self._now_s, mark=False)
        self._asks, self._asked = [], {}
        for uid, wps, replan in state.get("asks", ()):
            if uid in self._row:
                lla = np.asarray(wps, dtype=np.float64).reshape(-1, 3)
                local = self.env.frame.to_local(lla[:, 0], lla[:, 1], lla[:, 2])
                self._ask(self._row[uid], lla, local, bool(replan))

    # --- read-only views -----------------------------------------------------

    def forget(self, uids: Sequence[str]) -> int:
        """Free the rows of those of ``uids`` that have landed or are lost; how many were freed.

        A node calls this for drones it stopped tracking (silent too long), so
        that a stream of drones that come and go cannot grow the arrays
        without bound.  Drones still flying (or waiting to) keep their rows:
        they are obstacles to the others.  Rows are compacted in order, so
        every remaining drone keeps its state, route and status.
        """
        rows = np.fromiter((self._row[u] for u in uids if u in self._row), np.int64)
        gone = rows[np.isin(self._status[rows], _TERMINAL)]
        if not len(gone):
            return 0
        n = len(self._uids)
        for row in gone:  # an answer for a forgotten drone is ignored
            self._asked.pop(self._uids[row], None)
            self._handed_asks.pop(self._uids[row], None)
        keep = np.ones(n, bool)
        keep[gone] = False
        kept = np.nonzero(keep)[0]
        for name in _STATE_ARRAYS:
            arr = getattr(self, name)
            arr[: len(kept)] = arr[kept]
            arr[len(kept) : n] = -np.inf if name in _NEG_INF_ARRAYS else 0
        self._uids = [self._uids[i] for i in kept]
        self._routes = [self._routes[i] for i in kept]
        self._reason = [self._reason[i] for i in kept]
        self._route_ver = [self._route_ver[i] for i in kept]
        self._row = {uid: i for i, uid in enumerate(self._uids)}
        self._flat_dirty = True
        return len(gone)

    def __len__(self) -> int:
        """Rows in use: every drone the area has not forgotten."""
        return len(self._uids)

    def __contains__(self, uid: object) -> bool:
        """Does the area hold a row for ``uid``?"""
        return uid in self._row

    def status_of(self, uid: str) -> DroneStatus:
        return DroneStatus(self._status[self._row[uid]])

    def status_counts(self, uids: Sequence[str]) -> dict[str, int]:
        """How many of ``uids`` (registered drones) are in each status, by status name."""
        rows = np.fromiter((self._row[u] for u in uids), np.int64, len(uids))
        counts = np.bincount(self._status[rows], minlength=len(DroneStatus))
        return {DroneStatus(k).name.lower(): int(c) for k, c in enumerate(counts) if c}

    def route_of(self, uid: str) -> Route | None:
        return self._routes[self._row[uid]]

    def is_rogue(self, uid: str) -> bool:
        return bool(self._rogue[self._row[uid]])

    def drain_events(self) -> list[dict[str, Any]]:
        """Service events since the last call (route, replan, rogue, lost, land...)."""
        events, self._events = self._events, []
        return events

    # --- details ----------------------------------------------------------------

    def _emit(self, t: float, kind: str, uid: str, **fields: Any) -> None:
        self._events.append({"t": t, "type": kind, "uid": uid, **fields})

    def _new_halo_row(self, uid: str) -> int:
        row = self._allocate(uid)
        self._status[row] = DroneStatus.HALO
        self._t_seen[row] = -np.inf
        self._wp[row] = 1
        self._cmd_valid[row] = False
        self._rogue[row] = False
        self._rogue_count[row] = 0
        self._cls[row] = 0
        self._prev_t[row] = -np.inf
        self._reason[row] = ""
        return row

    def _apply_ownership(self, rows: np.ndarray, owned: np.ndarray, now_s: float) -> None:
        """Hand drones out of (and into) this area as the frontend's owner flags say."""
        status = self._status[rows]
        mine = np.isin(
            status,
            (
                DroneStatus.ACTIVE,
                DroneStatus.REGISTERED,
                DroneStatus.NO_ROUTE,
                DroneStatus.ROUTE_PENDING,
            ),
        )
        for row in rows[mine & ~owned]:
            self._status[row] = DroneStatus.HALO
            self._emit(now_s, "handover_out", self._uids[row])
        for row in rows[(status == DroneStatus.HALO) & owned]:
            if (
                self._routes[row] is None
                and self.remote_routes
                and (self._uids[row] in self._handed_asks)
            ):
                self._ask_handed(int(row), now_s)
            elif self._routes[row] is not None:
                self._status[row] = DroneStatus.ACTIVE
                self._reason[row] = ""
                self._emit(now_s, "handover_in", self._uids[row])
            else:
                self._status[row] = DroneStatus.NO_ROUTE
                self._reason[row] = "hand-over pending: no route record from the previous area yet"
                self._emit(now_s, "handover_pending", self._uids[row])

    def _allocate(self, uid: str) -> int:
        if uid in self._row:
            return self._row[uid]
        row = len(self._uids)
        if row >= len(self._pos):
            self._grow(2 * len(self._pos))
        self._uids.append(uid)
        self._row[uid] = row
        self._routes.append(None)
        self._reason.append("")
        self._route_ver.append(0)
        return row

    def _grow(self, cap: int) -> None:
        for name in _STATE_ARRAYS:
            old = getattr(self, name)
            fill = -np.inf if name in _NEG_INF_ARRAYS else 0
            new = np.full((cap, *old.shape[1:]), fill, dtype=old.dtype)
            new[: len(old)] = old
            setattr(self, name, new)

    # --- routes from the planner replicas (``remote_routes``) ------------------------

    def _leaves_box(self, local: np.ndarray) -> bool:
        """Do the points (K, 3 local metres) leave the planning box, with remote routes on?"""
        if not self.remote_routes:
            return False
        grid = self.env.grid
        return grid is None or not bool(grid.contains(local[:, :2]).all())

    def _ask(self, row: int, wps_lla: np.ndarray, local: np.ndarray, replan: bool) -> None:
        no = next(_ASK_NUMBERS)
        uid = self._uids[row]
        self._asked[uid] = (no, np.array(local, dtype=np.float64), replan)
        self._asks.append(RouteAsk(uid, no, np.array(wps_lla, np.float64), replan))

    def _ask_handed(self, row: int, now_s: float) -> None:
        """Taken over while its route was being planned elsewhere: ask for it here."""
        uid = self._uids[row]
        lla = self._handed_asks.pop(uid)
        local = self.env.frame.to_local(lla[:, 0], lla[:, 1], lla[:, 2])
        self._status[row] = DroneStatus.ROUTE_PENDING
        self._reason[row] = f"{ROUTE_PENDING}: waiting for a planner replica"
        self._ask(row, lla, local, replan=False)
        self._emit(now_s, "handover_in", uid, route_pending=True)

    def take_route_asks(self) -> list[RouteAsk]:
        """The routes to ask of the planner replicas since the last call."""
        asks, self._asks = self._asks, []
        return [a for a in asks if self._asked.get(a.uid, (None,))[0] == a.ask]

    def route_waiting(self, uid: str, ask: int, detail: str) -> None:
        """Say in the drone's HOLD reason how the asking goes (a replica that did not
        answer, the next one asked)."""
        row = self._row.get(uid)
        if row is None or self._asked.get(uid, (None,))[0] != ask:
            return
        if self._status[row] == DroneStatus.ROUTE_PENDING:
            self._reason[row] = f"{ROUTE_PENDING}: {detail}"

    def deliver_route(
        self,
        uid: str,
        ask: int,
        status: str,
        message: str,
        route_lla: np.ndarray | None,
        now_s: float,
        source: str = "",
        wait_ms: float | None = None,
    ) -> bool:
        """The replicas' answer to ask ``ask``: a route (status ``ok``, (K, 3) lng/lat/alt
        through every goal in order) or why there is none.  False (nothing changed) when
        the ask is no longer outstanding.  ``wait_ms``: how long the answer took (wall
        clock, from the ask), given in the event."""
        waited = {} if wait_ms is None else {"wait_ms": round(float(wait_ms), 1)}
        entry = self._asked.get(uid)
        row = self._row.get(uid)
        if entry is None or entry[0] != ask or row is None:
            return False
        del self._asked[uid]
        _, local, replan = entry
        st = DroneStatus(self._status[row])
        if replan and st not in (DroneStatus.ACTIVE, DroneStatus.REGISTERED):
            return False
        if not replan and st != DroneStatus.ROUTE_PENDING:
            return False
        route = None
        if status == "ok" and route_lla is not None and len(route_lla) >= 2:
            route = self._route_from_lla(np.asarray(route_lla, np.float64), local)
            if route is None:
                status, message = "unreachable", "the replica's route misses a goal"
            elif not self.env.segments_clear(route.points_m[:-1], route.points_m[1:]).all():
                # The replicas' store does not know every zone this area does (a live
                # geofence, a zone added since the store was computed): never fly through.
                route = None
                status, message = (
                    "unreachable",
                    "the replicas' route crosses a zone this area knows and their store does "
                    "not (a live zone?)",
                )
        if route is None:
            if status == "ok":
                status, message = "unreachable", "the replica answered an empty route"
            if replan:
                self._emit(now_s, "replan_failed", uid, status=status, message=message, **waited)
                return True
            self._status[row] = DroneStatus.NO_ROUTE
            self._reason[row] = f"no route: {message}"
            self._emit(now_s, "no_route", uid, status=status, message=message, **waited)
            return True
        self._set_route(row, route)
        self._route_ver[row] += 1
        self._wp[row] = 1
        shape = np.round(route.points_lla, 7).tolist()
        length = round(route.length_m, 2)
        if replan:
            self._emit(now_s, "replan", uid, length_m=length, route=shape, source=source, **waited)
            return True
        seen = np.isfinite(self._t_seen[row])
        self._status[row] = DroneStatus.ACTIVE if seen else DroneStatus.REGISTERED
        self._reason[row] = ""
        self._emit(now_s, "route", uid, length_m=length, route=shape, source=source, **waited)
        return True

    def _route_from_lla(self, lla: np.ndarray, goals_local: np.ndarray) -> Route | None:
        """A replica's route as a ``Route``: each goal of ``goals_local`` (row 0 is the
        start) found on it in order; None if one is missing."""
        pts = self.env.frame.to_local(lla[:, 0], lla[:, 1], lla[:, 2])
        pts[0] = goals_local[0]
        is_goal = np.zeros(len(pts), bool)
        at = 0
        for g in goals_local[1:]:
            d = np.linalg.norm(pts[at + 1 :, :2] - g[:2], axis=1)
            hit = np.flatnonzero(d <= _GOAL_MATCH_M)
            if not len(hit):
                return None
            at = at + 1 + int(hit[0])
            pts[at] = g
            is_goal[at] = True
        if at != len(pts) - 1:
            return None
        lla = self.env.frame.to_lnglatalt(pts)
        return Route(pts, is_goal, _goal_remaining(pts, is_goal), lla)

    def _plan(self, local: np.ndarray) -> tuple[Route | None, str, str]:
        """Route through ``local`` (K, 3): the first point is the start."""
        if self.planner is None:  # remote routes and no grid: never planned here
            return None, "outside_grid", "this area plans no routes itself (no grid)"
        pts: list[np.ndarray] = [local[:1]]
        goal: list[np.ndarray] = [np.zeros(1, bool)]
        for leg in range(len(local) - 1):
            a, b = local[leg], local[leg + 1]
            # Only the zones whose altitude band meets this leg's altitudes are avoided.
            res = self.planner.plan(a[:2], b[:2], (float(a[2]), float(b[2])))
            if res.status != PlanStatus.OK:
                where = f"leg {leg} (waypoint {leg} -> {leg + 1})"
                return None, str(res.status.value), f"{where}: {res.message}"
            xy = np.asarray(res.path_xy, dtype=np.float64)
            seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
            frac = np.concatenate([[0.0], np.cumsum(seg)]) / max(float(seg.sum()), 1e-9)
            z = a[2] + frac * (b[2] - a[2])
            leg_pts = np.column_stack([xy, z])[1:]
            pts.append(leg_pts)
            flags = np.zeros(len(leg_pts), bool)
            flags[-1] = True
            goal.append(flags)
        points = np.concatenate(pts)
        is_goal = np.concatenate(goal)
        lla = self.env.frame.to_lnglatalt(points)
        return Route(points, is_goal, _goal_remaining(points, is_goal), lla), "ok", ""

    def _set_route(self, row: int, route: Route | None) -> None:
        """``row``'s new route, taken into the flat arrays at their end.

        Rebuilding every route's flat arrays after each change cost a tick
        O(all routes) per registration or replan (at 10,000 drones the worker
        spent much of its time there while drones registered).  A route now
        goes in at the end of the flat arrays and its old points are left
        dead; the arrays are rebuilt only once the dead points outnumber the
        live ones, so a change costs O(its route), amortised.
        """
        self._routes[row] = route
        if self._flat_dirty:
            return  # the next ``_ensure_flat`` rebuilds from ``_routes``
        self._flat_rows(row + 1)
        self._flat_dead += int(self._flat_len[row])
        self._flat_len[row] = 0
        k = 0 if route is None else len(route.points_m)
        if not k:
            return
        if self._flat_used + k > len(self._flat_pts):
            if self._flat_dead > self._flat_used - self._flat_dead:
                self._flat_dirty = True
                return
            self._flat_grow(2 * (self._flat_used + k))
        a, b = self._flat_used, self._flat_used + k
        assert route is not None
        self._flat_pts[a:b] = route.points_m
        self._flat_lla[a:b] = route.points_lla
        self._flat_goal[a:b] = route.is_goal
        self._flat_rem[a:b] = route.goal_rem_m
        self._flat_start[row], self._flat_len[row] = a, k
        self._flat_used = b

    def _ensure_flat(self) -> None:
        """Every route in flat arrays (``_set_route`` keeps them; rebuilt after bulk changes)."""
        if not self._flat_dirty:
            self._flat_rows(len(self._uids))
            return
        n = len(self._uids)
        lens = np.array([len(r.points_m) if r is not None else 0 for r in self._routes], np.int64)
        starts = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
        routes = [r for r in self._routes if r is not None]
        if routes:
            self._flat_pts = np.concatenate([r.points_m for r in routes])
            self._flat_lla = np.concatenate([r.points_lla for r in routes])
            self._flat_goal = np.concatenate([r.is_goal for r in routes])
            self._flat_rem = np.concatenate([r.goal_rem_m for r in routes])
        else:
            self._flat_pts, self._flat_lla = np.zeros((0, 3)), np.zeros((0, 3))
            self._flat_goal, self._flat_rem = np.zeros(0, bool), np.zeros(0)
        self._flat_used, self._flat_dead = int(lens.sum()), 0
        self._flat_start = np.zeros(max(n, 1), np.int64)
        self._flat_len = np.zeros(max(n, 1), np.int64)
        self._flat_start[:n] = starts
        self._flat_len[:n] = lens
        self._flat_dirty = False

    def _flat_rows(self, n: int) -> None:
        """Room for ``n`` rows in the flat index (rows allocated since: no route yet)."""
        have = len(self._flat_start)
        if n <= have:
            return
        more = max(n, 2 * have) - have
        self._flat_start = np.concatenate([self._flat_start, np.zeros(more, np.int64)])
        self._flat_len = np.concatenate([self._flat_len, np.zeros(more, np.int64)])

    def _flat_grow(self, points: int) -> None:
        """Room for ``points`` route points in the flat arrays."""
        used = self._flat_used

        def grown(arr: np.ndarray) -> np.ndarray:
            out = np.zeros((points, *arr.shape[1:]), arr.dtype)
            out[:used] = arr[:used]
            return out

        self._flat_pts, self._flat_lla = grown(self._flat_pts), grown(self._flat_lla)
        self._flat_goal, self._flat_rem = grown(self._flat_goal), grown(self._flat_rem)

    def _advance_waypoints(self, rows: np.ndarray) -> np.ndarray:
        """Move each drone's target past reached waypoints; True where it lands."""
        land = np.zeros(len(rows), bool)
        if not len(rows):
            return land
        p = self._pos[rows]
        cfg = self.config
        # A drone may pass a few close corners within one tick.
        for _ in range(4):
            start, length, wp = self._flat_start[rows], self._flat_len[rows], self._wp[rows]
            tgt_i = start + wp
            tgt = self._flat_pts[tgt_i]
            prev = self._flat_pts[tgt_i - 1]
            is_goal = self._flat_goal[tgt_i]
            d = np.linalg.norm(p - tgt, axis=1)
            seg = tgt - prev
            passed = (np.einsum("ij,ij->i", p - tgt, seg) > 0) & (d < 3 * cfg.corner_radius_m)
            reached = np.where(
                is_goal, d <= cfg.waypoint_radius_m, (d <= cfg.corner_radius_m) | passed
            )
            reached &= ~land
            last = wp >= length - 1
            land |= reached & last
            step = reached & ~last
            if not step.any():
                break
            self._wp[rows[step]] += 1
        return land

    def _replan_strays(self, rows: np.ndarray, now_s: float) -> None:
        """New route for drones far off theirs or with an NFZ in the way."""
        if not len(rows):
            return
        cfg = self.config
        start, wp = self._flat_start[rows], self._wp[rows]
        tgt = self._flat_pts[start + wp]
        prev = self._flat_pts[start + wp - 1]
        p = self._pos[rows]
        _, off = nearest_on_segments(p[:, :2], prev[:, :2], tgt[:, :2])
        cool = now_s - self._last_replan[rows] >= cfg.replan_cooldown_s
        need = cool & (off > cfg.stray_m)
        marked = self._zone_mark[rows]
        need |= marked
        self._zone_mark[rows[marked]] = False
        check = cool & ~need
        if check.any():
            clear = self.env.segments_clear(p[check], tgt[check])
            need[np.nonzero(check)[0][~clear]] = True
        for row in rows[need]:
            self._replan(int(row), now_s)

    def _replan(self, row: int, now_s: float) -> None:
        route = self._routes[row]
        assert route is not None
        self._last_replan[row] = now_s
        goals = route.points_m[self._wp[row] :][route.is_goal[self._wp[row] :]]
        exit_m = self._zone_exit(self._pos[row])
        pts = np.vstack([self._pos[row] if exit_m is None else exit_m, goals])
        uid = self._uids[row]
        if self._leaves_box(pts):
            # The replicas plan it; the drone flies its old route meanwhile.
            self._ask(row, self.env.frame.to_lnglatalt(pts), pts, replan=True)
            self._emit(now_s, "replan_asked", uid)
            return
        new, status, message = self._plan(pts)
        if new is None:
            if self._route_blocked(row):
                # No way round, and the old way crosses a zone (a live one over the goal):
                # hold clear of it rather than fly on into it.
                self._status[row] = DroneStatus.NO_ROUTE
                self._reason[row] = f"no route: {message}; holding clear of the zone"
                self._emit(now_s, "no_route", uid, status=status, message=message)
                return
            self._emit(now_s, "replan_failed", uid, status=status, message=message)
            return
        if exit_m is not None:  # the straight way out first, then the planned route
            p = np.vstack([self._pos[row], new.points_m])
            g = np.concatenate([[False], new.is_goal])
            new = Route(p, g, _goal_remaining(p, g), self.env.frame.to_lnglatalt(p))
        self._set_route(row, new)
        self._route_ver[row] += 1
        self._wp[row] = 1
        # The new route's shape goes with the event: a log shows what the drone flies.
        route = np.round(new.points_lla, 7).tolist()
        self._emit(now_s, "replan", uid, length_m=round(new.length_m, 2), route=route)

    def _route_blocked(self, row: int) -> bool:
        """Does the rest of the drone's route, from where it is, cross a zone in force?"""
        route = self._routes[row]
        if route is None:
            return False
        rest = np.vstack([self._pos[row], route.points_m[self._wp[row] :]])
        if len(rest) < 2:
            return False
        return not bool(self.env.segments_clear(rest[:-1], rest[1:]).all())

    # --- live geofences --------------------------------------------------------------

    def _zone_clock(self, now_s: float) -> None:
        """Zones whose start has come go into force; those past their end are removed."""
        self._now_s = max(self._now_s, float(now_s))
        if not self._zones:
            return
        zones = {k: z for k, z in self._zones.items() if not z.expired_at(self._now_s)}
        on = tuple(k for k, z in zones.items() if z.active_at(self._now_s))
        if on != self._zones_on or len(zones) != len(self._zones):
            self._apply_zones(zones, self._now_s)

    def _apply_zones(
        self,
        zones: dict[str, LiveZone],
        now_s: float,
        changed: LiveZone | None = None,
        mark: bool = True,
    ) -> None:
        """Put ``zones`` in force as of ``now_s``: a new environment and planner if the
        set in force differs, and replans for the drones the newly in-force zones touch.
        Everything is built before anything is replaced, so a failure changes nothing."""
        on = tuple(k for k, z in zones.items() if z.active_at(now_s))
        new = [zones[k] for k in on if k not in self._zones_on or zones[k] is changed]
        if on != self._zones_on or new:
            polys, bands = [zones[k].polygon_m for k in on], [zones[k].band for k in on]
            n_old = len(self._zones_on)
            # Zones only added after those in force, none of them changed: the grid and
            # the planner's clearance are updated round the new ones (a few per cent of
            # a rebuild, which every member of every area the zone reaches would do at once).
            grows = (
                on[:n_old] == self._zones_on
                and all(zones[k] is self._zones[k] for k in self._zones_on)
                and isinstance(self.planner, RoutePlanner)
            )
            if grows:
                env = self._base_env.with_zones(polys, bands, over=self.env, already=n_old)
                planner = self.planner.with_grid(env.grid)
            else:
                env = self._base_env.with_zones(polys, bands)
                planner = env.planner()
            self.env, self.planner = env, planner
        self._zones, self._zones_on = zones, on
        for z in new if mark else ():
            self._mark_zone_replans(z)

    def _mark_zone_replans(self, zone: LiveZone) -> None:
        """Mark every routed drone whose remaining route, from where it is, comes within
        the NFZ margin of ``zone`` (at altitudes its band covers): vectorised over every
        remaining segment of every route, one shapely predicate call."""
        n = len(self._uids)
        if not n:
            return
        self._ensure_flat()
        st = self._status[:n]
        routed = np.isin(st, (DroneStatus.ACTIVE, DroneStatus.REGISTERED))
        rows = np.nonzero(routed & (self._flat_len[:n] > 0))[0]
        if not len(rows):
            return
        start, length = self._flat_start[rows], self._flat_len[rows]
        wp = np.clip(self._wp[rows], 1, np.maximum(length - 1, 1))
        # Segments: position -> target, then target onwards to the route's end.
        count = length - wp  # route segments from the target on, plus the drone's own
        seg_row = np.repeat(np.arange(len(rows)), count)
        first = np.repeat(np.cumsum(count) - count, count)
        k = np.arange(len(seg_row)) - first  # 0 = the drone's own leg
        b_idx = start[seg_row] + wp[seg_row] + k
        a_idx = b_idx - 1
        b = self._flat_pts[np.minimum(b_idx, len(self._flat_pts) - 1)]
        a = self._flat_pts[a_idx].copy()
        # A drone not yet heard from (REGISTERED) is taken from its route's start.
        own = (k == 0) & (self._status[rows[seg_row]] == DroneStatus.ACTIVE)
        a[own] = self._pos[rows[seg_row[own]]]
        keep = b_idx < (start + length)[seg_row]
        a, b, seg_row = a[keep], b[keep], seg_row[keep]
        zone_buf = zone.polygon_m.buffer(self.env.settings.nfz_margin_m)
        lines = shapely.linestrings(np.stack([a[:, :2], b[:, :2]], axis=1))
        hit = shapely.intersects(lines, zone_buf)
        if zone.lower_m is not None or zone.upper_m is not None:
            lo = -math.inf if zone.lower_m is None else zone.lower_m - VERTICAL_MARGIN_M
            hi = math.inf if zone.upper_m is None else zone.upper_m + VERTICAL_MARGIN_M
            hit &= (np.minimum(a[:, 2], b[:, 2]) <= hi) & (np.maximum(a[:, 2], b[:, 2]) >= lo)
        self._zone_mark[rows[seg_row[hit]]] = True

    def _zone_exit(self, pos_m: np.ndarray) -> np.ndarray | None:
        """Where a drone at ``pos_m`` inside a zone in force leaves it the shortest way:
        the nearest point of the zones it is in, grown by the NFZ margin and a cell
        (None if it is in none)."""
        nfz = self.env.nfz
        if not len(nfz.polygons):
            return None
        zi = nfz.tree.query(shapely.Point(pos_m[:2]), predicate="within")
        zi = zi[nfz.applies(zi, np.full(len(zi), pos_m[2]))]
        if not len(zi):
            return None
        grow = self.env.settings.nfz_margin_m
        if self.env.grid is not None:
            grow += math.sqrt(2.0) * self.env.grid.cell_size_m
        region = shapely.union_all(nfz.polygons[zi]).buffer(grow)
        line = shapely.shortest_line(region.boundary, shapely.Point(pos_m[:2]))
        x, y = shapely.get_coordinates(line)[0]
        return np.array([x, y, pos_m[2]])

    def _rows_mask(self, uids: Sequence[str], n: int) -> np.ndarray:
        """Rows of the registered drones among ``uids`` (unknown uids are ignored)."""
        rows = np.fromiter((self._row.get(u, -1) for u in uids), np.int64, len(uids))
        mask = np.zeros(n, bool)
        mask[rows[rows >= 0]] = True
        return mask

    def _guidance(
        self,
        rows: np.ndarray,
        obstacle_of_row: np.ndarray,
        lead_s: np.ndarray | None = None,
        now_s: float | None = None,
    ) -> Guidance:
        idx = self._flat_start[rows] + self._wp[rows]
        tgt = self._flat_pts[idx]
        p = self._pos[rows]
        if lead_s is not None:
            p = p + self._vel[rows] * lead_s[:, None]
        goal_dist = np.linalg.norm(p - tgt, axis=1) + self._flat_rem[idx]
        # The previous time step's position: the drone's last steering, if recent.
        prev = None
        if now_s is not None:
            recent = now_s - self._prev_t[rows] <= PREVIOUS_STEP_MAX_S
            prev = np.where(recent[:, None], self._prev_pos[rows], np.nan)
        return Guidance(
            p,
            self._vel[rows],
            tgt,
            self._flat_pts[idx - 1],
            goal_dist,
            obstacle_of_row[rows],
            prev,
        )

    def _obstacle_state(
        self, rows: np.ndarray, age: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions now, velocities and uncertainty of the drones at ``rows``."""
        cfg = self.config
        dt = np.maximum(age[rows], 0.0)
        # What a drone flies without a link: its last command (or, never
        # commanded, what it reported) for the hold time, then it brakes.
        v = np.where(self._cmd_valid[rows, None], self._cmd_vel[rows], self._vel[rows])
        silent = dt > cfg.stale_after_s
        v = np.where(silent[:, None], v, self._vel[rows])
        # A drone heard from lately flies on as it reported (for at most the
        # hold time, should ``stale_after_s`` be set longer than it); a silent
        # one by the drone's link-loss rule.
        pos, vel = dead_reckon(
            self._pos[rows],
            v,
            np.where(silent, dt, np.minimum(dt, LINK_LOSS_HOLD_S)),
            cfg.max_accel_mps2,
        )
        inflate = np.where(
            silent, np.minimum(cfg.silent_growth_mps * dt, cfg.silent_max_inflate_m), 0.0
        )
        return pos, vel, inflate

    def _detect_rogues(self, fresh: np.ndarray, now_s: float) -> None:
        """Flag drones whose velocity disagrees with their last command."""
        n = len(fresh)
        rows = np.nonzero(fresh & self._cmd_valid[:n])[0]
        if not len(rows):
            return
        cfg = self.config
        # What the drone model reaches in one tick from where the command found it.
        expected = track_velocity(
            self._cmd_basis_vel[rows], self._cmd_vel[rows], TICK_S, cfg.max_accel_mps2
        )
        off = np.linalg.norm(self._vel[rows] - expected, axis=1) > cfg.rogue_tolerance_mps
        self._rogue_count[rows] = np.where(off, self._rogue_count[rows] + 1, 0)
        now_rogue = self._rogue_count[rows] >= cfg.rogue_ticks
        calm = ~off
        changed = rows[(now_rogue & ~self._rogue[rows]) | (calm & self._rogue[rows])]
        self._rogue[rows[now_rogue]] = True
        self._rogue[rows[calm]] = False
        for row in changed:
            state = "rogue" if self._rogue[row] else "cooperative"
            self._emit(now_s, state, self._uids[row])


#: The per-drone arrays of an ``Area`` (``_grow``, ``export_state``).
_STATE_ARRAYS = (
    "_pos", "_vel", "_t_seen", "_status", "_wp", "_cmd_vel", "_cmd_basis_vel",
    "_cmd_valid", "_rogue_count", "_rogue", "_last_replan", "_cls", "_prev_pos", "_prev_t",
    "_zone_mark",
)  # fmt: skip
#: Those of them whose empty rows hold -inf (a time never seen), not 0.
_NEG_INF_ARRAYS = ("_t_seen", "_last_replan", "_prev_t")


def _registration_problem(reg: Registration) -> str | None:
    if not isinstance(reg.uid, str) or not reg.uid:
        return "uid must be a non-empty string"
    wps = np.asarray(reg.waypoints)
    if wps.ndim != 2 or wps.shape[1] != 3 or len(wps) < 2:
        return f"drone {reg.uid!r}: waypoints must be K >= 2 rows of (lng, lat, alt)"
    if not np.issubdtype(wps.dtype, np.number) or not np.isfinite(wps).all():
        return f"drone {reg.uid!r}: waypoints must be finite numbers"
    if (np.abs(wps[:, 0]) > 180).any() or (np.abs(wps[:, 1]) > 84).any():
        return f"drone {reg.uid!r}: waypoint lng/lat out of range"
    if not math.isfinite(reg.time_s):
        return f"drone {reg.uid!r}: registration time must be finite"
    if reg.drone_class is not None and (why := drone_class_problem(reg.drone_class)):
        return f"drone {reg.uid!r}: drone class {why}"
    return None


def _goal_remaining(points: np.ndarray, is_goal: np.ndarray) -> np.ndarray:
    """Distance along the polyline from each point to the next goal point."""
    seg = np.concatenate([np.linalg.norm(np.diff(points, axis=0), axis=1), [0.0]])
    rem = np.zeros(len(points))
    acc = 0.0
    for i in range(len(points) - 1, -1, -1):  # route points, not drones
        acc = 0.0 if is_goal[i] else acc + seg[i]
        rem[i] = acc
    return rem
