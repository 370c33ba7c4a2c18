"""The persistent store of patch cost matrices: one SQLite file, one writer, many readers.

Why SQLite (the standard library's ``sqlite3``): an embedded, transactional, crash-safe file
that many processes can read while one writes (WAL journal mode: readers never block the
writer and always see whole committed patches), with nothing to install or run beside the
planner.  The matrices are small (``docs/global-nav.md``: well under 1 MB for 100 km x
100 km at the defaults), so a key-value store tuned for large values buys nothing.

Layout (``DIR/patches.sqlite``):

* ``meta(key, value)``: schema version, the patch parameters (precision, spacing, margin,
  arc segments), the NFZ set (every zone as lng/lat WKB) with its content hash, and the
  boxes precomputed so far;
* ``patches``: one row per geohash cell: its content hash (``patches.content_hash``: the
  parameters, the cell and the zones that matter to it), its edge points, its condensed
  float32 cost matrix, the zones that matter to it (lng/lat WKB) and a sha256 checksum over
  all of these.  Every read recomputes the checksum: a damaged row is an error naming the
  patch (and ``precompute`` recomputes it), never a silently wrong route.

One writer: ``PatchStore.open_writer`` takes an exclusive ``flock`` on ``DIR/writer.lock``
for as long as it is open, so a second ``aatc precompute`` on the same store fails at once
with a clear message.  Each patch is committed on its own, so an interrupted precompute
keeps every patch it finished.  Readers (``PatchStore.open_reader``) open the file
read-only.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sqlite3
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from aatc.planning.patches import PatchMatrix, PatchParams

__all__ = ["SCHEMA", "PatchRecord", "PatchStore", "StoreError"]

SCHEMA = 1
DB_NAME = "patches.sqlite"
LOCK_NAME = "writer.lock"


class StoreError(RuntimeError):
    """The store is missing, busy, of another layout, or damaged; the message says which."""


@dataclass(frozen=True, eq=False)
class PatchRecord:
    """One stored patch, checksum verified."""

    geohash: str
    content_hash: str
    points: np.ndarray
    costs: np.ndarray
    zones: tuple[shapely.Geometry, ...]
    seconds: float


def _checksum(geohash: str, content_hash: str, points: bytes, costs: bytes, zones: bytes) -> str:
    h = hashlib.sha256()
    for part in (geohash.encode(), content_hash.encode(), points, costs, zones):
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    return h.hexdigest()


def _zones_blob(zones: Sequence[shapely.Geometry]) -> bytes:
    return shapely.to_wkb(shapely.GeometryCollection(list(zones)), hex=False)


def _zones_from_blob(blob: bytes) -> tuple[shapely.Geometry, ...]:
    g = shapely.from_wkb(blob)
    return tuple(g.geoms) if not g.is_empty else ()


class PatchStore:
    """A store directory; use ``open_writer`` / ``open_reader``."""

    def __init__(self, path: Path, conn: sqlite3.Connection, lock_fd: int | None) -> None:
        self.path = path
        self._conn = conn
        self._lock_fd = lock_fd

    # --- opening ------------------------------------------------------------------

    @classmethod
    def open_writer(cls, directory: str | os.PathLike[str], params: PatchParams) -> PatchStore:
        """Open (creating if needed) for writing; the parameters must match a store's own."""
        d = Path(directory)
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(f"{d}: cannot create the store directory: {exc.strerror}") from None
        import fcntl  # POSIX only, and only a writer needs it: readers open anywhere

        fd = os.open(d / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise StoreError(
                f"{d}: another writer (aatc precompute) holds the store; wait for it to finish"
            ) from None
        try:
            conn = sqlite3.connect(d / DB_NAME, timeout=30.0, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")
            conn.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value BLOB)")
            conn.execute(
                "CREATE TABLE IF NOT EXISTS patches (geohash TEXT PRIMARY KEY, "
                "content_hash TEXT NOT NULL, n INTEGER NOT NULL, points BLOB NOT NULL, "
                "costs BLOB NOT NULL, zones BLOB NOT NULL, seconds REAL NOT NULL, "
                "checksum TEXT NOT NULL)"
            )
            store = cls(d, conn, fd)
            have = store.meta("params")
            if have is None:
                store.set_meta("schema", str(SCHEMA))
                store.set_meta("params", json.dumps(params.as_dict(), sort_keys=True))
            else:
                store._check_schema()
                if json.loads(have) != params.as_dict():
                    raise StoreError(
                        f"{d}: the store was built with {json.loads(have)}, not "
                        f"{params.as_dict()}; use another --store directory"
                    )
        except sqlite3.DatabaseError as exc:
            os.close(fd)
            raise StoreError(f"{d / DB_NAME}: not a usable patch store: {exc}") from None
        except StoreError:
            conn.close()
            os.close(fd)
            raise
        return store

    @classmethod
    def open_reader(cls, directory: str | os.PathLike[str]) -> PatchStore:
        """Open an existing store read-only (any number of processes at once)."""
        d = Path(directory)
        db = d / DB_NAME
        if not db.is_file():
            raise StoreError(f"{d}: no patch store here (run aatc precompute --store {d} first)")
        try:
            # One planner thread uses it at a time, not always the one that opened it.
            conn = sqlite3.connect(
                f"file:{db}?mode=ro", uri=True, timeout=30.0, check_same_thread=False
            )
            store = cls(d, conn, None)
            store._check_schema()
            if store.meta("params") is None:
                raise StoreError(f"{db}: the store has no parameters (never written)")
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"{db}: not a usable patch store: {exc}") from None
        return store

    def _check_schema(self) -> None:
        v = self.meta("schema")
        if v != str(SCHEMA):
            raise StoreError(f"{self.path}: store schema {v!r}, this program reads {SCHEMA}")

    def close(self) -> None:
        if self._lock_fd is not None:
            # Back to a rollback journal once written: readers then need no -shm/-wal files,
            # so the store also works from a read-only directory or volume.  Readers still
            # open (WAL) make this fail harmlessly; the next writer switches to WAL again.
            with contextlib.suppress(sqlite3.OperationalError):
                self._conn.execute("PRAGMA journal_mode=DELETE")
        self._conn.close()
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def __enter__(self) -> PatchStore:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    # --- meta -------------------------------------------------------------------------

    def meta(self, key: str) -> str | None:
        row = self._conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        if row is None:
            return None
        v = row[0]
        return v.decode() if isinstance(v, bytes) else str(v)

    def set_meta(self, key: str, value: str | bytes) -> None:
        self._need_writer()
        self._conn.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))

    @property
    def params(self) -> PatchParams:
        return PatchParams(**json.loads(self.meta("params") or "{}"))

    def set_nfz(self, zones: Sequence[shapely.Geometry], nfz_hash: str) -> None:
        """Record the whole NFZ set (the planner's direct routes and straightening use it)."""
        self._need_writer()
        self._conn.execute("BEGIN IMMEDIATE")
        blob = _zones_blob(zones)
        self._conn.execute("INSERT OR REPLACE INTO meta VALUES ('nfz', ?)", (blob,))
        self._conn.execute("INSERT OR REPLACE INTO meta VALUES ('nfz_hash', ?)", (nfz_hash,))
        self._conn.execute(
            "INSERT OR REPLACE INTO meta VALUES ('nfz_check', ?)",
            (hashlib.sha256(blob).hexdigest(),),
        )
        self._conn.execute("COMMIT")

    def nfz(self) -> tuple[shapely.Geometry, ...]:
        row = self._conn.execute("SELECT value FROM meta WHERE key = 'nfz'").fetchone()
        if row is None:
            return ()
        blob = bytes(row[0])
        if hashlib.sha256(blob).hexdigest() != self.meta("nfz_check"):
            raise StoreError(f"{self.path}: the stored NFZ set fails its checksum (damaged)")
        return _zones_from_blob(blob)

    def add_box(self, bbox: tuple[float, float, float, float]) -> None:
        boxes = self.boxes()
        if list(bbox) not in [list(b) for b in boxes]:
            boxes.append(tuple(bbox))
            self.set_meta("boxes", json.dumps([list(b) for b in boxes]))

    def boxes(self) -> list[tuple[float, float, float, float]]:
        raw = self.meta("boxes")
        return [tuple(b) for b in json.loads(raw)] if raw else []  # type: ignore[misc]

    # --- patches ----------------------------------------------------------------------

    def _need_writer(self) -> None:
        if self._lock_fd is None:
            raise StoreError(f"{self.path}: opened read-only")

    def put(self, m: PatchMatrix, zones: Sequence[shapely.Geometry]) -> None:
        """Store (or replace) one patch, committed at once."""
        self._need_writer()
        pts = np.ascontiguousarray(m.points, dtype="<f8").tobytes()
        costs = np.ascontiguousarray(m.costs, dtype="<f4").tobytes()
        zb = _zones_blob(zones)
        gh = m.pid.geohash
        check = _checksum(gh, m.content_hash, pts, costs, zb)
        self._conn.execute(
            "INSERT OR REPLACE INTO patches VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (gh, m.content_hash, m.n, pts, costs, zb, float(m.seconds), check),
        )

    def content_hashes(self) -> dict[str, str]:
        """geohash -> content hash of every stored patch (for skipping up-to-date ones)."""
        return dict(self._conn.execute("SELECT geohash, content_hash FROM patches"))

    def get(self, geohash: str) -> PatchRecord | None:
        """One patch, checksum-verified; None if it is not stored."""
        row = self._conn.execute(
            "SELECT content_hash, n, points, costs, zones, seconds, checksum FROM patches "
            "WHERE geohash = ?",
            (geohash,),
        ).fetchone()
        if row is None:
            return None
        ch, n, pts, costs, zb, secs, check = row
        pts, costs, zb = bytes(pts), bytes(costs), bytes(zb)
        if _checksum(geohash, ch, pts, costs, zb) != check:
            raise StoreError(
                f"{self.path}: patch {geohash} fails its checksum (damaged); "
                "re-run aatc precompute to rebuild it"
            )
        points = np.frombuffer(pts, dtype="<f8").reshape(-1, 2)
        cond = np.frombuffer(costs, dtype="<f4")
        if len(points) != n or len(cond) != n * (n - 1) // 2:
            raise StoreError(f"{self.path}: patch {geohash} has inconsistent sizes")
        return PatchRecord(geohash, ch, points, cond, _zones_from_blob(zb), float(secs))

    def verify(self, geohashes: Iterable[str] | None = None) -> list[str]:
        """Geohashes of the stored patches that fail their checksum."""
        names = list(geohashes) if geohashes is not None else self.geohashes()
        bad = []
        for gh in names:
            try:
                self.get(gh)
            except StoreError:
                bad.append(gh)
        return bad

    def geohashes(self) -> list[str]:
        return [r[0] for r in self._conn.execute("SELECT geohash FROM patches ORDER BY geohash")]

    def stats(self) -> dict[str, float]:
        n, pts, costs, zones = self._conn.execute(
            "SELECT COUNT(*), COALESCE(SUM(LENGTH(points)), 0), COALESCE(SUM(LENGTH(costs)), 0), "
            "COALESCE(SUM(LENGTH(zones)), 0) FROM patches"
        ).fetchone()
        size = sum(
            (self.path / f).stat().st_size
            for f in (DB_NAME, DB_NAME + "-wal")
            if (self.path / f).exists()
        )
        return {
            "patches": int(n),
            "matrix_bytes": int(costs),
            "points_bytes": int(pts),
            "zone_bytes": int(zones),
            "file_bytes": int(size),
        }
