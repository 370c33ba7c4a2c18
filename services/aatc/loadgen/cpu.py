"""What the service costs per drone: CPU per drone-second from the load test's seconds.

The load test samples every watched process's CPU once a second (``procstat``).  The
service is every watched process that is not the load generator's own (its loop, its
registrar and flooder processes): the dev node alone, or every process of a cluster
(``--watch`` repeated, or ``--watch-cluster LOGS``).  Their CPU summed over a second,
divided by the reports sent in that second, is the service's cost of one drone for one
second; the median over a window's seconds is the figure the ramp and the summary give
(``cluster_cpu_us_per_drone_s``), so that the dev node and a cluster compare in one
unit.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "GENERATOR_PROCS",
    "ClusterStateError",
    "cluster_processes",
    "service_cpu_us_per_drone_s",
]

#: The load generator's own processes, left out of the service's CPU.
GENERATOR_PROCS = frozenset({"loadgen", "registrar", "flooder"})

#: One core for one second, in microseconds (``cpu_pct`` is a percentage of one core).
_US_PER_PCT = 1e6 / 100.0


class ClusterStateError(ValueError):
    """A cluster's state file (``aatc cluster up --logs LOGS``) is missing or unreadable."""


def service_cpu_us_per_drone_s(
    per_second: Iterable[Mapping[str, Any]],
    from_s: int | None = None,
    to_s: int | None = None,
) -> float | None:
    """Median over the seconds in ``[from_s, to_s)`` of the service's CPU per report sent.

    ``per_second`` holds the load test's records (``t``, ``sent``, ``procs``: name ->
    ``cpu_pct``).  A second with no report sent or no service process sampled says
    nothing and is left out; None when no second is left.
    """
    costs = []
    for rec in per_second:
        t = int(rec["t"])
        if (from_s is not None and t < from_s) or (to_s is not None and t >= to_s):
            continue
        sent = int(rec.get("sent", 0))
        service = [
            float(v["cpu_pct"])
            for name, v in rec.get("procs", {}).items()
            if name not in GENERATOR_PROCS
        ]
        if sent <= 0 or not service:
            continue
        costs.append(sum(service) * _US_PER_PCT / sent)
    return round(float(np.median(costs)), 1) if costs else None


def cluster_processes(logs: str | Path) -> dict[str, int]:
    """Every process of the cluster started with ``aatc cluster up --logs LOGS``, by name."""
    state = Path(logs) / "cluster.json"
    try:
        doc = json.loads(state.read_text(encoding="utf-8"))
        procs = {str(p["name"]): int(p["pid"]) for p in doc}
    except FileNotFoundError:
        raise ClusterStateError(
            f"{state}: no cluster state (is a cluster up with --logs {logs}?)"
        ) from None
    except (ValueError, TypeError, KeyError) as exc:
        raise ClusterStateError(f"{state}: not a cluster state file ({exc})") from None
    if not procs:
        raise ClusterStateError(f"{state}: the cluster has no process")
    clash = GENERATOR_PROCS & procs.keys()
    if clash:
        raise ClusterStateError(f"{state}: process names {sorted(clash)} are the generator's")
    return procs
