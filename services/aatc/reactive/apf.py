"""The reactive layer: an artificial potential field, vectorised over drones.

Each tick, for every commanded drone of an area at once:

1. ``find_obstacles`` gathers what repels each drone: its nearest drones (a
   k-d tree, never an O(N^2) pair loop), the nearest point of every manned
   aircraft's predicted track, and the nearest point of the no-fly zones
   (an STR-tree over the polygons) among the zones whose altitude band
   covers the drone's altitude.
2. ``potential`` / ``potential_gradient`` evaluate the potential (see
   ``aatc.reactive.constants``; its return term is the 2017 one, a repulsion
   from the drone's position at the previous tick, or the project's
   along-the-segment push, by ``APFConstants.return_mode``) exactly; the unit
   tests check the gradient against central finite differences of the
   potential, for both return terms.
3. ``command_velocities`` turns ``-grad U`` into a velocity: the 2017 rule
   ``speed = min(max_speed, d_goal)``, plus the additions documented in
   ``docs/architecture.md``: a keep-right circulation term that breaks the
   symmetric deadlocks of a pure potential field, and approach-speed caps
   that keep every drone able to stop short of the separation distance.

Pure numpy/scipy/shapely: no I/O, no clocks, no Zenoh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy.spatial import cKDTree

from aatc.constants import DRONE_RADIUS_M, MAX_SPEED_MPS, SEPARATION_M
from aatc.drone import clip_speed, nearest_on_segments
from aatc.geo.bands import VERTICAL_MARGIN_M, zone_bands
from aatc.reactive.constants import APFConstants

__all__ = [
    "DroneObstacles",
    "Guidance",
    "MannedObstacles",
    "NFZObstacles",
    "ObstacleTerms",
    "command_velocities",
    "find_obstacles",
    "potential",
    "potential_gradient",
]

#: Repulsion is evaluated at no less than this above d_safe, so the field stays
#: finite (and pointing away) even when a drone is pushed inside d_safe.
_MIN_EXCESS_M = 0.5


@dataclass(frozen=True)
class Guidance:
    """Where each commanded drone is and where its route wants it to go.

    ``obstacle_row`` is the drone's own row in ``DroneObstacles`` (so that it
    does not repel itself), or -1.  ``prev_m`` is where each drone was at the
    previous time step (the 2017 return term repels it from there), NaN for a
    drone with none (its first command); None: no drone has one.
    """

    pos_m: np.ndarray  # (N, 3)
    vel_mps: np.ndarray  # (N, 3)
    target_m: np.ndarray  # (N, 3) next route waypoint
    last_m: np.ndarray  # (N, 3) route waypoint passed last
    goal_dist_m: np.ndarray  # (N,) distance along the route to the next goal waypoint
    obstacle_row: np.ndarray  # (N,) int
    prev_m: np.ndarray | None = None  # (N, 3) position at the previous tick, NaN = none


@dataclass(frozen=True)
class DroneObstacles:
    """Every airborne drone of the area, seen as an obstacle."""

    pos_m: np.ndarray  # (M, 3)
    vel_mps: np.ndarray  # (M, 3)
    #: Added to the drone's body: the position uncertainty of a silent drone.
    inflate_m: np.ndarray  # (M,)
    #: False for drones that do not follow commands (rogue, silent): they will
    #: not brake for us, so we must leave the whole gap to ourselves.
    cooperative: np.ndarray  # (M,) bool

    @classmethod
    def empty(cls) -> DroneObstacles:
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=bool))


@dataclass(frozen=True)
class MannedObstacles:
    """Predicted tracks of manned aircraft: positions at a few future times."""

    track_m: np.ndarray  # (A, S, 3) positions from now to now + horizon
    vel_mps: np.ndarray  # (A, 3) current velocities

    @classmethod
    def empty(cls) -> MannedObstacles:
        return cls(np.zeros((0, 2, 3)), np.zeros((0, 3)))


@dataclass(frozen=True)
class NFZObstacles:
    """No-fly zone polygons in local metres with their spatial index and altitude bands.

    A zone repels a drone only where its band (widened by
    ``aatc.geo.bands.VERTICAL_MARGIN_M``) covers the drone's altitude, as the
    route planner and the bench's intrusion check count it.
    """

    polygons: np.ndarray  # (Z,) shapely Polygons
    boundaries: np.ndarray  # (Z,) their boundary line strings
    tree: shapely.STRtree
    lower_m: np.ndarray | None = None  # (Z,) floors, -inf = none; None = all floor to sky
    upper_m: np.ndarray | None = None  # (Z,) ceilings, +inf = none

    @classmethod
    def build(
        cls,
        polygons: list[shapely.Polygon],
        bands_m: list[tuple[float | None, float | None]] | None = None,
    ) -> NFZObstacles:
        polys = np.array(polygons, dtype=object)
        lo, hi = zone_bands(bands_m, len(polys))
        limited = bool(np.isfinite(lo).any() or np.isfinite(hi).any())
        return cls(
            polys,
            shapely.boundary(polys) if len(polys) else polys,
            shapely.STRtree(polys),
            lo if limited else None,
            hi if limited else None,
        )

    def applies(self, zone: np.ndarray, alt_m: np.ndarray) -> np.ndarray:
        """(P,) bool: zone ``zone[p]`` applies at altitude ``alt_m[p]`` (pairs, not a matrix)."""
        if self.lower_m is None or self.upper_m is None:
            return np.ones(len(zone), dtype=bool)
        lo = self.lower_m[zone] - VERTICAL_MARGIN_M
        hi = self.upper_m[zone] + VERTICAL_MARGIN_M
        return (alt_m >= lo) & (alt_m <= hi)

    def segments_clear(self, a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
        """(N,) bool: the segment a -> b ((N, 3) metres) crosses no zone its altitudes meet."""
        a = np.asarray(a_m, dtype=np.float64).reshape(-1, 3)
        b = np.asarray(b_m, dtype=np.float64).reshape(-1, 3)
        clear = np.ones(len(a), dtype=bool)
        if not len(a) or not len(self.polygons):
            return clear
        lines = shapely.linestrings(np.stack([a[:, :2], b[:, :2]], axis=1))
        si, zi = self.tree.query(lines, predicate="intersects")
        if len(si):
            if self.lower_m is not None and self.upper_m is not None:
                lo = np.minimum(a[si, 2], b[si, 2])
                hi = np.maximum(a[si, 2], b[si, 2])
                hit = (lo <= self.upper_m[zi] + VERTICAL_MARGIN_M) & (
                    hi >= self.lower_m[zi] - VERTICAL_MARGIN_M
                )
                si = si[hit]
            clear[si] = False
        return clear


@dataclass(frozen=True)
class ObstacleTerms:
    """The obstacle points each drone's potential is built from, this tick."""

    # k nearest drones: positions, velocities, inflation, cooperation, presence
    nb_pos_m: np.ndarray  # (N, k, 3)
    nb_vel_mps: np.ndarray  # (N, k, 3)
    nb_inflate_m: np.ndarray  # (N, k)
    nb_coop: np.ndarray  # (N, k) bool
    nb_valid: np.ndarray  # (N, k) bool
    # nearest point of each manned aircraft's predicted track
    mn_point_m: np.ndarray  # (N, A, 3)
    mn_vel_mps: np.ndarray  # (N, A, 3)
    mn_valid: np.ndarray  # (N, A) bool
    # nearest no-fly-zone boundary point (z = the drone's own altitude)
    nfz_point_m: np.ndarray  # (N, 3)
    nfz_inside: np.ndarray  # (N,) bool
    nfz_valid: np.ndarray  # (N,) bool


def find_obstacles(
    pos_m: np.ndarray,
    obstacle_row: np.ndarray,
    drones: DroneObstacles,
    manned: MannedObstacles,
    nfz: NFZObstacles | None,
    c: APFConstants,
    drone_tree: cKDTree | None = None,
) -> ObstacleTerms:
    """Nearest obstacles of every drone at ``pos_m`` within their influence."""
    n = len(pos_m)
    k = int(c.neighbours)
    nb_pos = np.zeros((n, k, 3))
    nb_vel = np.zeros((n, k, 3))
    nb_inf = np.zeros((n, k))
    nb_coop = np.ones((n, k), dtype=bool)
    nb_valid = np.zeros((n, k), dtype=bool)
    m = len(drones.pos_m)
    if n and m:
        tree = drone_tree if drone_tree is not None else cKDTree(drones.pos_m)
        kq = min(k + 1, m)
        reach = c.influence_m + (float(drones.inflate_m.max()) if m else 0.0)
        dist, idx = tree.query(pos_m, k=kq, distance_upper_bound=reach)
        dist = dist.reshape(n, kq)
        idx = idx.reshape(n, kq)
        ok = (idx < m) & (idx != obstacle_row[:, None])
        # Drop self (at most one column per row) and keep the k nearest others.
        order = np.argsort(~ok, axis=1, kind="stable")[:, :k]
        idx = np.take_along_axis(idx, order, axis=1)
        ok = np.take_along_axis(ok, order, axis=1)
        cols = idx.shape[1]
        safe_idx = np.where(ok, idx, 0)
        nb_pos[:, :cols] = drones.pos_m[safe_idx]
        nb_vel[:, :cols] = drones.vel_mps[safe_idx]
        nb_inf[:, :cols] = drones.inflate_m[safe_idx]
        nb_coop[:, :cols] = drones.cooperative[safe_idx]
        nb_valid[:, :cols] = ok
        # Clearance beyond influence after inflation does not count.
        clear = np.linalg.norm(pos_m[:, None, :] - nb_pos, axis=2) - nb_inf
        nb_valid &= clear < c.influence_m

    a = len(manned.track_m)
    mn_point = np.zeros((n, a, 3))
    mn_vel = np.zeros((n, a, 3))
    mn_valid = np.zeros((n, a), dtype=bool)
    if n and a:
        mn_point = _nearest_on_polylines(pos_m, manned.track_m)
        mn_vel = np.broadcast_to(manned.vel_mps[None], (n, a, 3)).copy()
        mn_valid = np.linalg.norm(pos_m[:, None, :] - mn_point, axis=2) < c.manned_influence_m

    nfz_point = np.zeros((n, 3))
    nfz_inside = np.zeros(n, dtype=bool)
    nfz_valid = np.zeros(n, dtype=bool)
    if n and nfz is not None and len(nfz.polygons):
        pts = shapely.points(pos_m[:, 0], pos_m[:, 1])
        di, zi = nfz.tree.query(pts, predicate="dwithin", distance=c.nfz_influence_m)
        # Only zones whose altitude band covers the drone's altitude repel it.
        keep = nfz.applies(zi, pos_m[di, 2])
        di, zi = di[keep], zi[keep]
        if len(di):
            lines = shapely.shortest_line(nfz.boundaries[zi], pts[di])
            near = shapely.get_coordinates(lines).reshape(-1, 2, 2)[:, 0, :]
            inside = shapely.contains_xy(nfz.polygons[zi], pos_m[di, 0], pos_m[di, 1])
            gap = np.linalg.norm(pos_m[di, :2] - near, axis=1)
            signed = np.where(inside, -gap, gap)
            # Per drone keep the pair with the least signed clearance.
            order = np.lexsort((signed, di))
            first = np.ones(len(order), dtype=bool)
            first[1:] = di[order][1:] != di[order][:-1]
            sel = order[first]
            rows = di[sel]
            nfz_point[rows, :2] = near[sel]
            nfz_point[rows, 2] = pos_m[rows, 2]
            nfz_inside[rows] = inside[sel]
            nfz_valid[rows] = True
    return ObstacleTerms(
        nb_pos, nb_vel, nb_inf, nb_coop, nb_valid, mn_point, mn_vel, mn_valid,
        nfz_point, nfz_inside, nfz_valid,
    )  # fmt: skip


def potential(p: np.ndarray, g: Guidance, t: ObstacleTerms, c: APFConstants) -> np.ndarray:
    """U at positions ``p`` (N, 3) for fixed obstacle points ``t``: (N,)."""
    u = c.attraction * np.linalg.norm(p - g.target_m, axis=1)
    if c.return_mode == "2017":
        # -rho_ret * |p - p_prev|: the 2017 term, 0 for a drone with no previous position.
        prev, has = _previous(g)
        u -= c.return_gain * np.where(has, np.linalg.norm(p - prev, axis=1), 0.0)
    else:
        seg = _unit(g.target_m - g.last_m)
        u -= c.return_gain * np.einsum("ij,ij->i", p - g.last_m, seg)
    for excess, _away, gain, valid in _repulsion_terms(p, t, c):
        u += np.where(valid, gain / np.maximum(excess, _MIN_EXCESS_M), 0.0).sum(axis=-1)
    return u


def potential_gradient(p: np.ndarray, g: Guidance, t: ObstacleTerms, c: APFConstants) -> np.ndarray:
    """Exact grad U at ``p`` (N, 3), matching ``potential``."""
    return _gradient(p, g, c, list(_repulsion_forces(p, g, t, c)))


def _gradient(p: np.ndarray, g: Guidance, c: APFConstants, repulsions: list) -> np.ndarray:
    grad = c.attraction * _unit(p - g.target_m)
    grad -= c.return_gain * _return_direction(p, g, c)
    for mag, away, _ahead in repulsions:
        grad -= np.einsum("nk,nkj->nj", mag, away)
    return grad


def command_velocities(
    g: Guidance,
    t: ObstacleTerms,
    c: APFConstants,
    max_speed_mps: float = MAX_SPEED_MPS,
    separation_m: float = SEPARATION_M,
) -> np.ndarray:
    """The recommended velocity of every drone: (N, 3) m/s."""
    n = len(g.pos_m)
    if n == 0:
        return np.zeros((0, 3))
    repulsions = list(_repulsion_forces(g.pos_m, g, t, c))
    force = -_gradient(g.pos_m, g, c, repulsions)
    heading = _unit(g.target_m - g.pos_m)
    # Keep-right circulation around obstacles ahead; along-the-wall for NFZs.
    for kind, (mag, away, ahead) in zip(("drone", "manned", "nfz"), repulsions, strict=True):
        right = np.stack([-away[..., 1], away[..., 0], np.zeros_like(mag)], axis=-1)
        right = _unit(right)
        if kind == "nfz":
            weight = mag * np.sign(np.einsum("nkj,nj->nk", right, heading))
        else:
            weight = mag * np.clip(ahead, 0.0, None)
        force += c.circulation * np.einsum("nk,nkj->nj", weight, right)

    speed = np.minimum(max_speed_mps, g.goal_dist_m)
    speed = np.minimum(speed, np.sqrt(2.0 * c.brake_accel_mps2 * np.maximum(g.goal_dist_m, 0.0)))
    vel = _unit(force) * speed[:, None]

    # Approach caps: never close on an obstacle faster than we could stop.
    p = g.pos_m
    for j in range(t.nb_pos_m.shape[1]):
        toward = t.nb_pos_m[:, j] - p
        dist = np.linalg.norm(toward, axis=1)
        w = _unit(toward)
        gap = dist - t.nb_inflate_m[:, j] - separation_m - c.brake_buffer_m
        coop = t.nb_coop[:, j]
        allowed = _stop_speed(np.where(coop, 0.5, 1.0) * gap, c)
        their_closing = np.einsum("ij,ij->i", t.nb_vel_mps[:, j], -w)
        allowed = np.where(coop, allowed, allowed - np.maximum(their_closing, 0.0))
        vel = _cap_toward(vel, w, allowed, t.nb_valid[:, j])
    for j in range(t.mn_point_m.shape[1]):
        toward = t.mn_point_m[:, j] - p
        gap = np.linalg.norm(toward, axis=1) - c.manned_safe_distance_m - separation_m
        vel = _cap_toward(vel, _unit(toward), _stop_speed(gap, c), t.mn_valid[:, j])
    toward = t.nfz_point_m - p
    gap = np.where(t.nfz_inside, -1.0, 1.0) * np.linalg.norm(toward, axis=1)
    w = np.where(t.nfz_inside[:, None], -1.0, 1.0) * _unit(toward)
    gap = gap - c.nfz_safe_distance_m - DRONE_RADIUS_M
    vel = _cap_toward(vel, w, _stop_speed(gap, c), t.nfz_valid)

    return clip_speed(vel, max_speed_mps)


# --- details ------------------------------------------------------------------


def _previous(g: Guidance) -> tuple[np.ndarray, np.ndarray]:
    """Each drone's previous position (0 where it has none) and whether it has one."""
    if g.prev_m is None:
        return np.zeros_like(g.pos_m), np.zeros(len(g.pos_m), dtype=bool)
    has = np.isfinite(g.prev_m).all(axis=1)
    return np.where(has[:, None], g.prev_m, 0.0), has


def _return_direction(p: np.ndarray, g: Guidance, c: APFConstants) -> np.ndarray:
    """-grad(U_ret) / rho_ret at ``p``: the unit direction of the return force.

    ``"2017"``: U_ret = -rho_ret |p - p_prev|, so the force is rho_ret times the
    unit vector from the previous position to ``p`` (none where the drone has no
    previous position, or has not moved: the gradient is undefined at p_prev
    and taken as 0 there).  ``"segment"``: U_ret = -rho_ret (p - last) . s with
    s the segment's unit direction, so the force is rho_ret s.
    """
    if c.return_mode == "2017":
        prev, has = _previous(g)
        return np.where(has[:, None], _unit(p - prev), 0.0)
    return _unit(g.target_m - g.last_m)


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(norm > 1e-12, v / np.where(norm > 1e-12, norm, 1.0), 0.0)


def _stop_speed(gap_m: np.ndarray, c: APFConstants) -> np.ndarray:
    """Largest speed from which reaction plus braking fits inside ``gap_m``.

    Solves s*tau + s^2 / (2 a) = gap; a negative gap asks to back off.
    """
    a, tau = c.brake_accel_mps2, c.reaction_s
    pos = a * (-tau + np.sqrt(tau * tau + 2.0 * np.maximum(gap_m, 0.0) / a))
    return np.where(gap_m > 0, pos, gap_m / tau)


def _cap_toward(
    vel: np.ndarray, w: np.ndarray, allowed: np.ndarray, valid: np.ndarray
) -> np.ndarray:
    comp = np.einsum("ij,ij->i", vel, w)
    excess = np.where(valid, np.maximum(comp - allowed, 0.0), 0.0)
    return vel - excess[:, None] * w


def _repulsion_terms(p: np.ndarray, t: ObstacleTerms, c: APFConstants):
    """Per obstacle kind: (excess, away, gain, valid), shaped (N, k) / (N, k, 3).

    ``excess`` is d_obst - d_safe, with d_obst signed (negative inside a
    no-fly zone) and reduced by a silent drone's uncertainty; ``away`` is the
    gradient of d_obst: the unit vector pushing the drone away.
    """
    inside = np.where(t.nfz_inside, -1.0, 1.0)[:, None]
    kinds = (
        (t.nb_pos_m, 1.0, t.nb_inflate_m + c.safe_distance_m, c.repulsion, t.nb_valid),
        (t.mn_point_m, 1.0, c.manned_safe_distance_m, c.manned_repulsion, t.mn_valid),
        (t.nfz_point_m[:, None, :], inside, c.nfz_safe_distance_m, c.nfz_repulsion,
         t.nfz_valid[:, None]),
    )  # fmt: skip
    for pts, sign, offset, gain, valid in kinds:
        rel = p[:, None, :] - pts
        excess = sign * np.linalg.norm(rel, axis=2) - offset
        yield excess, np.asarray(sign, dtype=float)[..., None] * _unit(rel), gain, valid


def _repulsion_forces(p: np.ndarray, g: Guidance, t: ObstacleTerms, c: APFConstants):
    """Per kind: (|force| (N,k), unit away from the obstacle (N,k,3), ahead (N,k)).

    Inside d_safe the force stays at its cap (the potential is clamped flat
    there) so that a drone pushed too close is still pushed out.  ``ahead`` is
    the cosine between the heading to the target and the direction to the
    obstacle: the circulation acts on obstacles in front.
    """
    heading = _unit(g.target_m - p)
    for excess, away, gain, valid in _repulsion_terms(p, t, c):
        mag = np.where(valid, gain / np.maximum(excess, _MIN_EXCESS_M) ** 2, 0.0)
        ahead = np.einsum("nkj,nj->nk", -away, heading)
        yield mag, away, ahead


def _nearest_on_polylines(p: np.ndarray, tracks: np.ndarray) -> np.ndarray:
    """Nearest point to each p (N, 3) on each polyline (A, S, 3): (N, A, 3)."""
    a0 = tracks[None, :, :-1, :]  # (1, A, S-1, 3)
    a1 = tracks[None, :, 1:, :]
    s, dist = nearest_on_segments(p[:, None, None, :], a0, a1)  # (N, A, S-1)
    q = a0 + s[..., None] * (a1 - a0)
    best = np.argmin(dist, axis=2)  # (N, A)
    return np.take_along_axis(q, best[:, :, None, None], axis=2)[:, :, 0, :]
