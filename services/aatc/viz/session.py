"""Save a live session as a scenario: ``aatc run`` replays what people did.

A live session is the scenario it started from plus what browsers did to it:
which drones were hijacked, when, and where they were steered.  The live run
(``aatc.viz.live.LiveRun``) records one :class:`SteerSample` per drone per
tick that it flies under someone's control; :func:`session_scenario` turns
the scenario and those samples into a scenario document (the JSON of
``docs/scenario-format.md``) in which each steered tick is a ``move`` action.

Why one ``move`` per tick, and why its target reproduces the steering: a
hijacked drone flies the velocity ``v`` it is given (``|v|`` is the full
speed, or zero to hover) for the whole tick.  A ``move`` flies
``clip_speed(target - position)`` (``aatc.drone``) for every tick it is in
force.  With ``target = p0 + v * TICK_S``, ``p0`` the drone's position at the
tick's start, and ``TICK_S = 1 s``, that desired velocity is exactly ``v``
when the replayed drone is where the live one was (``|v| <= max speed``, so
the clip leaves it alone), and the drone model (same speed and acceleration
limits, same sub-steps) then flies the same path.  If the replay drifts by
``e`` the desired velocity is ``v - e / 1 s`` (clipped), which steers it back
towards the live path; it never compounds.

Pure: no I/O.  The live server validates the document with the scenario
loader before it writes ``session-<time>.json``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from aatc.constants import TICK_S
from aatc.scenario.io import parse_scenario, scenario_to_json
from aatc.scenario.model import Action, Scenario, Waypoint

__all__ = ["SteerSample", "session_actions", "session_scenario"]

#: A ``move`` target's altitude is kept in the drone range of the format.
DRONE_ALT_MAX_M = 1000.0


@dataclass(frozen=True)
class SteerSample:
    """One tick a drone flew under someone's control.

    ``t`` is the tick's scenario time (the bench's time after the step: the
    drone flew the steered velocity from ``t - TICK_S`` to ``t``); ``target``
    is where that velocity takes it in one tick from where it was at the
    tick's start (``p0 + v * TICK_S``); ``by`` is who steered it.
    """

    t: float
    target: Waypoint
    by: str = ""


def session_actions(samples: Sequence[SteerSample]) -> tuple[Action, ...]:
    """A drone's steered ticks as ``move`` actions, one per tick, in time order.

    A ``move`` is in force at the ticks ``t`` with ``startTime <= t <
    startTime + ttl``, so ``startTime = t`` and ``ttl = TICK_S`` covers
    exactly the tick the sample was flown in.
    """
    out = []
    for s in sorted(samples, key=lambda s: s.t):
        alt = min(max(float(s.target.alt), 0.0), DRONE_ALT_MAX_M)
        target = Waypoint(float(s.target.lng), float(s.target.lat), alt)
        out.append(Action("move", float(s.t), TICK_S, target))
    return tuple(out)


def session_scenario(
    scenario: Scenario,
    samples: Mapping[str, Sequence[SteerSample]],
    name: str | None = None,
    description: str | None = None,
) -> dict[str, Any]:
    """The scenario document for a live session of ``scenario``.

    ``samples`` maps a drone's uid to the ticks it was steered in (a drone
    hijacked twice has both stretches in one list).  The drones' starts and
    goals, the zones, the manned aircraft and the settings are the
    scenario's; each steered tick is appended to its drone's actions as a
    ``move`` (a scripted action the scenario already had stays; where the two
    overlap, the later action, the hijack's, is the one the bench flies).

    The document is checked with the scenario loader (``parse_scenario``),
    so a :class:`aatc.scenario.io.ScenarioError` comes out here rather than
    from ``aatc validate`` later.  Raises ``KeyError`` for a uid the
    scenario does not have.
    """
    known = {d.uid for d in scenario.drones}
    unknown = sorted(set(samples) - known)
    if unknown:
        raise KeyError(f"no drone {', '.join(unknown)} in scenario {scenario.name!r}")
    drones = []
    for d in scenario.drones:
        extra = session_actions(samples.get(d.uid, ()))
        drones.append(replace(d, actions=d.actions + extra) if extra else d)
    steered = sorted(u for u, s in samples.items() if s)
    desc = description
    if desc is None:
        who = ", ".join(steered) if steered else "none"
        desc = f"A live session of {scenario.name!r} (aatc live); hijacked drones: {who}."
    saved = replace(
        scenario,
        name=name or f"{scenario.name} (live session)",
        description=desc,
        drones=tuple(drones),
    )
    doc = scenario_to_json(saved)
    parse_scenario(doc, f"<session of {scenario.name}>")
    return doc
