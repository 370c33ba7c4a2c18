"""Hand-over bookkeeping (``aatc.service.handover``): each neighbour gets a drone's
route record once per version, again after the drone left its halo and came back,
and a last time when the drone is lost; never once the drone is handed over."""

from __future__ import annotations

import numpy as np
from builders import drone, scenario, wp

from aatc.service.area import Area
from aatc.service.environment import Environment
from aatc.service.handover import HandoverBook
from aatc.service.types import Registration, TelemetryBatch


def _lla(x: float, y: float) -> tuple[float, float, float]:
    p = wp(x, y, 60.0)
    return (p["lng"], p["lat"], p["alt"])


def _area() -> Area:
    area = Area(Environment.from_scenario(scenario([drone("a", (0, 0), (2000, 0))], [])))
    area.register(Registration("a", np.array([_lla(0, 0), _lla(1500, 0)]), 0.0))
    area.ingest(TelemetryBatch.single("a", 1.0, _lla(0, 0), (0.0, 0.0, 0.0)))
    return area


def _uids(due: dict) -> dict[str, list[str]]:
    return {other: [r["uid"] for r in recs] for other, recs in due.items()}


def test_a_neighbour_gets_a_record_once_and_again_after_leaving_its_halo() -> None:
    area, book = _area(), HandoverBook()
    book.owned_in("a", ("east",))
    assert _uids(book.records_due(area)) == {"east": ["a"]}
    assert book.records_due(area) == {}  # east has this version
    book.owned_in("a", ("east", "north"))
    assert _uids(book.records_due(area)) == {"north": ["a"]}
    book.owned_in("a", ("north",))  # out of east's halo: east forgets it in time
    assert book.records_due(area) == {}
    book.owned_in("a", ("east", "north"))
    assert _uids(book.records_due(area)) == {"east": ["a"]}


def test_a_handed_over_or_unknown_drone_is_not_announced_and_a_lost_one_once_more() -> None:
    area, book = _area(), HandoverBook()
    book.owned_in("a", ("east",))
    book.records_due(area)
    book.handed_over("a")
    assert len(book) == 0 and book.records_due(area) == {}
    book.owned_in("ghost", ("east",))  # not in this core (a snapshot taken over without it)
    assert book.records_due(area) == {} and len(book) == 0
    book.owned_in("a", ("east",))
    book.records_due(area)
    area.tick(1.0 + area.config.lost_after_s + 1.0)  # silent: lost
    assert _uids(book.records_due(area)) == {"east": ["a"]}  # its last record
    assert book.records_due(area) == {}
