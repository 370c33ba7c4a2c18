"""Hand-over bookkeeping: which route records an area owes its neighbours.

A drone near a border is in the halo of one or more neighbouring areas.  The
neighbour must hold the drone's route record (route, waypoint progress, class)
before the drone crosses, so that it can command it from its first report; and
again whenever the record changes (a replan, a waypoint reached), and once more
when the drone lands or is lost.  ``HandoverBook`` keeps, per owned drone, the
neighbours whose halo it is in and the record version each was sent, so that
``records_due`` gives only what a neighbour lacks.  A drone leaving a
neighbour's halo is forgotten there in time, so its record must go again if it
comes back; a drone handed over to another area is that area's to announce.

Pure: the area's core (``aatc.service.area.Area``) is read, never changed.
"""

from __future__ import annotations

from typing import Any

from aatc.service.area import Area, DroneStatus

__all__ = ["HandoverBook"]

_TERMINAL = (DroneStatus.LANDED, DroneStatus.LOST)


class HandoverBook:
    """Per owned drone near a border: the neighbours whose halo it is in, and the
    record version each neighbour was sent."""

    def __init__(self) -> None:
        self._halo_of: dict[str, tuple[str, ...]] = {}
        self._sent: dict[tuple[str, str], tuple[int, int]] = {}

    def __len__(self) -> int:
        return len(self._halo_of)

    def __contains__(self, uid: object) -> bool:
        return uid in self._halo_of

    def halos(self, uid: str) -> tuple[str, ...]:
        """The neighbours whose halo ``uid`` is in, as last told (``owned_in``)."""
        return self._halo_of.get(uid, ())

    def sizes(self) -> dict[str, int]:
        """Sizes of the per-drone state (bounded by the drones near a border)."""
        return {"halo_of": len(self._halo_of), "sent": len(self._sent)}

    def owned_in(self, uid: str, halo: tuple[str, ...]) -> None:
        """This area owns ``uid``, now within the halos of the areas ``halo``."""
        for gone in set(self._halo_of.get(uid, ())) - set(halo):
            self._sent.pop((uid, gone), None)  # it forgets the drone: send again later
        self._halo_of[uid] = halo

    def handed_over(self, uid: str) -> None:
        """``uid`` is not this area's any more: its records come from its new owner."""
        for other in self._halo_of.pop(uid, ()):
            self._sent.pop((uid, other), None)

    def records_due(self, area: Area) -> dict[str, list[dict[str, Any]]]:
        """The route records each neighbour lacks (marked sent), by neighbour."""
        out: dict[str, list[dict[str, Any]]] = {}
        # A drone the core no longer holds (a snapshot taken over without it) has
        # nothing to hand over: one unknown uid must not fail the area's every tick.
        for uid in [u for u in self._halo_of if u not in area]:
            self.handed_over(uid)
        for uid, halo in self._halo_of.items():  # drones near a border only
            if not halo:
                continue
            status = area.status_of(uid)
            if status == DroneStatus.HALO:
                continue
            ver = area.record_version(uid)
            terminal = status in _TERMINAL
            for other in halo:
                if self._sent.get((uid, other)) != ver or terminal:
                    out.setdefault(other, []).append(area.handover_record(uid))
                    self._sent[(uid, other)] = ver
            if terminal:  # its last record is out: nothing more to send
                self._halo_of[uid] = ()
        return out

    def clear(self) -> None:
        self._halo_of.clear()
        self._sent.clear()
