"""Small scenario builders for the unit tests: positions given in local metres.

Scenarios are written in lng/lat like real ones; these helpers place points
by metres east/north of a London reference point so tests read naturally.
"""

from __future__ import annotations

from typing import Any

from aatc.geo import LocalFrame
from aatc.scenario.io import parse_scenario
from aatc.scenario.model import Scenario

REF = (-0.1276, 51.5072)
FRAME = LocalFrame.around(*REF)


def wp(x: float, y: float, alt: float = 60.0) -> dict[str, float]:
    lng, lat, _ = FRAME.to_lnglatalt([x, y, alt])
    return {"lng": float(lng), "lat": float(lat), "alt": float(alt)}


def drone(
    uid: str, *points: tuple[float, float], start: float = 1, alt: float = 60.0, **extra: Any
):
    return {
        "uid": uid,
        "startTime": start,
        "waypoints": [wp(x, y, alt) for x, y in points],
        **extra,
    }


def square_nfz(x0: float, y0: float, x1: float, y1: float, name: str = "zone") -> dict[str, Any]:
    ring = [wp(x0, y0), wp(x1, y0), wp(x1, y1), wp(x0, y1), wp(x0, y0)]
    return {
        "type": "Feature",
        "properties": {"name": name},
        "geometry": {"type": "Polygon", "coordinates": [[[p["lng"], p["lat"]] for p in ring]]},
    }


def scenario(
    drones: list[dict], nfz: list[dict] | None = None, time_limit: float = 600, **extra
) -> Scenario:
    doc = {"name": extra.pop("name", "test"), "timeLimit": time_limit, "drones": drones}
    if nfz:
        doc["noFlyZones"] = nfz
    doc.update(extra)
    return parse_scenario(doc)
