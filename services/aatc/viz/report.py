"""A run's outputs with its pictures: ``aatc.bench.report`` writes ``report.json`` and
``events.json``; this adds what the visualiser draws of them beside (the compact log
``events.aatcviz``, a summary plot per scenario, ``report.html``) and records in
``report.json`` how to open the log in ``aatc viz``."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from aatc.bench import report as bench_report

__all__ = ["write_outputs", "write_pictures"]


def write_outputs(
    out_dir: str | os.PathLike[str], reports: list[dict[str, Any]], logs: list[dict[str, Any]]
) -> tuple[Path, Path]:
    """``report.json``, ``events.json`` and the pictures of them, in ``out_dir``."""
    return bench_report.write_outputs(out_dir, reports, logs, pictures=write_pictures)


def write_pictures(
    out: Path, reports: list[dict[str, Any]], logs: list[dict[str, Any]], log_path: Path
) -> dict[str, Any]:
    """The compact log, the summary plots and the HTML page; the ``visualiser`` entry."""
    from aatc.viz.compact import companion_path, write_compact
    from aatc.viz.summary import (
        viewer_command,
        viewer_url,
        write_report_html,
        write_summary_plots,
    )

    compact = write_compact(companion_path(log_path), logs, bench_report.REPORT_VERSION)
    plots = write_summary_plots(out, reports, logs)
    page = write_report_html(out, reports, log_path, plots)
    return {
        "command": viewer_command(log_path.resolve()),
        "url": viewer_url(log_path),
        "compact_log": compact.name,
        "summary_plots": [p.name for p in plots],
        "report_html": page.name,
    }
