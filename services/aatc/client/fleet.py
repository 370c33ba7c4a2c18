"""The client library's bulk path: thousands of drones of one process, as arrays.

A ``Drone`` handle declares a Zenoh publisher and a subscriber of its own;
declaring one costs about 1-3 ms on a 2-core machine, so a process carrying
10,000 drones would spend half a minute just starting.  A ``Fleet`` keeps the
**per-drone wire protocol** exactly (each drone registers on its own key,
puts its telemetry on ``aatc/t/<uid>/<cell>`` (``aatc.wire.keys``) and gets its commands on
``aatc/drone/<uid>/command``) and shares the bookkeeping instead:

* telemetry is put on each drone's key without a declared publisher (BLOCK
  congestion control, as the protocol asks), from arrays of positions and
  velocities;
* commands come through **one** subscriber on the fleet's uid prefix
  (``aatc/drone/<prefix>$*/command``) into a ring that Zenoh fills without
  Python; ``drain`` takes them, stamps their arrival, and decodes and
  validates them on the caller's thread, dropping invalid, misaddressed and
  stale ones (the drone rule: a command not newer than the last one taken);
* registrations run a bounded number at a time.

Every uid of a fleet starts with its prefix, made of characters a key chunk
keeps as they are (``A-Z a-z 0-9 - _ . ~``).
"""

from __future__ import annotations

import re
import time
from collections import Counter
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import zenoh

from aatc.client.core import REGISTER_TIMEOUT_S, Client, ServiceError
from aatc.geo import geohash
from aatc.wire import keys
from aatc.wire.messages import (
    Command,
    RegisterReply,
    RegisterRequest,
    WireError,
    telemetry_bytes,
)
from aatc.wire.ring import declare_ring, take_waiting

__all__ = ["CommandArrivals", "Fleet", "register_many"]

_PREFIX_RE = re.compile(r"[A-Za-z0-9._~-]{1,32}")
#: Commands waiting for ``drain`` at most (the oldest go first beyond).
COMMAND_RING = 200_000


@dataclass(frozen=True)
class CommandArrivals:
    """Commands taken by one ``Fleet.drain``, one row each, in arrival order."""

    index: np.ndarray  # (K,) int: the drone's index in the fleet
    recv_s: np.ndarray  # (K,) float: arrival, time.monotonic() on the Zenoh thread
    tick_s: np.ndarray  # (K,) float: the command's tick
    kind: np.ndarray  # (K,) int8: CommandKind
    vel_enu_mps: np.ndarray  # (K, 3)
    #: (K, 3) lng/lat/alt of the waypoint each command steers to (NaN: none, e.g. HOLD).
    next_wp: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.index)


class Fleet:
    """Many drones of one ``Client``: see the module docstring."""

    def __init__(self, client: Client, prefix: str, uids: Sequence[str]) -> None:
        if not _PREFIX_RE.fullmatch(prefix):
            raise ValueError(
                f"fleet prefix {prefix!r}: 1..32 characters of A-Z a-z 0-9 - _ . ~ (key-safe)"
            )
        bad = [u for u in uids if not u.startswith(prefix)]
        if bad:
            raise ValueError(f"fleet uids must start with {prefix!r}; these do not: {bad[:5]}")
        self.client = client
        self.prefix = prefix
        self.uids: list[str] = []
        self.index: dict[str, int] = {}
        #: Each drone's telemetry key and the cell it was made for (None: none yet).
        self._tel_keys: list[zenoh.KeyExpr | None] = []
        self._tel_cells: list[str] = []
        self._cmd_keys: list[str] = []
        self._seq = np.zeros(0, np.int64)
        self._last_order: list[tuple[int, float, int, int] | None] = []
        #: Commands dropped by reason (invalid, uid_mismatch, unknown_uid, stale_command).
        self.drops: Counter[str] = Counter()
        self.add(uids)
        # The prefix's chunk is the prefix itself (key-safe); ``$*`` matches the rest
        # of the chunk, so this subscriber hears exactly this fleet's command keys.
        probe = keys.drone_command(prefix)
        chunk = keys.uid_chunk(prefix)
        key_expr = probe.replace(f"/{chunk}/", f"/{chunk}$*/", 1)
        # A ring (``aatc.wire.ring``): a callback per command would take the GIL from
        # the caller's loop, and a receiver waiting for it slows the service's puts.
        self._sub = declare_ring(client.session, key_expr, COMMAND_RING)

    def __len__(self) -> int:
        return len(self.uids)

    def add(self, uids: Sequence[str]) -> np.ndarray:
        """Add drones (uids starting with the prefix); returns their indices."""
        start = len(self.uids)
        for uid in uids:
            if not uid.startswith(self.prefix):
                raise ValueError(f"fleet uid {uid!r} does not start with {self.prefix!r}")
            if uid in self.index:
                raise ValueError(f"fleet uid {uid!r} is already in the fleet")
            self.index[uid] = len(self.uids)
            self.uids.append(uid)
            self._tel_keys.append(None)
            self._tel_cells.append("")
            self._cmd_keys.append(keys.drone_command(uid))
            self._last_order.append(None)
        # Numbering starts at the current time in ms, like ``Drone``: a restarted
        # process counts on upward and the service does not take it for a replay.
        more = np.full(len(uids), int(time.time() * 1000), np.int64)
        self._seq = np.concatenate([self._seq, more])
        return np.arange(start, len(self.uids))

    # --- registration -------------------------------------------------------------

    def new_flight(self, index: Sequence[int] | np.ndarray) -> None:
        """Drones ``index`` register again (elsewhere, say): their commands are ordered
        afresh, as the service restarts their seqs."""
        for i in index:
            self._last_order[int(i)] = None

    def register(
        self,
        index: Sequence[int] | np.ndarray,
        waypoints: Sequence[np.ndarray],
        in_flight: int = 16,
        timeout_s: float = REGISTER_TIMEOUT_S,
    ) -> list[RegisterReply | Exception]:
        """Register drones ``index[j]`` with ``waypoints[j]`` ((K, 3) lng/lat/alt), ``in_flight``
        at a time; one reply per drone, or the exception (``ServiceError``...) it raised."""
        idx = [int(i) for i in index]
        if len(idx) != len(waypoints):
            raise ValueError("register: one waypoint array per drone")
        self.new_flight(idx)

        return register_many(
            self.client, [self.uids[i] for i in idx], waypoints, in_flight, timeout_s
        )

    # --- telemetry ------------------------------------------------------------------

    def send_telemetry(
        self,
        index: np.ndarray,
        pos_lla: np.ndarray,
        vel_enu_mps: np.ndarray,
        t: float,
        status: str = "flying",
    ) -> np.ndarray:
        """One report per drone ``index[j]`` (position lng/lat/alt, velocity east/north/up);
        returns the seqs sent."""
        index = np.asarray(index, np.int64)
        self._seq[index] += 1
        seqs = self._seq[index]
        pos_arr = np.asarray(pos_lla, np.float64)
        # The key carries the report's cell (``keys.drone_telemetry``): one vectorised
        # encode, and a new key only for the drones that moved into another cell.
        cells = geohash.encode(pos_arr[:, 0], pos_arr[:, 1], keys.TELEMETRY_CELL_PRECISION)
        pos = pos_arr.tolist()
        vel = np.asarray(vel_enu_mps, np.float64).tolist()
        put = self.client.session.put
        block = zenoh.CongestionControl.BLOCK
        t = float(t)
        uids, tel_keys, tel_cells = self.uids, self._tel_keys, self._tel_cells
        for j, (i, seq, cell) in enumerate(
            zip(index.tolist(), seqs.tolist(), cells.tolist(), strict=True)
        ):
            key = tel_keys[i]
            if key is None or tel_cells[i] != cell:
                key = tel_keys[i] = zenoh.KeyExpr(keys.drone_telemetry(uids[i], cell))
                tel_cells[i] = cell
            put(
                key,
                telemetry_bytes(uids[i], seq, t, pos[j], vel[j], status),
                congestion_control=block,
            )
        return seqs

    # --- commands ---------------------------------------------------------------------

    def drain(self) -> CommandArrivals:
        """Decode the commands that arrived since the last call (on the caller's thread).

        They are stamped when taken: a caller that drains every few
        milliseconds (the load generator: every 20 ms) overstates their
        latency by at most that much, never understates it.
        """
        items = take_waiting(self._sub, COMMAND_RING)
        arrived = time.monotonic()
        idx: list[int] = []
        recv: list[float] = []
        tick: list[float] = []
        kind: list[int] = []
        vel: list[tuple[float, float, float]] = []
        nxt: list[tuple[float, float, float]] = []
        nan3 = (np.nan, np.nan, np.nan)
        for sample in items:
            key = str(sample.key_expr)
            try:
                cmd = Command.decode(sample.payload.to_bytes())
            except WireError as exc:
                self.drops[exc.code] += 1
                continue
            i = self.index.get(cmd.uid, -1)
            if i < 0:
                self.drops["unknown_uid"] += 1
                continue
            # The key the service puts on; any other spelling is decoded to compare.
            if key != self._cmd_keys[i] and keys.uid_from_key(key) != cmd.uid:
                self.drops["uid_mismatch"] += 1
                continue
            order = cmd.order()
            last = self._last_order[i]
            if last is not None and order <= last:
                self.drops["stale_command"] += 1
                continue
            self._last_order[i] = order
            idx.append(i)
            recv.append(arrived)
            tick.append(cmd.tick)
            kind.append(cmd.kind)
            vel.append(cmd.vel)
            nxt.append(cmd.next_waypoint or nan3)
        return CommandArrivals(
            np.array(idx, np.int64),
            np.array(recv, np.float64),
            np.array(tick, np.float64),
            np.array(kind, np.int8),
            np.array(vel, np.float64).reshape(-1, 3),
            np.array(nxt, np.float64).reshape(-1, 3),
        )

    def close(self) -> None:
        self._sub.undeclare()


def register_many(
    client: Client,
    uids: Sequence[str],
    waypoints: Sequence[np.ndarray],
    in_flight: int = 16,
    timeout_s: float = REGISTER_TIMEOUT_S,
) -> list[RegisterReply | Exception]:
    """Register each of ``uids`` with its ``waypoints``, ``in_flight`` at a time; one reply
    per drone, in order, or the exception (``ServiceError``...) it raised."""

    def one(j: int) -> RegisterReply | Exception:
        uid = uids[j]
        req = RegisterRequest(uid, np.asarray(waypoints[j], dtype=np.float64))
        try:
            return RegisterReply.decode(
                client.query(keys.drone_register(uid), req.encode(), timeout_s)
            )
        except (ServiceError, TimeoutError, WireError) as exc:
            return exc

    if not uids:
        return []
    with ThreadPoolExecutor(max_workers=max(1, min(in_flight, len(uids)))) as pool:
        return list(pool.map(one, range(len(uids))))
