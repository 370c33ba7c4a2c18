"""Oscillation near no-fly zones, counted from a bench event log's frames.

The 2017 report added its return potential to stop drones oscillating near
no-fly zones; this is the measure ``docs/tuning.md`` compares the return
terms with.  **An oscillation** is a heading reversal: between two
consecutive frames (ticks, 1 s apart) in which a drone was given a velocity
command of at least ``min_speed_mps`` horizontally, the horizontal direction
of its command turned by more than ``min_turn_deg`` (90 degrees), while the
drone was (at the later frame) within ``within_m`` (50 m) horizontally of a
no-fly zone whose altitude band covers its altitude.  The commanded velocity
is used, not the flown one: the reactive layer's output is what oscillates,
and the drone's acceleration limit smooths the flown track.
``heading_reversals`` takes any velocities, so the flown ones
(``velocity="flown"``) can be counted the same way.

Pure: numpy and shapely, no I/O.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely

from aatc.reactive.apf import NFZObstacles
from aatc.service.types import CommandKind

__all__ = [
    "NEAR_ZONE_M",
    "REVERSAL_DEG",
    "heading_reversals",
    "log_arrays",
    "near_zones",
    "oscillations_of_log",
]

#: Within this horizontal distance of a zone a reversal counts.
NEAR_ZONE_M = 50.0
#: A turn of more than this between consecutive ticks is a reversal.
REVERSAL_DEG = 90.0
#: Slower commands (hovering, braking to a stop) have no meaningful heading.
MIN_SPEED_MPS = 0.5


def heading_reversals(
    vel: np.ndarray,
    moving: np.ndarray,
    near: np.ndarray,
    min_speed_mps: float = MIN_SPEED_MPS,
    min_turn_deg: float = REVERSAL_DEG,
) -> np.ndarray:
    """Per drone, how many heading reversals near a zone: (N,) int.

    ``vel`` (T, N, 2 or 3) velocities per frame (only x, y are used),
    ``moving`` (T, N) bool: the velocity counts at that frame (e.g. it is a
    velocity command), ``near`` (T, N) bool: the drone is near a zone then.
    """
    v = np.asarray(vel, dtype=np.float64)[..., :2]
    if v.shape[0] < 2:
        return np.zeros(v.shape[1] if v.ndim == 3 else 0, dtype=np.int64)
    speed = np.linalg.norm(v, axis=-1)
    ok = np.asarray(moving, dtype=bool) & (speed >= min_speed_mps)
    dot = np.einsum("tnj,tnj->tn", v[1:], v[:-1])
    cos = dot / np.where(ok[1:] & ok[:-1], speed[1:] * speed[:-1], 1.0)
    turned = cos < np.cos(np.radians(min_turn_deg))
    hit = turned & ok[1:] & ok[:-1] & np.asarray(near, dtype=bool)[1:]
    return hit.sum(axis=0).astype(np.int64)


def near_zones(pos_m: np.ndarray, nfz: NFZObstacles, within_m: float = NEAR_ZONE_M) -> np.ndarray:
    """(T, N) bool: each position (T, N, 3) metres is within ``within_m`` of a zone
    (horizontally, inside counting as 0) whose altitude band covers its altitude."""
    p = np.asarray(pos_m, dtype=np.float64)
    shape = p.shape[:-1]
    flat = p.reshape(-1, 3)
    out = np.zeros(len(flat), dtype=bool)
    if len(flat) and len(nfz.polygons):
        pts = shapely.points(flat[:, 0], flat[:, 1])
        pi, zi = nfz.tree.query(pts, predicate="dwithin", distance=within_m)
        keep = nfz.applies(zi, flat[pi, 2])
        out[pi[keep]] = True
    return out.reshape(shape)


def log_arrays(log: dict[str, Any], to_local) -> dict[str, np.ndarray]:
    """From an event log entry (``events.json``'s ``scenarios[i]``), per frame and
    drone: ``pos`` metres (T, N, 3) via ``to_local(lng, lat, alt)``, ``flown`` and
    ``command`` velocities (T, N, 3), ``is_command`` (T, N): the command was a
    velocity, ``flying`` (T, N): the drone was flying."""
    frames = log["frames"]
    n = len(log["drones"])
    if not frames or not n:
        z = np.zeros((len(frames), n, 3))
        b = np.zeros((len(frames), n), dtype=bool)
        return {"pos": z, "flown": z, "command": z, "is_command": b, "flying": b}
    rows = np.array([f["drones"] for f in frames], dtype=np.float64)  # (T, N, 6)
    flying = log["state_names"].index("flying")
    return {
        "pos": to_local(rows[..., 0], rows[..., 1], rows[..., 2]),
        "flown": rows[..., 3:6],
        "command": np.array([f["cmd_vel"] for f in frames], dtype=np.float64),
        "is_command": np.array([f["cmd_kind"] for f in frames]) == int(CommandKind.VELOCITY),
        "flying": np.array([f["state"] for f in frames]) == flying,
    }


def oscillations_of_log(
    log: dict[str, Any],
    nfz: NFZObstacles,
    to_local,
    within_m: float = NEAR_ZONE_M,
    velocity: str = "command",
) -> np.ndarray:
    """Per drone of the log, its heading reversals near a zone (the module's rule)."""
    a = log_arrays(log, to_local)
    if velocity == "command":
        vel, moving = a["command"], a["is_command"]
    elif velocity == "flown":
        vel, moving = a["flown"], a["flying"]
    else:
        raise ValueError(f"velocity: 'command' or 'flown', got {velocity!r}")
    return heading_reversals(vel, moving, near_zones(a["pos"], nfz, within_m))
