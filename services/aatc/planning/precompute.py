"""Precompute the patch matrices of a box into a store: parallel, resumable, with progress.

The main process is the store's one writer: worker processes (``--workers``) only compute
matrices (``aatc.planning.patches.compute_matrix``) and hand them back; the main process
commits each one as it arrives.  So an interrupted run (Ctrl-C, SIGTERM, a crash) loses at
most the patches still being computed, and the next run with the same arguments skips
every patch whose content hash (parameters + cell + the zones that matter to it) is already
stored, recomputes the changed or damaged ones, and goes on with the rest.
"""

from __future__ import annotations

import multiprocessing
import signal
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import TextIO

import shapely

from aatc.planning.nfzset import nfz_hash
from aatc.planning.patches import (
    PatchId,
    PatchParams,
    cells_covering,
    compute_matrix,
    content_hash,
    zone_query_box,
)
from aatc.planning.store import PatchStore
from aatc.progress import Progress

__all__ = ["PrecomputeResult", "patch_zones", "precompute"]


@dataclass
class PrecomputeResult:
    total: int = 0
    skipped: int = 0
    computed: int = 0
    rebuilt_damaged: int = 0
    interrupted: bool = False
    seconds: float = 0.0
    compute_seconds: list[float] = field(default_factory=list)

    @property
    def patches_per_minute(self) -> float:
        return 60.0 * self.computed / self.seconds if self.seconds > 0 else 0.0


def patch_zones(
    pids: Sequence[PatchId], params: PatchParams, zones: Sequence[shapely.Geometry]
) -> dict[PatchId, list[shapely.Geometry]]:
    """The zones that matter to each patch (in the file's order)."""
    tree = shapely.STRtree(list(zones))
    out = {}
    for pid in pids:
        hit = sorted(int(k) for k in tree.query(zone_query_box(pid, params), "intersects"))
        out[pid] = [zones[k] for k in hit]
    return out


def _worker_init() -> None:
    # Ctrl-C reaches the whole process group: only the main process (the writer) acts on it,
    # so that workers do not die half-way and break the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _work(args: tuple[str, dict, bytes]) -> tuple[str, object]:
    """Worker: compute one matrix (zones travel as WKB: small and picklable)."""
    gh, pdict, wkb = args
    params = PatchParams(**pdict)
    g = shapely.from_wkb(wkb)
    zones = list(g.geoms) if not g.is_empty else []
    return gh, compute_matrix(PatchId.from_geohash(gh), params, zones)


class _Progress:
    """The precompute's bar (``aatc.progress``): patches done, the rate and the time left;
    redrawn on a terminal, a line every few seconds otherwise."""

    def __init__(self, total: int, out: TextIO | None) -> None:
        self.bar = (
            Progress("precompute", total, "patches", out, log_lines=True, log_every_s=5.0)
            if out is not None
            else None
        )
        self.t0 = time.monotonic()

    def show(self, done: int, computed: int, final: bool = False) -> None:
        if self.bar is None:
            return
        el = time.monotonic() - self.t0
        rate = 60.0 * computed / el if el > 0 else 0.0
        left = (self.bar.total or 0) - done
        eta = f"{left / (rate / 60.0):.0f} s" if rate > 0 and left else "-"
        self.bar.update(done, extra=f"{rate:.1f} patches/min, ETA {eta}")
        if final:
            self.bar.close()


def precompute(
    store_dir: str,
    bbox: tuple[float, float, float, float],
    zones: Sequence[shapely.Geometry],
    params: PatchParams,
    workers: int = 1,
    progress: TextIO | None = sys.stderr,
    on_stored: Callable[[str, int], None] | None = None,
) -> PrecomputeResult:
    """Compute and store every patch of ``bbox`` that is not already up to date.

    ``on_stored(geohash, stored_so_far)`` is called after each commit (tests interrupt a
    run from it).  KeyboardInterrupt ends the run cleanly: finished patches stay stored,
    ``result.interrupted`` is set, and the pool is shut down.
    """
    t0 = time.monotonic()
    pids = cells_covering(bbox, params)
    zones = list(zones)
    res = PrecomputeResult(total=len(pids))
    with PatchStore.open_writer(store_dir, params) as store:
        # The store's NFZ set is the one the latest run used: a planner's direct routes
        # and the straightening of long routes check against it.
        store.set_nfz(zones, nfz_hash(zones))
        store.add_box(tuple(float(b) for b in bbox))  # type: ignore[arg-type]
        have = store.content_hashes()
        per = patch_zones(pids, params, zones)
        todo: list[tuple[PatchId, str]] = []
        for pid in pids:
            gh = pid.geohash
            ch = content_hash(params, pid, per[pid])
            if have.get(gh) == ch:
                if not store.verify([gh]):
                    res.skipped += 1
                    continue
                res.rebuilt_damaged += 1
            todo.append((pid, ch))
        bar = _Progress(len(pids), progress)
        done = res.skipped
        bar.show(done, 0)
        jobs = [
            (
                pid.geohash,
                params.as_dict(),
                shapely.to_wkb(shapely.GeometryCollection(per[pid]), hex=False),
            )
            for pid, _ in todo
        ]
        zones_of = {pid.geohash: per[pid] for pid, _ in todo}
        try:
            if workers <= 1 or len(jobs) <= 1:
                for job in jobs:
                    gh, m = _work(job)
                    store.put(m, zones_of[gh])  # type: ignore[arg-type]
                    res.computed += 1
                    res.compute_seconds.append(m.seconds)  # type: ignore[attr-defined]
                    done += 1
                    bar.show(done, res.computed)
                    if on_stored:
                        on_stored(gh, res.computed)
            else:
                # spawn: workers start clean (no inherited locks or threads of the parent).
                ctx = multiprocessing.get_context("spawn")
                with ProcessPoolExecutor(
                    max_workers=workers, mp_context=ctx, initializer=_worker_init
                ) as pool:
                    pending: set[Future] = set()
                    it = iter(jobs)
                    try:
                        # Keep the queue short, so that an interrupt has little to cancel.
                        for job in it:
                            pending.add(pool.submit(_work, job))
                            if len(pending) >= 2 * workers:
                                break
                        while pending:
                            fin, pending = wait(pending, return_when=FIRST_COMPLETED)
                            for fut in fin:
                                gh, m = fut.result()
                                store.put(m, zones_of[gh])  # type: ignore[arg-type]
                                res.computed += 1
                                res.compute_seconds.append(m.seconds)  # type: ignore[attr-defined]
                                done += 1
                                bar.show(done, res.computed)
                                if on_stored:
                                    on_stored(gh, res.computed)
                                nxt = next(it, None)
                                if nxt is not None:
                                    pending.add(pool.submit(_work, nxt))
                    except BaseException:
                        for fut in pending:
                            fut.cancel()
                        pool.shutdown(wait=False, cancel_futures=True)
                        raise
        except KeyboardInterrupt:
            res.interrupted = True
        bar.show(done, res.computed, final=True)
    res.seconds = time.monotonic() - t0
    return res
