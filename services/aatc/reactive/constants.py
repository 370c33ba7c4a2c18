"""The reactive layer's constants: one home, 2017 starting values, file I/O.

The artificial potential field (``aatc.reactive.apf``) of a drone at ``p`` is

    U(p) = rho_a * d_goal
         + sum over obstacles within their influence distance of
               rho_r / (d_obst - d_safe)
         - rho_ret * d_last

with ``d_goal`` the distance to the drone's next route waypoint, ``d_obst``
the clearance to an obstacle (another drone, a manned aircraft's predicted
track, a no-fly zone) and ``d_last`` the distance from the route waypoint the
drone passed last.  The 2017 system's return potential discourages turning
back; written with a minus sign so that its force points *away* from the last
waypoint, i.e. onward along the route.

The 2017 ranges: attraction 0.8-1.1, repulsion 100-500, return 0.1-0.7,
influence 300-600 m.  The genetic algorithm (``aatc.tune``) searches them and
the additions below; ``APFConstants.load`` reads a tuned set from JSON.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

__all__ = ["APFConstants", "ConstantsError"]


class ConstantsError(ValueError):
    """A constants file or dict is malformed; the message names the field."""


@dataclass(frozen=True)
class APFConstants:
    # --- the 2017 potential -------------------------------------------------
    #: rho_a: gain of the attraction to the next waypoint.
    attraction: float = 1.0
    #: rho_r: gain of the repulsion from other drones.
    repulsion: float = 300.0
    #: rho_ret: gain of the return potential (pushes onward from the last waypoint).
    return_gain: float = 0.3
    #: d_influence: other drones farther than this exert no repulsion.
    influence_m: float = 300.0
    #: d_safe: the repulsion's singularity, as clearance between drone centres.
    safe_distance_m: float = 12.0

    # --- additions over 2017 (docs/architecture.md says why) ---------------
    #: Nearest drones considered per drone (the 2017 system used one).
    neighbours: int = 6
    #: Sideways (keep-right) force per unit of repulsion from an obstacle ahead;
    #: breaks the head-on and converging deadlocks of a pure potential field.
    circulation: float = 0.6
    #: Deceleration assumed when capping the approach speed to an obstacle so
    #: that the drone can always stop short of the separation distance.
    brake_accel_mps2: float = 1.5
    #: Reaction time in that cap: one command period plus margin.
    reaction_s: float = 1.2
    #: Extra clearance kept beyond the required separation when braking.
    brake_buffer_m: float = 3.0
    #: Repulsion gain, influence and d_safe for manned aircraft, measured from
    #: the aircraft's predicted track over the next ``manned_horizon_s``.
    manned_repulsion: float = 2000.0
    manned_influence_m: float = 250.0
    manned_safe_distance_m: float = 25.0
    manned_horizon_s: float = 40.0
    #: Repulsion gain, influence and d_safe for no-fly zones (distance to the
    #: polygon itself; routes keep the planner's margin away from it).
    nfz_repulsion: float = 200.0
    nfz_influence_m: float = 25.0
    nfz_safe_distance_m: float = 2.0

    def validate(self) -> APFConstants:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise ConstantsError(f"{f.name}: expected a number, got {value!r}")
            if not math.isfinite(value) or value < 0:
                raise ConstantsError(f"{f.name}: must be finite and >= 0, got {value!r}")
        if self.neighbours < 1 or int(self.neighbours) != self.neighbours:
            raise ConstantsError(f"neighbours: must be a whole number >= 1, got {self.neighbours}")
        for name, safe, infl in (
            ("influence_m", self.safe_distance_m, self.influence_m),
            ("manned_influence_m", self.manned_safe_distance_m, self.manned_influence_m),
            ("nfz_influence_m", self.nfz_safe_distance_m, self.nfz_influence_m),
        ):
            if infl <= safe:
                raise ConstantsError(f"{name}: must exceed its safe distance ({infl} <= {safe})")
        return self

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Any, source: str = "constants") -> APFConstants:
        if not isinstance(data, dict):
            raise ConstantsError(f"{source}: expected an object of constants")
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ConstantsError(
                f"{source}: unknown constant(s) {', '.join(unknown)} (allowed: {', '.join(known)})"
            )
        values = dict(data)
        k = values.get("neighbours")
        if isinstance(k, float) and k.is_integer():
            values["neighbours"] = int(k)
        try:
            return replace(cls(), **values).validate()
        except ConstantsError as exc:
            raise ConstantsError(f"{source}: {exc}") from None

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> APFConstants:
        try:
            with open(path, encoding="utf-8") as fh:
                data = json.load(fh)
        except OSError as exc:
            raise ConstantsError(f"{path}: cannot read: {exc.strerror}") from None
        except json.JSONDecodeError as exc:
            raise ConstantsError(f"{path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
        return cls.from_dict(data, source=str(path))

    def save(self, path: str | os.PathLike[str]) -> None:
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(self.to_dict(), fh, indent=2)
            fh.write("\n")
