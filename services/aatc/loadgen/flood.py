"""One extra drone that floods its own telemetry key (``aatc loadtest --flood-hz``).

It registers like any drone, then publishes reports of its (hovering) state
at ``hz`` per second until stopped, on its own Zenoh session in a separate
process: the load generator's own loop must not share a GIL with it, or the
flood would slow the generator rather than the service.  Its telemetry
keys are its own: the service's per-drone rate limit is what is measured
(``docs/loadtest.md``, "Flood").
"""

from __future__ import annotations

import multiprocessing as mp
import time
from typing import Any

import numpy as np

from aatc.loadgen.child import Child

__all__ = ["Flooder", "flood"]

#: The flooder sends in bursts this often (a put a time would cost a sleep each).
SLICE_S = 0.005


def flood(
    endpoints: list[str],
    config_file: str | None,
    uid: str,
    waypoints: list[list[float]],
    hz: float,
    stop: Any,
    out: Any,
) -> None:
    """Register ``uid`` and flood its telemetry at ``hz`` until ``stop`` is set; put a
    summary in ``out``."""
    import zenoh

    from aatc.client.core import Client
    from aatc.wire import keys
    from aatc.wire.messages import Telemetry

    doc: dict[str, Any] = {"uid": uid, "hz_target": hz, "sent": 0, "registered": False}
    try:
        with Client(endpoints, config_file) as client:
            rep = client.drone(uid).register(np.asarray(waypoints, float))
            doc["registered"] = bool(rep.accepted)
            doc["register_status"] = rep.status
            pos = tuple(float(x) for x in waypoints[0])
            # DROP: a congested link sheds the flood instead of stalling the flooder.
            pub = client.session.declare_publisher(
                keys.drone_telemetry_at(uid, pos[0], pos[1]),
                congestion_control=zenoh.CongestionControl.DROP,
            )
            out.put(("ready", None))
            t0 = time.monotonic()
            seq = 0
            while not stop.is_set():
                now = time.monotonic() - t0
                due = int(now * hz) - seq
                for _ in range(min(due, int(hz * 0.1) + 1)):
                    seq += 1
                    pub.put(Telemetry(uid, seq, now, pos, (0.0, 0.0, 0.0), "hovering").encode())
                time.sleep(SLICE_S)
            took = time.monotonic() - t0
            pub.undeclare()
            doc.update(sent=seq, seconds=round(took, 2), rate_hz=round(seq / max(took, 1e-9)))
    except Exception as exc:  # reported, never raised: the load test goes on without it
        doc["error"] = f"{type(exc).__name__}: {exc}"
        out.put(("ready", None))
    out.put(("done", doc))


class Flooder:
    """The flooding drone in its own process: ``start`` (returns once it floods), ``stop``."""

    def __init__(
        self,
        endpoints: list[str],
        config_file: str | None,
        uid: str,
        waypoints: np.ndarray,
        hz: float,
    ) -> None:
        self._stop = mp.get_context("spawn").Event()
        self._child = Child(
            flood,
            (endpoints, config_file, uid, np.asarray(waypoints, float).tolist(), hz, self._stop),
            "aatc-flood",
        )
        self._out = self._child.out
        self.result: dict[str, Any] = {"uid": uid, "hz_target": hz}

    @property
    def pid(self) -> int | None:
        return self._child.pid

    def start(self, timeout_s: float = 60.0) -> None:
        if self._child.start(timeout_s) is None:
            self.result["error"] = "the flooder did not start in time"

    def stop(self, timeout_s: float = 20.0) -> dict[str, Any]:
        self._stop.set()
        try:
            while True:
                what, doc = self._out.get(timeout=timeout_s)
                if what == "done":
                    self.result = doc
                    break
        except Exception:
            self.result.setdefault("error", "the flooder did not report")
        self._child.join(5.0)
        return self.result
