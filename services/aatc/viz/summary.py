"""Pictures beside the report of ``aatc run``: per-scenario summary plots, an
HTML page that shows them, and the command that opens the log in ``aatc viz``.

Each scenario gets ``summary-NN-<name>.png``: on the left the separation over
time (the least centre-to-centre distance between two airborne drones, and
between a drone and a manned aircraft, at every logged tick, against the
10 m requirement); on the right the energy each drone used (the report's
``energy_j``), coloured by how its flight ended.  ``report.html`` gathers the
plots with the summary numbers and the ``aatc viz`` command / link.

Matplotlib draws through its Agg canvas directly (no pyplot, no GUI backend,
no global state), so this works headless and from threads.
"""

from __future__ import annotations

import html
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from aatc.constants import SEPARATION_M
from aatc.geo.frame import LocalFrame

__all__ = [
    "separation_series",
    "viewer_command",
    "viewer_url",
    "write_report_html",
    "write_summary_plots",
]

DEFAULT_PORT = 8000
STATE_COLORS = {
    "landed": "#2e9d46",
    "dead": "#d62728",
    "stuck": "#8c564b",
    "unrouted": "#5f6368",
    "flying": "#1f6fd1",
    "pending": "#9aa0a6",
}


def viewer_command(log_path: str | os.PathLike[str]) -> str:
    """The shell command that opens ``log_path`` in the visualiser."""
    return f"aatc viz {_shell_quote(str(log_path))}"


def viewer_url(log_path: str | os.PathLike[str], sim: int | None = None) -> str:
    """The page that command serves, opened on this log (and simulation)."""
    url = f"http://127.0.0.1:{DEFAULT_PORT}/?log={Path(log_path).name}"
    return url + (f"&sim={sim}" if sim is not None else "")


def separation_series(log: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per logged tick: time, least drone-drone and least drone-manned distance
    (metres, centre to centre, NaN when fewer than two drones / no aircraft
    are airborne)."""
    frames = log["frames"]
    n = len(log["drones"])
    T = len(frames)
    t = np.array([f["t"] for f in frames], float)
    dd = np.full(T, np.nan)
    dm = np.full(T, np.nan)
    if T == 0 or n == 0:
        return t, dd, dm
    flying_code = log["state_names"].index("flying") if "flying" in log["state_names"] else 1
    lla = np.array([f["drones"] for f in frames], float)[:, :, :3]  # (T, N, 3)
    state = np.array([f["state"] for f in frames])
    ref = lla[0, 0]
    frame = LocalFrame.around(float(ref[0]), float(ref[1]))
    xyz = frame.to_local(lla[..., 0], lla[..., 1], lla[..., 2])
    m = len(log.get("manned", []))
    mxyz = None
    if m:
        mp = np.array(
            [[p if p is not None else [np.nan] * 3 for p in (f.get("manned") or [None] * m)]
             for f in frames], float,
        )  # fmt: skip
        gone = ~np.isfinite(mp[..., 0])
        mp[gone] = ref  # utm refuses NaN: convert a stand-in, then mark it absent again
        mxyz = frame.to_local(mp[..., 0], mp[..., 1], mp[..., 2])
        mxyz[gone] = np.nan
    for k in range(T):
        air = xyz[k][state[k] == flying_code]
        if len(air) >= 2:
            d, _ = cKDTree(air).query(air, k=2)
            dd[k] = d[:, 1].min()
        if mxyz is not None and len(air):
            ac = mxyz[k][np.isfinite(mxyz[k, :, 0])]
            if len(ac):
                dm[k] = np.linalg.norm(air[:, None, :] - ac[None, :, :], axis=2).min()
    return t, dd, dm


def write_summary_plots(
    out_dir: str | os.PathLike[str], reports: list[dict[str, Any]], logs: list[dict[str, Any]]
) -> list[Path]:
    """One PNG per scenario in ``out_dir`` (``summary-NN-<name>.png``); returns
    their paths in scenario order."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, (rep, log) in enumerate(zip(reports, logs, strict=True)):
        fig = Figure(figsize=(11, 4), dpi=100, layout="constrained")
        FigureCanvasAgg(fig)
        ax_sep, ax_en = fig.subplots(1, 2, width_ratios=[3, 2])
        _plot_separation(ax_sep, log)
        _plot_energy(ax_en, rep)
        fig.suptitle(_title(rep), fontsize=11)
        path = out / f"summary-{k + 1:02d}-{_slug(rep['name'])}.png"
        tmp = path.with_suffix(".tmp.png")
        fig.savefig(tmp, format="png")
        os.replace(tmp, path)
        paths.append(path)
    return paths


def _plot_separation(ax: Any, log: dict[str, Any]) -> None:
    t, dd, dm = separation_series(log)
    if np.isfinite(dd).any():
        ax.plot(t, dd, color="#1f6fd1", lw=1.3, label="drone - drone")
    if np.isfinite(dm).any():
        ax.plot(t, dm, color="#c88c00", lw=1.3, label="drone - manned")
    ax.axhline(SEPARATION_M, color="#d62728", lw=1, ls="--", label=f"required {SEPARATION_M:g} m")
    ax.set_yscale("log")
    vals = np.concatenate([dd[np.isfinite(dd)], dm[np.isfinite(dm)]])
    top = max(100.0, float(vals.max()) * 1.3) if len(vals) else 100.0
    ax.set_ylim(1.0, top)
    ax.set_xlim(float(t[0]) if len(t) else 0.0, float(t[-1]) if len(t) > 1 else 1.0)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("least separation (m, log scale)")
    ax.set_title("Separation over time (each logged tick)", fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    if not len(vals):
        ax.text(0.5, 0.5, "never two drones airborne at once", ha="center",
                transform=ax.transAxes, color="#5f6368")  # fmt: skip
    ax.legend(loc="lower right", fontsize=8)


def _plot_energy(ax: Any, rep: dict[str, Any]) -> None:
    drones = rep["drones"]
    kj = np.array([d["energy_j"] / 1000.0 for d in drones])
    colors = [STATE_COLORS.get(d["state"], "#9aa0a6") for d in drones]
    if len(drones) <= 40:
        x = np.arange(len(drones))
        ax.bar(x, kj, color=colors)
        ax.set_xticks(x, [d["uid"] for d in drones], rotation=90 if len(drones) > 8 else 0,
                      fontsize=7 if len(drones) > 8 else 9)  # fmt: skip
        ax.set_ylabel("energy (kJ)")
    else:
        # Too many bars to read: the distribution, split by outcome.
        states = sorted({d["state"] for d in drones})
        data = [kj[[d["state"] == s for d in drones]] for s in states]
        ax.hist(data, bins=30, stacked=True, color=[STATE_COLORS.get(s, "#9aa0a6") for s in states],
                label=states)  # fmt: skip
        ax.set_xlabel("energy (kJ)")
        ax.set_ylabel("drones")
        ax.yaxis.get_major_locator().set_params(integer=True)
        ax.legend(fontsize=8)
    ax.set_title("Energy per drone (colour: how it ended)", fontsize=10)
    ax.grid(True, axis="y", alpha=0.25)
    seen = sorted({d["state"] for d in drones})
    if len(drones) <= 40 and seen:
        from matplotlib.patches import Patch

        # Headroom above the tallest bar keeps the legend off the bars.
        ax.set_ylim(0, max(1e-3, float(kj.max())) * 1.3)
        ax.legend(handles=[Patch(color=STATE_COLORS.get(s, "#9aa0a6"), label=s) for s in seen],
                  fontsize=8, loc="upper right", ncol=len(seen))  # fmt: skip


def _title(rep: dict[str, Any]) -> str:
    return (
        f"{rep['name']}: {rep['drones_total']} drones, {rep['drones_landed']} landed, "
        f"{rep['drones_dead']} dead, losses of separation {rep['losses_of_separation']}, "
        f"NFZ intrusions {rep['nfz_intrusions']}"
    )


def write_report_html(
    out_dir: str | os.PathLike[str],
    reports: list[dict[str, Any]],
    log_path: str | os.PathLike[str],
    plots: list[Path],
) -> Path:
    """``report.html``: the summary plots with each scenario's numbers and links
    that open it in the visualiser."""
    out = Path(out_dir)
    cmd = viewer_command(Path(log_path).resolve())
    rows = []
    for k, (rep, plot) in enumerate(zip(reports, plots, strict=True)):
        eff = rep["mean_path_efficiency"]
        rows.append(
            f"<section><h2>{html.escape(rep['name'])}</h2>"
            f"<p>{rep['drones_total']} drones: {rep['drones_landed']} landed, "
            f"{rep['drones_dead']} dead, {rep['drones_stuck']} stuck, "
            f"{rep['drones_unreachable']} unreachable; losses of separation "
            f"{rep['losses_of_separation']}, NFZ intrusions {rep['nfz_intrusions']}; mean path "
            f"efficiency {eff if eff is not None else '-'}. "
            f'<a href="{html.escape(viewer_url(log_path, k))}">play it in the visualiser</a></p>'
            f'<img src="{html.escape(plot.name)}" alt="summary plot of {html.escape(rep["name"])}">'
            f"</section>"
        )
    page = (
        "<!doctype html><html lang='en'><head><meta charset='utf-8'><title>AATC run report</title>"
        "<style>body{font:14px system-ui,sans-serif;margin:20px;max-width:1150px}"
        "img{max-width:100%}code{background:#f1f3f4;padding:2px 5px}</style></head><body>"
        "<h1>AATC run report</h1>"
        f"<p>Open the event log in the visualiser: <code>{html.escape(cmd)}</code>, then "
        f'<a href="{html.escape(viewer_url(log_path))}">{html.escape(viewer_url(log_path))}</a>. '
        "Numbers: <a href='report.json'>report.json</a>.</p>" + "".join(rows) + "</body></html>\n"
    )
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path


def _slug(name: str) -> str:
    s = re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")
    return s[:48] or "scenario"


def _shell_quote(s: str) -> str:
    return s if re.fullmatch(r"[A-Za-z0-9_./:@%+=-]+", s) else "'" + s.replace("'", "'\\''") + "'"
