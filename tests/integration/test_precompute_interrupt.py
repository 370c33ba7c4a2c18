"""``aatc precompute`` in a real process: SIGINT mid-run keeps finished patches; a re-run resumes.

Two workers over a box of 10 precision-4 patches with points every 125 m (about a second
of work per patch on a quiet machine), interrupted as soon as the first patch is committed.
"""

from __future__ import annotations

import re
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

from zenoh_proc import ROOT

from aatc.planning.nfzset import synthetic_nfz, write_nfz
from aatc.planning.patches import PatchParams, cells_covering

BBOX = (-1.05, 51.0, -0.36, 51.68)
ARGS = ["--workers", "2", "--spacing-m", "125"]


def _stored(store: Path) -> int:
    db = store / "patches.sqlite"
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as conn:
            return int(conn.execute("SELECT COUNT(*) FROM patches").fetchone()[0])
    except sqlite3.OperationalError:
        return 0  # the table is not created yet


def test_sigint_keeps_finished_patches_and_the_rerun_resumes(tmp_path: Path) -> None:
    nfz = tmp_path / "nfz.geojson"
    write_nfz(synthetic_nfz(BBOX, zones=40, seed=2), nfz)
    store = tmp_path / "store"
    total = len(cells_covering(BBOX, PatchParams(spacing_m=250.0)))
    assert total >= 4
    bbox = ",".join(str(x) for x in BBOX)
    cmd = [sys.executable, "-m", "aatc.cli", "precompute", f"--bbox={bbox}", "--nfz", str(nfz),
           "--store", str(store), *ARGS]  # fmt: skip
    # A test run started in the background by a non-interactive shell inherits SIGINT
    # ignored, and Python then keeps it ignored: give the child Ctrl-C's default back.
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 240.0
        while _stored(store) < 1:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no patch stored in time"
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    kept = _stored(store)
    assert proc.returncode == 130, (out, err)
    assert "interrupted" in err
    assert 1 <= kept < total
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    m = re.search(r"(\d+) patches in the box, (\d+) already stored, (\d+) computed", again.stdout)
    assert m, again.stdout
    assert (int(m[1]), int(m[2]), int(m[3])) == (total, kept, total - kept)
    assert _stored(store) == total
