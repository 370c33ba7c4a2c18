"""The drone client library: what a drone integrator uses to talk to AATC.

::

    from aatc.client import connect

    with connect(["tcp/127.0.0.1:7447"]) as client:
        drone = client.drone("d1")
        route = drone.register([(-0.17, 51.50, 50.0), (-0.16, 51.51, 60.0)])
        drone.on_command(lambda cmd: print(cmd.kind, cmd.vel))
        drone.send_telemetry(pos=(-0.17, 51.50, 50.0), vel=(0.0, 0.0, 0.0), t=1.0)
        for cmd in drone.commands(timeout_s=3.0):
            ...

A ``Client`` is one Zenoh session in client mode listing every router
endpoint (Zenoh moves to another router by itself when one dies); it can
carry many drones.  Commands arrive on a Zenoh thread and are only queued
there; one dispatcher thread of the client decodes them, drops invalid or
stale ones (a lower ``term`` than seen, or an older ``seq``), and hands them
to callbacks, iterators and waiters.  Callbacks therefore run on the client's
thread, never on Zenoh's, and may call the client.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import zenoh

from aatc.config import ConfigError, zenoh_config, zenoh_reason
from aatc.geo import geohash
from aatc.wire import keys
from aatc.wire.messages import (
    AirspaceReply,
    AirspaceRequest,
    Command,
    EnvReply,
    EnvRequest,
    ErrorReply,
    IngestReply,
    LockstepIngest,
    LockstepTick,
    RegisterReply,
    RegisterRequest,
    StatusReply,
    Telemetry,
    TickReply,
    WireError,
)

__all__ = ["Client", "ConnectError", "Drone", "ServiceError", "ServiceUnavailableError", "connect"]

log = logging.getLogger("aatc.client")

#: Default wait for a query's answer.
QUERY_TIMEOUT_S = 10.0
#: Wait before sending again a query that reached no service at all.
NO_ROUTE_RETRY_S = 0.02
#: Registration plans a route: on a 40 km grid, in a cold process, that can take a while.
REGISTER_TIMEOUT_S = 120.0


class ConnectError(RuntimeError):
    """No router could be reached at the endpoints given."""


class ServiceError(RuntimeError):
    """The service refused a request; ``code`` is machine-readable (docs/protocol.md)."""

    def __init__(self, code: str, message: str, retry_s: float | None = None) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message
        #: The service's retry-after (s) for a request it may take later (``busy``).
        self.retry_s = retry_s


class ServiceUnavailableError(TimeoutError):
    """No service answered a query in time."""


def connect(endpoints: Sequence[str], config_file: str | None = None) -> Client:
    """Open a client on the routers at ``endpoints`` (list every router)."""
    return Client(endpoints, config_file)


class Client:
    def __init__(self, endpoints: Sequence[str], config_file: str | None = None) -> None:
        if not endpoints:
            raise ConnectError("give at least one router endpoint, e.g. tcp/127.0.0.1:7447")
        try:
            config = zenoh_config("client", connect=endpoints, config_file=config_file)
            self.session = zenoh.open(config)
        except ConfigError as exc:
            raise ConnectError(str(exc)) from None
        except Exception as exc:  # zenoh's ZError: nothing listening there
            raise ConnectError(
                f"cannot reach a router at {', '.join(endpoints)}: {zenoh_reason(exc)}"
            ) from None
        self.endpoints = list(endpoints)
        #: Commands dropped by this client, by reason (invalid, stale...).
        self.drops: Counter[str] = Counter()
        self._inbox: queue.SimpleQueue[tuple[str, bytes] | None] = queue.SimpleQueue()
        self._cond = threading.Condition()
        self._drones: dict[str, Drone] = {}
        self._closed = False
        self._thread = threading.Thread(target=self._dispatch, name="aatc-client", daemon=True)
        self._thread.start()

    # --- drones --------------------------------------------------------------------

    def drone(self, uid: str) -> Drone:
        """The handle of drone ``uid`` (created, and subscribed to its commands, once)."""
        d = self._drones.get(uid)
        if d is None:
            d = Drone(self, uid)
            self._drones[uid] = d
        return d

    # --- queries ---------------------------------------------------------------------

    def query(self, key: str, payload: bytes, timeout_s: float = QUERY_TIMEOUT_S) -> bytes:
        """One request/answer; raises ``ServiceError`` or ``ServiceUnavailableError``.

        A query that reaches nobody (no reply at all, at once: e.g. while this
        client moves to another router after its router died) is sent again,
        until ``timeout_s``: nobody served it, so nothing was done twice.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            replies = list(self.session.get(key, payload=payload, timeout=max(left, 0.001)))
            if replies or deadline - time.monotonic() < NO_ROUTE_RETRY_S:
                break
            time.sleep(NO_ROUTE_RETRY_S)
        for reply in replies:
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            raw = reply.err.payload.to_bytes()
            try:
                err = ErrorReply.decode(raw)
            except WireError:
                # Not the service's error message: Zenoh's own (e.g. "Timeout").
                text = raw[:200].decode("utf-8", "replace")
                raise ServiceUnavailableError(
                    f"no answer on {key} within {timeout_s:g} s ({text})"
                ) from None
            raise ServiceError(err.code, err.message, err.retry_s)
        raise ServiceUnavailableError(f"no AATC service answered on {key} within {timeout_s:g} s")

    def status(self, timeout_s: float = QUERY_TIMEOUT_S) -> StatusReply:
        return StatusReply.decode(self.query(keys.STATUS, b"", timeout_s))

    def load_environment(
        self,
        scenario: dict[str, Any],
        clock: str = "lockstep",
        constants: dict[str, Any] | None = None,
        timeout_s: float = REGISTER_TIMEOUT_S,
    ) -> EnvReply:
        """Operator call: give the service its environment (a scenario document)."""
        payload = EnvRequest(scenario, clock, constants).encode()
        return EnvReply.decode(self.query(keys.ENV, payload, timeout_s))

    def lockstep_ingest(
        self,
        session: int,
        t: float,
        expect: Sequence[tuple[str, int]],
        timeout_s: float = QUERY_TIMEOUT_S,
    ) -> IngestReply:
        """Lockstep clock: have the service take the telemetry listed in ``expect``."""
        payload = LockstepIngest(session, t, tuple(expect)).encode()
        return IngestReply.decode(self.query(keys.LOCKSTEP_INGEST, payload, timeout_s))

    def lockstep_tick(
        self, session: int, t: float, timeout_s: float = QUERY_TIMEOUT_S
    ) -> TickReply:
        """Lockstep clock: run tick ``t``; commands go out to the drones."""
        payload = LockstepTick(session, t).encode()
        return TickReply.decode(self.query(keys.LOCKSTEP_TICK, payload, timeout_s))

    # --- live geofences (operator) --------------------------------------------------------

    def add_zone(
        self,
        zone_id: str,
        polygon: Sequence[Sequence[float]] | np.ndarray,
        lower_m: float | None = None,
        upper_m: float | None = None,
        start_s: float | None = None,
        end_s: float | None = None,
        session: int | None = None,
        timeout_s: float = REGISTER_TIMEOUT_S,
    ) -> AirspaceReply:
        """Operator call: add (or, for a known id, change) a live no-fly zone.

        ``polygon``: its outer ring as (lng, lat) rows, first point repeated last;
        ``lower_m`` / ``upper_m``: its altitude band (None: ground / sky); ``start_s`` /
        ``end_s``: when it is in force on the service clock (None: at once / until
        removed); ``session``: refuse it unless that environment is still the one loaded.
        A bad zone is a ``ServiceError`` ``bad_zone`` naming it; nothing changes then.
        """
        req = AirspaceRequest(
            "add", zone_id, np.asarray(polygon, dtype=np.float64), lower_m, upper_m,
            start_s, end_s, session,
        )  # fmt: skip
        return AirspaceReply.decode(self.query(keys.AIRSPACE, req.encode(), timeout_s))

    def remove_zone(
        self, zone_id: str, session: int | None = None, timeout_s: float = REGISTER_TIMEOUT_S
    ) -> AirspaceReply:
        """Operator call: remove a live zone (``ServiceError`` ``unknown_zone`` if none)."""
        req = AirspaceRequest("remove", zone_id, session=session)
        return AirspaceReply.decode(self.query(keys.AIRSPACE, req.encode(), timeout_s))

    # --- lifetime --------------------------------------------------------------------

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for d in list(self._drones.values()):
            d.close()
        self._inbox.put(None)
        self._thread.join(5.0)
        try:
            self.session.close()
        except zenoh.ZError as exc:
            # Zenoh gives up flushing to a router that stopped reading (a cluster too
            # busy to keep up): the session is gone either way, and whatever the
            # caller was doing (a load test's results) must not be lost to it.
            log.warning("client: the Zenoh session closed uncleanly: %s", zenoh_reason(exc))

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    # --- the dispatcher -------------------------------------------------------------------

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # On a Zenoh thread: copy out and queue, nothing else.
        self._inbox.put((str(sample.key_expr), sample.payload.to_bytes()))

    def _dispatch(self) -> None:
        while True:
            item = self._inbox.get()
            if item is None:
                return
            key, payload = item
            try:
                cmd = Command.decode(payload)
            except WireError as exc:
                self.drops[exc.code] += 1
                log.warning("command dropped: %s", exc.message)
                continue
            drone = self._drones.get(cmd.uid)
            if drone is None or keys.uid_from_key(key) != cmd.uid:
                self.drops["uid_mismatch"] += 1
                log.warning("command for %r arrived on %s: dropped", cmd.uid, key)
                continue
            drone._deliver(cmd)


class Drone:
    """One drone's link: registration, telemetry out, commands in."""

    def __init__(self, client: Client, uid: str) -> None:
        keys.uid_chunk(uid)  # a clear error for an empty uid
        self.client = client
        self.uid = uid
        # Numbering starts at the current time in ms, so a restarted drone process
        # counts on upward and the service does not take it for a replay.
        self._seq = int(time.time() * 1000)
        self._latest: Command | None = None
        self._callbacks: list[Callable[[Command], None]] = []
        self._streams: list[queue.Queue[Command]] = []
        session = client.session
        #: The telemetry publisher and the cell its key carries (``keys.drone_telemetry``):
        #: declared again when the drone moves into another cell.
        self._pub: zenoh.Publisher | None = None
        self._pub_cell = ""
        # Subscribed before registering, so the first command cannot be missed.
        self._sub = session.declare_subscriber(keys.drone_command(uid), client._on_sample)

    def register(
        self,
        waypoints: Sequence[Sequence[float]] | np.ndarray,
        t: float = 0.0,
        max_speed_mps: float | None = None,
        max_accel_mps2: float | None = None,
        timeout_s: float = REGISTER_TIMEOUT_S,
        drone_class: str | None = None,
    ) -> RegisterReply:
        """Ask for service: start and goals as (lng, lat, alt) rows; returns the route.

        ``drone_class`` names the drone's class: the service flies it with that
        class's APF constants (its default set, saying so, for a class it lacks).

        Raises ``ServiceError`` when the service refuses the registration
        (e.g. ``refused``: already registered; ``invalid``: a bad waypoint).
        A goal with no route is *not* an error: ``status`` says why and the
        drone is told to HOLD.
        """
        req = RegisterRequest(
            self.uid,
            np.asarray(waypoints, dtype=np.float64),
            t,
            max_speed_mps,
            max_accel_mps2,
            drone_class,
        )
        payload = req.encode()
        return RegisterReply.decode(
            self.client.query(keys.drone_register(self.uid), payload, timeout_s)
        )

    def send_telemetry(
        self,
        pos: Sequence[float],
        vel: Sequence[float],
        t: float,
        status: str = "flying",
    ) -> int:
        """Publish one report (lng, lat, alt; east, north, up m/s); returns its seq."""
        self._seq += 1
        msg = Telemetry(
            self.uid,
            self._seq,
            float(t),
            (float(pos[0]), float(pos[1]), float(pos[2])),
            (float(vel[0]), float(vel[1]), float(vel[2])),
            status,
        )
        cell = str(geohash.encode([msg.pos[0]], [msg.pos[1]], keys.TELEMETRY_CELL_PRECISION)[0])
        if self._pub is None or cell != self._pub_cell:
            if self._pub is not None:
                self._pub.undeclare()
            self._pub = self.client.session.declare_publisher(
                keys.drone_telemetry(self.uid, cell),
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            self._pub_cell = cell
        self._pub.put(msg.encode())
        return self._seq

    # --- commands ------------------------------------------------------------------------

    @property
    def seq(self) -> int:
        """The seq of the last telemetry this handle sent."""
        return self._seq

    @property
    def latest(self) -> Command | None:
        """The newest command received, or None."""
        return self._latest

    def on_command(self, callback: Callable[[Command], None]) -> None:
        """Call ``callback(cmd)`` for every new command (on the client's thread)."""
        self._callbacks.append(callback)

    def commands(self, timeout_s: float | None = None) -> Iterator[Command]:
        """Iterate over new commands; stops after ``timeout_s`` without one (None: never)."""
        stream: queue.Queue[Command] = queue.Queue(maxsize=1024)
        with self.client._cond:
            self._streams.append(stream)
        try:
            while True:
                try:
                    yield stream.get(timeout=timeout_s)
                except queue.Empty:
                    return
        finally:
            with self.client._cond:
                self._streams.remove(stream)

    def wait_command(self, tick: float, timeout_s: float) -> Command | None:
        """The command for ``tick`` (or a later one) once it is here, or None after the timeout."""
        deadline = time.monotonic() + timeout_s
        with self.client._cond:
            while self._latest is None or self._latest.tick < tick:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.client._cond.wait(left)
            return self._latest

    def _deliver(self, cmd: Command) -> None:
        """On the client's dispatcher thread."""
        with self.client._cond:
            last = self._latest
            if last is not None and cmd.order() <= last.order():
                # From a stale active (lower term for the same tick), or a
                # duplicate/reordered command.
                self.client.drops["stale_command"] += 1
                return
            self._latest = cmd
            self.client._cond.notify_all()
            streams = list(self._streams)
        for s in streams:
            if s.full():  # a reader that stopped reading loses the oldest
                s.get_nowait()
            s.put_nowait(cmd)
        for cb in list(self._callbacks):
            try:
                cb(cmd)
            except Exception:
                log.exception("command callback of drone %r failed", self.uid)

    def close(self) -> None:
        self._sub.undeclare()
        if self._pub is not None:
            self._pub.undeclare()
