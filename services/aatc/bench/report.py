"""Run-level outputs: the report (``report.json``), its table, the event log.

``report.json`` is ``{"version", "scenarios": [...], "summary": {...}}``; each
scenario entry is what ``aatc.bench.sim`` reports (its field names are stable:
see ``docs/report-format.md``).  The event log ``events.json`` holds, per
scenario, the scenario itself, every drone's route, every tick's positions,
velocities and states, and every event: what the visualiser plays back.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "REPORT_VERSION",
    "PictureWriter",
    "format_table",
    "run_failed",
    "summarise",
    "unexpected_routing",
    "write_outputs",
]

REPORT_VERSION = 1


def summarise(scenarios: list[dict[str, Any]]) -> dict[str, Any]:
    keys = (
        "drones_total", "losses_of_separation", "nfz_intrusions", "drones_landed",
        "drones_reached", "drones_dead", "drones_stuck", "drones_unreachable",
        "drones_timeout", "missed_commands",
    )  # fmt: skip
    out: dict[str, Any] = {"scenarios": len(scenarios)}
    for k in keys:
        out[k] = sum(int(s[k]) for s in scenarios)
    effs = [d["path_efficiency"] for s in scenarios for d in s["drones"]]
    effs = [e for e in effs if e is not None]
    out["mean_path_efficiency"] = round(sum(effs) / len(effs), 4) if effs else None
    out["sim_time_s"] = sum(float(s["duration_s"]) for s in scenarios)
    out["wall_time_s"] = round(sum(float(s["wall_time_s"]) for s in scenarios), 3)
    return out


def run_failed(scenarios: list[dict[str, Any]]) -> bool:
    """Unsafe or unfinished: a drone died, entered an NFZ, got stuck or timed out."""
    keys = (
        "drones_dead",
        "nfz_intrusions",
        "losses_of_separation",
        "drones_stuck",
        "drones_timeout",
    )
    return any(s[k] for s in scenarios for k in keys)


def unexpected_routing(scenarios: list[dict[str, Any]]) -> list[str]:
    """Drones with no route that the scenario did not mark ``expectUnreachable``,
    and marked drones that were routed after all: one line each."""
    out = []
    for s in scenarios:
        for d in s["drones"]:
            routed = d["route_status"] == "ok"
            if not routed and not d["expect_unreachable"]:
                out.append(
                    f"{s['name']}: drone {d['uid']}: {d['route_status']}: {d['route_message']}"
                )
            elif routed and d["expect_unreachable"]:
                out.append(f"{s['name']}: drone {d['uid']}: expected unreachable, but was routed")
    return out


#: Draws the pictures of a run beside its log: ``(out, reports, logs, log_path)`` ->
#: the ``visualiser`` entry of ``report.json`` (``aatc.viz.report.write_pictures``).
PictureWriter = Callable[[Path, list[dict[str, Any]], list[dict[str, Any]], Path], dict[str, Any]]


def write_outputs(
    out_dir: str | os.PathLike[str],
    reports: list[dict[str, Any]],
    logs: list[dict[str, Any]],
    pictures: PictureWriter | None = None,
) -> tuple[Path, Path]:
    """Write ``report.json`` and ``events.json``; with ``pictures``, also what it draws
    (the visualiser layer's compact log, summary plots and ``report.html``: see
    ``aatc.viz.report.write_outputs``), recorded under ``visualiser`` in ``report.json``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report_path = out / "report.json"
    log_path = out / "events.json"
    doc: dict[str, Any] = {
        "version": REPORT_VERSION,
        "scenarios": reports,
        "summary": summarise(reports),
    }
    _atomic_json(log_path, {"version": REPORT_VERSION, "scenarios": logs}, indent=None)
    if pictures is not None:
        doc["visualiser"] = pictures(out, reports, logs, log_path)
    _atomic_json(report_path, doc, indent=2)
    return report_path, log_path


def format_table(report: dict[str, Any]) -> str:
    """A scenario's report as a fixed-width text table."""
    head = (
        f"{'drone':<14} {'state':<10} {'reached':<7} {'time s':>7} {'flown m':>9} "
        f"{'route m':>9} {'effic.':>6} {'energy kJ':>9} {'min sep m':>9}  note"
    )
    lines = [f"== {report['name']} ==", head, "-" * len(head)]
    for d in report["drones"]:
        eff = f"{d['path_efficiency']:.3f}" if d["path_efficiency"] is not None else "-"
        sep = f"{d['min_separation_m']:.1f}" if d["min_separation_m"] is not None else "-"
        note = ""
        if d["dead_reason"]:
            note = f"{d['dead_reason']} with {d['dead_with']}"
        elif d["route_status"] not in ("ok", "pending"):
            expected = " (expected)" if d["expect_unreachable"] else ""
            note = f"{d['route_status']}{expected}: {d['route_message']}"
        elif d["nfz_intrusions"]:
            note = f"{d['nfz_intrusions']} NFZ intrusion(s)"
        lines.append(
            f"{d['uid']:<14} {d['state']:<10} {'yes' if d['reached'] else 'no':<7} "
            f"{d['flight_time_s']:>7.0f} {d['distance_m']:>9.1f} {d['route_length_m']:>9.1f} "
            f"{eff:>6} {d['energy_j'] / 1000:>9.1f} {sep:>9}  {note}"
        )
    frame = report.get("frame")
    if frame is not None:  # a region scenario: its one frame and its scale error
        lines.append(
            f"frame: UTM {frame['utm_zone']} over {frame['extent_m'][0] / 1000:.1f} km x "
            f"{frame['extent_m'][1] / 1000:.1f} km, scale distortion at most "
            f"{frame['max_scale_distortion']:.2e}"
        )
    eff = report["mean_path_efficiency"]
    lines.append(
        f"-- {report['drones_total']} drones: {report['drones_landed']} landed, "
        f"{report['drones_dead']} dead, {report['drones_stuck']} stuck, "
        f"{report['drones_unreachable']} unreachable, {report['drones_timeout']} timed out; "
        f"losses of separation {report['losses_of_separation']}, "
        f"NFZ intrusions {report['nfz_intrusions']}, "
        f"mean path efficiency {eff if eff is not None else '-'}, "
        f"{report['duration_s']:.0f} s simulated in {report['wall_time_s']:.2f} s"
    )
    return "\n".join(lines)


def _atomic_json(path: Path, doc: Any, indent: int | None) -> None:
    # Write beside, then rename: a crash never leaves half a report behind.
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        # dumps, not dump: dump always takes the pure-Python encoder, and for a big
        # event log (the suite's: 4.8 million list and dict items) that took 15 s of
        # the 32 s `aatc run --out` spent writing; dumps without indent runs in C.
        fh.write(json.dumps(doc, indent=indent, allow_nan=False))
        fh.write("\n")
    os.replace(tmp, path)
