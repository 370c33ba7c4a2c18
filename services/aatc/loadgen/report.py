"""The load test's outputs: a summary table, the JSON document and a PNG plot."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from aatc.loadgen.cpu import GENERATOR_PROCS

__all__ = ["format_summary", "write_json", "write_plot"]


def _v(x: Any, unit: str = "") -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:,.2f}{unit}"
    if isinstance(x, int):
        return f"{x:,}{unit}"
    return f"{x}{unit}"


def format_summary(result: dict[str, Any]) -> str:
    s = result["summary"]
    rows = [
        ("service", s["service"]),
        ("missions", s["missions"]),
        ("drones", _v(s["drones"])),
        ("duration", _v(s["duration_s"], " s")),
        ("registration", f"{_v(s['registration_s'], ' s')} ({_v(s['registrations_per_s'])}/s)"),
        ("telemetry sent", _v(s["telemetry_sent"])),
        ("commands received", _v(s["commands_received"])),
        (
            "command latency",
            f"p50 {_v(s['p50_ms'])} / p95 {_v(s['p95_ms'])} / p99 {_v(s['p99_ms'])} / "
            f"max {_v(s['max_ms'])} ms",
        ),
        ("within 1 s", f"{100 * s['within_1s']:.3f} %"),
        ("late (> 1 s) / missed", f"{_v(s['late'])} / {_v(s['missed'])}"),
        (
            "losses of separation",
            f"{_v(s['losses_of_separation'])} (closest {_v(s['min_separation_m'], ' m')})",
        ),
        ("landed / new missions", f"{_v(s['landed'])} / {_v(s['renewed'])}"),
        (
            "service compute",
            f"{_v(s['svc_compute_ms_per_s_median'])} ms per s wall, "
            f"{_v(s.get('svc_cpu_ms_per_s_median'))} ms per s CPU (medians); batch mean "
            f"{_v(s['svc_batch_mean_ms_median'])} ms, worst {_v(s['svc_batch_max_ms'])} ms",
        ),
        ("generator loop lag, worst", _v(s["loop_lag_max_ms"], " ms")),
    ]
    fl = s.get("flood")
    if fl:
        drops = s.get("service_drops") or {}
        rows.append(
            (
                "flood (one drone)",
                f"{fl.get('uid')}: {_v(fl.get('sent'))} reports at {_v(fl.get('rate_hz'))}/s "
                f"(target {fl.get('hz_target'):g}/s); service dropped "
                f"{_v(drops.get('rate_limited', 0))} as rate_limited"
                + (f"; error: {fl['error']}" if fl.get("error") else ""),
            )
        )
    zn = s.get("zone")
    if zn:
        rows.append(
            (
                "live zone added",
                f"sent at {_v(zn['sent_s'], ' s')}, answered "
                + (f"at {_v(zn['reply_s'], ' s')}" if zn["reply_s"] is not None else "never")
                + f"; {zn['affected']} drones affected, {zn['commanded_within']} commanded "
                f"round it within {zn['within_s']:g} s ({zn['commanded_round']} in all, "
                f"{zn.get('of_them_held', 0)} of them held short of it; p50 "
                f"{_v(zn['answer_p50_ms'], ' ms')}, p99 {_v(zn['answer_p99_ms'], ' ms')}, max "
                f"{_v(zn['answer_max_ms'], ' ms')}); intrusions {zn['intrusions']} (and "
                f"{zn.get('intrusions_from_near', 0)} by drones within {zn.get('near_m', 0):g} m "
                "of it when it was sent)"
                + (f"; error: {zn['reply_error']}" if zn.get("reply_error") else ""),
            )
        )
    for name, p in s["processes"].items():
        rows.append(
            (
                f"process {name}",
                f"CPU {p['cpu_pct_median']:.0f} % median, {p['cpu_pct_max']:.0f} % max "
                f"(of one core); RSS max {p['rss_mb_max']:.0f} MB",
            )
        )
    if s.get("cluster_cpu_us_per_drone_s") is not None:
        names = [n for n in s["processes"] if n not in GENERATOR_PROCS]
        rows.append(
            (
                "service CPU per drone-second",
                f"{s['cluster_cpu_us_per_drone_s']:.1f} us (median over the seconds; "
                f"{len(names)} process{'es' if len(names) != 1 else ''}: "
                f"{', '.join(names[:4])}{', ...' if len(names) > 4 else ''})",
            )
        )
    mem = s.get("memory")
    if mem:
        rows.append(
            (
                "service memory per drone",
                f"{mem['kb_per_drone']:.1f} KB ({mem['service_rss_base_mb']} -> "
                f"{mem['service_rss_end_mb']} MB for {mem['drones_tracked']:,} drones)",
            )
        )
    if s.get("ramp_verdict"):
        v = s["ramp_verdict"]
        ok = [st for st in s["ramp_steps"] if st["ok"]]
        best = max(ok, key=lambda st: st["drones"], default=None)
        cost = best.get("cpu_us_per_drone_s") if best is not None else None
        rows.append(
            (
                "ramp",
                (
                    f"sustained {best['drones']:,} drones ({best['flying']:,} flying"
                    + (f"; service {cost:.0f} us CPU per drone-second" if cost else "")
                    + "); "
                    if best is not None
                    else "sustained no step; "
                )
                + (
                    f"behind at {v['drones']:,} ({100 * v['within_1s']:.2f} % within 1 s"
                    + (f"; {v['why']})" if "why" in v else ")")
                    if not v["ok"]
                    else f"reached the maximum {v['drones']:,}"
                ),
            )
        )
    if s.get("registrar_error"):
        rows.append(("registrar failed", str(s["registrar_error"])))
    if s.get("client_drops"):
        rows.append(("commands dropped by the client", str(s["client_drops"])))
    if s.get("service_drops"):
        rows.append(("telemetry dropped by the service", str(s["service_drops"])))
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def write_json(result: dict[str, Any], path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(result, indent=1))
    return p


def write_plot(result: dict[str, Any], path: str | Path) -> Path:
    """Latency percentiles and throughput over time (matplotlib, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ps = result["per_second"]
    t = [r["t"] for r in ps]
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    for key, label in (("p50_ms", "p50"), ("p95_ms", "p95"), ("p99_ms", "p99"), ("max_ms", "max")):
        ax1.plot(t, [r[key] if r[key] is not None else float("nan") for r in ps], label=label)
    ax1.axhline(250, color="grey", ls="--", lw=0.8)
    ax1.set_ylabel("command latency (ms)")
    ax1.set_yscale("log")
    ax1.legend(loc="upper left", ncol=4)
    ax1.set_title(
        f"{result['summary']['drones']:,} drones: {result['summary']['service']}", fontsize=9
    )
    ax2.plot(t, [r["sent"] for r in ps], label="telemetry sent /s")
    ax2.plot(t, [r["received"] for r in ps], label="commands received /s")
    ax2.plot(t, [r["drones"] for r in ps], label="drones flying", ls=":")
    bad = [r["late"] + r["missed"] for r in ps]
    ax2.bar(t, bad, color="red", label="late or missed", width=1.0)
    ax2.set_ylabel("per second")
    ax2.legend(loc="upper left", ncol=2, fontsize=8)
    for name in sorted({n for r in ps for n in r["procs"]}):
        ax3.plot(
            t,
            [r["procs"].get(name, {}).get("cpu_pct", float("nan")) for r in ps],
            label=f"{name} CPU %",
        )
    ax3.plot(
        t,
        [r.get("svc_compute_ms_per_s", float("nan")) / 10.0 for r in ps],
        label="service compute (% of a core)",
        ls="--",
    )
    ax3.set_ylabel("% of one core")
    ax3.set_xlabel("time (s)")
    ax3.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=90)
    plt.close(fig)
    return p
