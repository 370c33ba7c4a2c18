"""The reactive layer's constants: one home, 2017 starting values, file I/O.

The artificial potential field (``aatc.reactive.apf``) of a drone at ``p`` is

    U(p) = rho_a * d_goal
         + sum over obstacles within their influence distance of
               rho_r / (d_obst - d_safe)
         - rho_ret * d_ret

with ``d_goal`` the distance to the drone's next route waypoint and ``d_obst``
the clearance to an obstacle (another drone, a manned aircraft's predicted
track, a no-fly zone).  The return term ``-rho_ret * d_ret`` (gain
``return_gain``) comes in two forms, chosen by ``return_mode`` (the key
``returnMode`` of a constants file):

* ``"2017"``: the 2017 report's term.  ``d_ret = |p - p_prev|``, the
  Euclidean distance from the drone's own position at the previous time step
  (the previous tick the service commanded it): the force ``rho_ret *
  unit(p - p_prev)`` repels the drone from where it just was, which the 2017
  team added to stop drones oscillating near no-fly zones.  A drone with no
  previous position yet (its first command) gets no return force.
* ``"segment"`` (the default): this project's own term.  ``d_ret`` is the
  progress along the current route segment (signed distance from the last
  route waypoint, measured along the segment toward the next one), so the
  force is ``rho_ret`` onward along the segment whatever the drone did.  It
  is not the 2017 term: the report never measured from a waypoint.  The
  default was kept on the comparison in ``docs/tuning.md`` (untuned gains).

The 2017 ranges: attraction 0.8-1.1, repulsion 100-500, return 0.1-0.7,
influence 300-600 m.  The genetic algorithm (``aatc.tune``) searches them and
the additions below; ``APFConstants.load`` reads a tuned set from JSON.

A service may fly drone classes with different sets: ``ConstantsBook`` holds
a default set and named class sets, and reads both file forms (one set, or a
default plus classes); the ``Area`` picks a drone's set by the class it gave
at registration.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

__all__ = [
    "DRONE_CLASS_MAX_CHARS",
    "DRONE_CLASS_RULE",
    "RETURN_MODES",
    "APFConstants",
    "ConstantsBook",
    "ConstantsError",
    "drone_class_problem",
]


class ConstantsError(ValueError):
    """A constants file or dict is malformed; the message names the field."""


#: The return term's forms (``APFConstants.return_mode``; ``returnMode`` in a file).
RETURN_MODES: tuple[str, ...] = ("segment", "2017")

#: Fields whose key in a constants file differs from the Python name.
_FILE_KEY = {"return_mode": "returnMode"}
_FIELD_OF_KEY = {v: k for k, v in _FILE_KEY.items()}


@dataclass(frozen=True)
class APFConstants:
    # --- the 2017 potential -------------------------------------------------
    #: rho_a: gain of the attraction to the next waypoint.
    attraction: float = 1.0
    #: rho_r: gain of the repulsion from other drones.
    repulsion: float = 300.0
    #: rho_ret: gain of the return potential (its form: ``return_mode``).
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

    # --- the return term's form (a string, not a gain) ----------------------
    #: ``"2017"``: repulsion from the drone's position at the previous tick (the
    #: report's term); ``"segment"``: push onward along the route segment.  Key
    #: ``returnMode`` in a constants file.
    return_mode: str = "segment"

    def validate(self) -> APFConstants:
        if self.return_mode not in RETURN_MODES:
            allowed = ", ".join(f'"{m}"' for m in RETURN_MODES)
            raise ConstantsError(f"returnMode: must be one of {allowed}, got {self.return_mode!r}")
        for f in fields(self):
            if f.name in _FILE_KEY:
                continue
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

    def to_dict(self) -> dict[str, Any]:
        """The constants as a file holds them (``return_mode`` as ``returnMode``)."""
        return {_FILE_KEY.get(k, k): v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: Any, source: str = "constants") -> APFConstants:
        if not isinstance(data, dict):
            raise ConstantsError(f"{source}: expected an object of constants")
        known = [_FILE_KEY.get(f.name, f.name) for f in fields(cls)]
        unknown = sorted(str(k) for k in set(data) - set(known))
        if unknown:
            raise ConstantsError(
                f"{source}: unknown constant(s) {', '.join(unknown)} (allowed: {', '.join(known)})"
            )
        values = {_FIELD_OF_KEY.get(k, k): v for k, v in data.items()}
        k = values.get("neighbours")
        if isinstance(k, float) and k.is_integer():
            values["neighbours"] = int(k)
        try:
            return replace(cls(), **values).validate()
        except ConstantsError as exc:
            raise ConstantsError(f"{source}: {exc}") from None

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> APFConstants:
        """One set from a file; a file with drone classes is ``ConstantsBook.load``'s."""
        data = _read_json(path)
        if isinstance(data, dict) and set(data) & set(_BOOK_KEYS):
            raise ConstantsError(
                f"{path}: holds constants per drone class: load it as a ConstantsBook"
            )
        return cls.from_dict(data, source=str(path))

    def save(self, path: str | os.PathLike[str]) -> None:
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(self.to_dict(), fh, indent=2)
            fh.write("\n")


# --- drone classes ---------------------------------------------------------------

#: A drone class name: 1..32 characters, a letter or digit then letters,
#: digits, ``_``, ``-`` or ``.`` (short: it travels in every registration).
DRONE_CLASS_MAX_CHARS = 32
_CLASS_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,31}")
DRONE_CLASS_RULE = (
    f"1..{DRONE_CLASS_MAX_CHARS} characters: a letter or digit, then letters, digits, _ - ."
)


def drone_class_problem(name: object) -> str | None:
    """Why ``name`` is not a valid drone class name, or None if it is."""
    if not isinstance(name, str):
        return f"must be a string ({DRONE_CLASS_RULE})"
    if not _CLASS_RE.fullmatch(name):
        return f"must be {DRONE_CLASS_RULE}, got {name!r}"
    return None


#: The keys of a constants file in book form.
_BOOK_KEYS = ("default", "classes")


@dataclass(frozen=True)
class ConstantsBook:
    """The constants of a service: a default set and optional sets per drone class.

    A drone registers with an optional class name (``Registration.drone_class``);
    the service flies it with that class's set, or the default set when it
    names none or one the book does not hold.  A book without classes is the
    single set of before, and is written as one (``to_dict``).

    The file format (``docs/tuning.md``): either one set (an object of
    ``APFConstants`` fields, as always), or ``{"default": {...}, "classes":
    {"heavy": {...}}}``, where ``default`` (optional: the built-in set) is a
    set over the built-in values, and each class's set is over the default
    set: a class lists only the constants in which it differs.
    """

    default: APFConstants = APFConstants()
    #: Class name -> its complete set, in file order.
    classes: dict[str, APFConstants] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        for name in self.classes:
            problem = drone_class_problem(name)
            if problem:
                raise ConstantsError(f"classes: class name {problem}")

    @classmethod
    def of(cls, constants: APFConstants | ConstantsBook | None) -> ConstantsBook:
        """A book from either a single set (no classes) or a book; None: the built-in set."""
        if isinstance(constants, ConstantsBook):
            return constants
        return cls(constants if constants is not None else APFConstants())

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.classes)

    def knows(self, name: str | None) -> bool:
        return name is not None and name in self.classes

    def for_class(self, name: str | None) -> APFConstants:
        """The set of class ``name``; the default set for None or a class not in the book."""
        if name is None:
            return self.default
        return self.classes.get(name, self.default)

    def with_set(self, name: str | None, constants: APFConstants) -> ConstantsBook:
        """This book with the set of class ``name`` (None: the default set) replaced."""
        if name is None:
            return replace(self, default=constants)
        return replace(self, classes={**self.classes, name: constants})

    def validate(self) -> ConstantsBook:
        self.default.validate()
        for name, c in self.classes.items():
            try:
                c.validate()
            except ConstantsError as exc:
                raise ConstantsError(f"classes.{name}: {exc}") from None
        return self

    def to_dict(self) -> dict[str, Any]:
        """The single-set form when there are no classes, else the book form (complete sets)."""
        if not self.classes:
            return self.default.to_dict()
        return {
            "default": self.default.to_dict(),
            "classes": {name: c.to_dict() for name, c in self.classes.items()},
        }

    @classmethod
    def from_dict(cls, data: Any, source: str = "constants") -> ConstantsBook:
        """Read either form; every error names ``source`` and the field."""
        if not isinstance(data, dict):
            raise ConstantsError(f"{source}: expected an object of constants")
        if not set(data) & set(_BOOK_KEYS):
            return cls(APFConstants.from_dict(data, source))
        unknown = sorted(str(k) for k in set(data) - set(_BOOK_KEYS))
        if unknown:
            raise ConstantsError(
                f"{source}: unknown key(s) {', '.join(unknown)} in a constants file with "
                f"classes (allowed: {', '.join(_BOOK_KEYS)}; a single set lists constants only)"
            )
        default = (
            APFConstants.from_dict(data["default"], f"{source}: default")
            if "default" in data
            else APFConstants()
        )
        raw = data.get("classes", {})
        if not isinstance(raw, dict):
            raise ConstantsError(
                f"{source}: classes: expected an object of class name -> constants"
            )
        classes: dict[str, APFConstants] = {}
        for name, values in raw.items():
            problem = drone_class_problem(name)
            if problem:
                raise ConstantsError(f"{source}: classes: class name {problem}")
            where = f"{source}: classes.{name}"
            if not isinstance(values, dict):
                raise ConstantsError(f"{where}: expected an object of constants")
            # A class's set is over the default set: the class lists its differences.
            merged = {**default.to_dict(), **values}
            classes[name] = APFConstants.from_dict(merged, where)
        return cls(default, classes)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ConstantsBook:
        """A constants file in either form (``APFConstants`` files load unchanged)."""
        return cls.from_dict(_read_json(path), source=str(path))

    def save(self, path: str | os.PathLike[str]) -> None:
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(self.to_dict(), fh, indent=2)
            fh.write("\n")


def _read_json(path: str | os.PathLike[str]) -> Any:
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except OSError as exc:
        raise ConstantsError(f"{path}: cannot read: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ConstantsError(f"{path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    except UnicodeDecodeError:
        raise ConstantsError(f"{path}: not UTF-8 text") from None
