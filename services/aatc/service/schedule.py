"""Real-time scheduling: which drone is due a command, and for which whole-second tick.

A real-time service takes the reports that have arrived every batch period (100 ms)
and commands the drones among them that are due one.  Drones report at their own
phase of the second, and may report faster than once a tick or drift off their
phase; the service still answers each at most once per tick period, each command
labelled with a whole-second tick within a second of the report:

* a drone's reports are labelled ``round((arrival - phase) / tick)``, its phase
  being that of its first report; the labels keep reports apart however much
  they jitter (up to half a tick);
* a report is due a command when its label was not answered yet; a later report
  of an answered label only updates the drone's state;
* a drone whose reports drift off its phase (the label stays the same while
  ``reanchor_s`` or more passed since the answered report) is re-anchored on the
  next label rather than skipped.

Pure: arrival times are given, never read from a clock.
"""

from __future__ import annotations

from aatc.constants import TICK_S

__all__ = ["RealtimeSchedule"]


class RealtimeSchedule:
    """The drones due a command in the next batch, from their reports' arrival times."""

    def __init__(self, tick_s: float = TICK_S, reanchor_s: float | None = None) -> None:
        self.tick_s = tick_s
        #: A report this long after the one last answered is re-anchored if its label
        #: was answered (a drone drifting off its phase).
        self.reanchor_s = 0.9 * tick_s if reanchor_s is None else reanchor_s
        self._phase: dict[str, float] = {}
        self._label: dict[str, int] = {}
        self._label_arr: dict[str, float] = {}
        self._due: dict[str, int] = {}

    def report(self, uid: str, arr_s: float) -> int | None:
        """A report of ``uid`` arrived at ``arr_s``: the tick it is due a command for
        (the drone is then among ``take_due``), or None if that tick was answered."""
        tick = self.tick_s
        phase = self._phase.get(uid)
        if phase is None:
            phase = self._phase[uid] = arr_s - round(arr_s / tick) * tick
        label = round((arr_s - phase) / tick)
        last = self._label.get(uid)
        if last is not None and label <= last:
            if arr_s - self._label_arr[uid] < self.reanchor_s:
                return None  # answered for this tick; the report still updates its state
            label = last + 1
            self._phase[uid] = arr_s - label * tick
        self._label[uid] = label
        self._label_arr[uid] = arr_s
        self._due[uid] = label
        return label

    def take_due(self) -> dict[str, int]:
        """The drones due a command, each with its tick (as a whole number of ticks);
        the schedule starts collecting the next batch's."""
        due, self._due = self._due, {}
        return due

    def forget(self, uid: str) -> None:
        self._phase.pop(uid, None)
        self._label.pop(uid, None)
        self._label_arr.pop(uid, None)
        self._due.pop(uid, None)

    def clear(self) -> None:
        self._phase.clear()
        self._label.clear()
        self._label_arr.clear()
        self._due.clear()

    def sizes(self) -> dict[str, int]:
        """Sizes of the per-drone state (bounded by the drones tracked)."""
        return {"rt_phase": len(self._phase), "rt_due": len(self._due)}
