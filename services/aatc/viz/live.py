"""Live mode: the bench in real time, watched and steered from browsers.

``aatc live`` runs one scenario through the bench (``aatc.bench.sim``,
driven tick by tick with ``open_bench``) against the drone service, paced by
wall time, and serves the visualiser over HTTP and a WebSocket on the same
port (``/ws``).  Every browser that sends ``connect`` gets the environment
and, from then on, every tick's state and events; anyone may ``start`` the
run; anyone may take a flying drone with ``hijackInput`` and steer it, until
``unhijack`` or until their browser goes away.  A hijacked drone is a rogue
drone to the service: it flies the user's direction at the drone's full
speed (within the drone model), keeps reporting its telemetry, and ignores
the service's commands; the service has to keep everyone else clear of it.
Anyone may ``save`` the session as a scenario that ``aatc run`` replays
(``aatc.viz.session``; with an ``out_dir`` it is written there as
``session-<UTC time>.json``, and at the end of a run that had a hijack).

Three parts, so that each can be tested alone:

* ``LiveHub``: the rules (who holds which drone, rate limits, message
  checks), pure: a message in, the replies and broadcasts out.  No I/O.
* ``LiveRun``: the bench in a thread of its own, one tick per
  ``TICK_S / speed`` of wall time, applying the hub's steering between ticks.
* ``LiveServer``: the ``websockets`` adapter: HTTP routes of ``aatc viz``
  (``aatc.viz.server.route``), the WebSocket, fan-out to every client.

Messages are JSON objects with a ``type``; ``docs/visualiser.md`` has the
full reference.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from http import HTTPStatus
from pathlib import Path
from typing import Any

import numpy as np

from aatc.constants import MAX_SPEED_MPS, TICK_S
from aatc.wire.guard import TokenBucket

__all__ = [
    "HIJACK_RATE_BURST",
    "HIJACK_RATE_PER_S",
    "LiveHub",
    "LiveRun",
    "LiveServer",
    "Outgoing",
    "write_session",
]

log = logging.getLogger("aatc.viz.live")

#: hijackInput messages a client may send per second (a held arrow key
#: repeats at about 30/s; the bench only uses the latest one per tick), through
#: the frontends' own ``TokenBucket`` so that both limiters behave alike ...
HIJACK_RATE_PER_S = 30.0
#: ... and in one burst.
HIJACK_RATE_BURST = 40.0
#: A client hears "too many" at most this often, however hard it floods.
RATE_ERROR_EVERY_S = 1.0
#: Largest WebSocket message accepted (the protocol's messages are tiny).
MAX_MESSAGE_BYTES = 16 * 1024
#: A direction component's magnitude above this is refused as nonsense.
MAX_COMPONENT = 1e6
#: Messages a client may send.
CLIENT_TYPES = ("connect", "start", "hijackInput", "unhijack", "save")


def dumps(msg: dict[str, Any]) -> str:
    """JSON for a browser: ``NaN``/``inf`` (which ``JSON.parse`` refuses) become null."""
    try:
        return json.dumps(msg, allow_nan=False)
    except ValueError:
        return json.dumps(_finite(msg), allow_nan=False)


def _finite(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x


@dataclass
class Outgoing:
    """What the hub wants sent: ``reply`` to the sender, ``broadcast`` to every
    connected client."""

    reply: list[dict[str, Any]] = field(default_factory=list)
    broadcast: list[dict[str, Any]] = field(default_factory=list)


def _error(request: str | None, message: str, **extra: Any) -> dict[str, Any]:
    return {"type": "error", "request": request, "message": message, **extra}


@dataclass
class _Client:
    id: str
    bucket: TokenBucket
    connected: bool = False
    last_rate_error: float = -math.inf
    dropped: int = 0


class LiveHub:
    """The live-mode rules, without I/O (see the module docstring).

    ``uids`` are the scenario's drones; ``is_flying(uid)`` says whether one
    can be taken now; ``environment()`` is the ``environment`` message for a
    client that connects; ``steer(uid, vel_or_None, by)`` passes a decision
    on to the run (called from the hub's thread; ``LiveRun`` makes it safe).
    """

    def __init__(
        self,
        uids: list[str],
        is_flying: Callable[[str], bool],
        environment: Callable[[], dict[str, Any]],
        steer: Callable[[str, np.ndarray | None, str], None],
        start: Callable[[], bool],
        clock: Callable[[], float] = time.monotonic,
        rate_per_s: float = HIJACK_RATE_PER_S,
        burst: float = HIJACK_RATE_BURST,
        save: Callable[[], dict[str, Any]] | None = None,
    ) -> None:
        self.uids = set(uids)
        #: ``save()`` -> the ``saved`` message (the session as a scenario);
        #: may raise ``ValueError`` or ``OSError`` with a message for the user.
        self._save = save
        self.is_flying = is_flying
        self.environment = environment
        self.steer = steer
        self._start = start
        self.clock = clock
        self.rate_per_s, self.burst = rate_per_s, burst
        self.clients: dict[str, _Client] = {}
        #: uid -> client id of whoever holds it.
        self.holders: dict[str, str] = {}
        self.started = False
        self._next_id = 1

    # --- clients ---------------------------------------------------------------

    def join(self) -> str:
        cid = f"user-{self._next_id}"
        self._next_id += 1
        self.clients[cid] = _Client(cid, TokenBucket(self.rate_per_s, self.burst, self.clock()))
        return cid

    def leave(self, cid: str) -> Outgoing:
        """A closed connection: its drones go back to the service."""
        out = Outgoing()
        self.clients.pop(cid, None)
        for uid in [u for u, c in self.holders.items() if c == cid]:
            out.broadcast.append(self._release(uid))
        return out

    def connected(self) -> list[str]:
        return [c.id for c in self.clients.values() if c.connected]

    # --- messages ----------------------------------------------------------------

    def handle(self, cid: str, raw: str | bytes) -> Outgoing:
        """One message from client ``cid``: never raises for bad input."""
        client = self.clients.get(cid)
        if client is None:
            return Outgoing()
        try:
            msg = json.loads(raw)
        except (ValueError, UnicodeDecodeError) as exc:
            return Outgoing([_error(None, f"malformed JSON: {exc}")])
        except RecursionError:  # deeply nested arrays: within the size limit, still no message
            return Outgoing([_error(None, "malformed JSON: nested too deeply")])
        if not isinstance(msg, dict):
            return Outgoing([_error(None, 'a message must be a JSON object with a "type"')])
        kind = msg.get("type")
        if kind not in CLIENT_TYPES:
            return Outgoing(
                [
                    _error(
                        kind if isinstance(kind, str) else None,
                        f"unknown message type {kind!r}: expected one of {', '.join(CLIENT_TYPES)}",
                    )
                ]
            )
        if kind == "connect":
            client.connected = True
            env = self.environment()
            env["client"] = cid
            env["hijacked"] = dict(self.holders)
            env["started"] = self.started
            return Outgoing([env])
        if not client.connected:
            return Outgoing([_error(kind, 'send {"type": "connect"} first')])
        if kind == "start":
            return self._on_start(cid)
        if kind == "hijackInput":
            return self._on_hijack(client, msg)
        if kind == "save":
            return self._on_save()
        return self._on_unhijack(cid, msg)

    def _on_save(self) -> Outgoing:
        if self._save is None:
            return Outgoing([_error("save", "this server cannot save sessions")])
        try:
            return Outgoing([self._save()])
        except (ValueError, OSError) as exc:
            return Outgoing([_error("save", f"cannot save the session: {exc}")])

    def _on_start(self, cid: str) -> Outgoing:
        if self.started:
            return Outgoing([_error("start", "the simulation is already running")])
        if not self._start():
            return Outgoing([_error("start", "the simulation has finished; restart aatc live")])
        self.started = True
        return Outgoing(broadcast=[{"type": "started", "by": cid}])

    def _uid(self, kind: str, msg: dict[str, Any]) -> tuple[str | None, dict[str, Any] | None]:
        uid = msg.get("uid")
        if not isinstance(uid, str):
            return None, _error(kind, '"uid" must be a drone\'s uid (a string)')
        if uid not in self.uids:
            return None, _error(kind, f"no drone {uid!r} in this simulation", uid=uid)
        return uid, None

    def _on_hijack(self, client: _Client, msg: dict[str, Any]) -> Outgoing:
        now = self.clock()
        if not client.bucket.take(now):
            # Flood: drop the message; say so at most once a second.
            client.dropped += 1
            if now - client.last_rate_error < RATE_ERROR_EVERY_S:
                return Outgoing()
            client.last_rate_error = now
            return Outgoing(
                [
                    _error(
                        "hijackInput",
                        f"too many hijackInput messages: at most {self.rate_per_s:g} a second; "
                        f"{client.dropped} dropped so far",
                        dropped=client.dropped,
                    )
                ]
            )
        uid, err = self._uid("hijackInput", msg)
        if err is not None:
            return Outgoing([err])
        comps = []
        for key in ("dx", "dy", "dz"):
            v = msg.get(key, 0.0 if key == "dz" else None)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                return Outgoing(
                    [_error("hijackInput", f'"{key}" must be a finite number', uid=uid)]
                )
            if abs(v) > MAX_COMPONENT:
                return Outgoing([_error("hijackInput", f'"{key}" is out of range', uid=uid)])
            comps.append(float(v))
        holder = self.holders.get(uid)
        if holder is not None and holder != client.id:
            return Outgoing(
                [
                    _error(
                        "hijackInput", f"{uid} is already hijacked by {holder}", uid=uid, by=holder
                    )
                ]
            )
        if not self.started:
            return Outgoing([_error("hijackInput", "the simulation has not started", uid=uid)])
        if not self.is_flying(uid):
            return Outgoing([_error("hijackInput", f"{uid} is not flying", uid=uid)])
        d = np.array(comps)
        norm = float(np.linalg.norm(d))
        # The user's direction at the drone's full speed; no key held: hover.
        vel = d / norm * MAX_SPEED_MPS if norm > 0 else np.zeros(3)
        self.steer(uid, vel, client.id)
        out = Outgoing()
        if holder is None:
            self.holders[uid] = client.id
            out.broadcast.append({"type": "hijacked", "uid": uid, "by": client.id})
        return out

    def _on_unhijack(self, cid: str, msg: dict[str, Any]) -> Outgoing:
        uid, err = self._uid("unhijack", msg)
        if err is not None:
            return Outgoing([err])
        holder = self.holders.get(uid)
        if holder != cid:
            who = f"held by {holder}" if holder else "not hijacked"
            return Outgoing([_error("unhijack", f"{uid} is {who}, not yours", uid=uid)])
        return Outgoing(broadcast=[self._release(uid)])

    def _release(self, uid: str) -> dict[str, Any]:
        self.holders.pop(uid, None)
        self.steer(uid, None, "")
        return {"type": "hijacked", "uid": uid, "by": None}

    def grounded(self, uids: list[str]) -> Outgoing:
        """Drones the bench released (dead, landed, stuck): nobody holds them now."""
        out = Outgoing()
        for uid in uids:
            if uid in self.holders:
                self.holders.pop(uid)
                out.broadcast.append({"type": "hijacked", "uid": uid, "by": None})
        return out


class LiveRun:
    """The bench in a thread, one tick per ``TICK_S / speed`` seconds of wall time.

    ``bench`` is from ``open_bench`` (over any ``ServiceLink``);
    ``on_tick(messages)`` is called from the run's thread after every tick
    with the ``state`` and ``events`` messages; ``on_end(run)`` once with the
    ``ScenarioRun``.  Steering (``steer``) may come from any thread: it is
    queued and applied between ticks, the latest per drone winning.
    """

    def __init__(
        self,
        bench: Any,
        speed: float = 1.0,
        on_tick: Callable[[list[dict[str, Any]]], None] = lambda m: None,
        on_end: Callable[[Any], None] = lambda r: None,
    ) -> None:
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError(f"speed must be a positive number, got {speed}")
        self.bench = bench
        self.speed = speed
        self.on_tick, self.on_end = on_tick, on_end
        self._lock = threading.Lock()
        self._pending: dict[str, tuple[np.ndarray | None, str]] = {}
        #: uid -> every tick it flew under someone's control (``SteerSample``),
        #: for saving the session as a scenario (``aatc.viz.session``).
        self.steered: dict[str, list[Any]] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.result: Any = None
        self.error: str | None = None
        self.tick_wall_s: list[float] = []
        bench.start()
        self._events_sent = 0
        self._routes_sent: list[Any] = [None] * len(bench.uids)

    @property
    def started(self) -> bool:
        return self._thread is not None

    @property
    def finished(self) -> bool:
        return self.result is not None or self.error is not None

    def start(self) -> bool:
        """Start the clock (once); False if the run already ended."""
        if self.finished:
            return False
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="aatc-live-bench", daemon=True)
            self._thread.start()
        return True

    def steer(self, uid: str, vel: np.ndarray | None, by: str) -> None:
        with self._lock:
            self._pending[uid] = (vel, by)

    def is_flying(self, uid: str) -> bool:
        return bool(self.bench.is_flying(uid))

    def stop(self, timeout_s: float = 10.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def environment(self) -> dict[str, Any]:
        """The ``environment`` message: the log entry before its frames, plus
        every frame and event so far (a late browser catches up)."""
        b = self.bench
        from aatc.bench.sim import COMMAND_KIND_NAMES, STATE_NAMES
        from aatc.scenario.io import scenario_to_json

        # Copies of lists the bench thread only appends to or rebinds items of:
        # safe to take between its steps (no lock, so a slow tick never
        # holds up the event loop).
        frames = list(b.frames)
        events = list(b.events)
        routes = [list(r) for r in b.routes]
        return {
            "type": "environment",
            "name": b.s.name,
            "scenario": scenario_to_json(b.s),
            "state_names": list(STATE_NAMES),
            "command_kinds": list(COMMAND_KIND_NAMES),
            "drones": [
                {"uid": u, "route": routes[i], "route_status": b.route_status[i]}
                for i, u in enumerate(b.uids)
            ],
            "manned": list(b.local.manned.uids),
            "frames": frames,
            "events": events,
            "tick_s": TICK_S,
            "speed": self.speed,
            "time_limit_s": b.s.time_limit_s,
            "finished": self.finished,
        }

    def _apply_steering(self) -> None:
        with self._lock:
            pending, self._pending = self._pending, {}
        for uid, (vel, by) in pending.items():
            if vel is None or self.bench.is_flying(uid):
                self.bench.set_external(uid, vel, by=by or None)
        self._record_steering()

    def _record_steering(self) -> None:
        """Before a step: each steered drone's sample for the coming tick."""
        from aatc.scenario.model import Waypoint
        from aatc.viz.session import SteerSample

        b = self.bench
        rows = [i for i in np.nonzero(b.external)[0] if b.is_flying(b.uids[i])]
        if not rows:
            return
        t = round(b.t + TICK_S, 9)
        aim = b.pos[rows] + b.external_vel[rows] * TICK_S
        lla = b.frame.to_lnglatalt(aim)
        with self._lock:
            for k, i in enumerate(rows):
                w = Waypoint(float(lla[k, 0]), float(lla[k, 1]), float(lla[k, 2]))
                self.steered.setdefault(b.uids[i], []).append(
                    SteerSample(t, w, b.external_by[i] or "")
                )

    def session(self) -> dict[str, Any]:
        """The session so far as a scenario document (``aatc.viz.session``)."""
        from aatc.viz.session import session_scenario

        with self._lock:
            samples = {u: list(s) for u, s in self.steered.items()}
        return session_scenario(self.bench.s, samples)

    def _tick_messages(self) -> list[dict[str, Any]]:
        b = self.bench
        frame = b.last_frame
        holders = {b.uids[i]: b.external_by[i] for i in np.nonzero(b.external)[0]}
        routes = {}
        for i, r in enumerate(b.routes):
            if r and r is not self._routes_sent[i]:
                routes[b.uids[i]] = r
                self._routes_sent[i] = r
        new = b.events[self._events_sent :]
        self._events_sent = len(b.events)
        for ev in new:
            if ev.get("type") == "replan" and "route" in ev:
                routes[ev["uid"]] = ev["route"]
        msgs: list[dict[str, Any]] = [{"type": "state", **frame, "hijacked": holders}]
        if routes:
            msgs[0]["routes"] = routes
        if new:
            msgs.append({"type": "event", "events": new})
        return msgs

    def _loop(self) -> None:
        period = TICK_S / self.speed
        due = time.monotonic() + period
        try:
            while not self._stop.is_set():
                wait = due - time.monotonic()
                if wait > 0 and self._stop.wait(wait):
                    break
                # A slow tick (the service, the machine) delays the next one
                # rather than making the run race to catch up.
                due = max(due + period, time.monotonic())
                t0 = time.perf_counter()
                self._apply_steering()
                more = self.bench.step()
                self.tick_wall_s.append(time.perf_counter() - t0)
                self.on_tick(self._tick_messages())
                if not more:
                    break
            self.result = self.bench.finish()
            self.on_tick(self._tick_messages())
        except Exception as exc:  # the service went away mid-run, say
            self.error = f"the run stopped: {exc}"
        self.on_end(self.result)


def write_session(out_dir: Path, doc: dict[str, Any], now: float | None = None) -> Path:
    """Write a session's scenario document as ``out_dir/session-<UTC time>.json``
    (``-2``, ``-3``... if that name is taken), checked by the loader first."""
    from aatc.scenario.io import parse_scenario

    parse_scenario(doc, "<session>")
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(time.time() if now is None else now))
    path = out_dir / f"session-{stamp}.json"
    n = 2
    while path.exists():
        path = out_dir / f"session-{stamp}-{n}.json"
        n += 1
    text = json.dumps(doc, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
    path.write_text(text, encoding="utf-8")
    return path


class LiveServer:
    """HTTP + WebSocket on one port for a ``LiveRun`` (see the module docstring)."""

    def __init__(
        self,
        run: LiveRun,
        host: str = "127.0.0.1",
        port: int = 8000,
        js_root: Path | None = None,
        out_dir: Path | None = None,
        rate_per_s: float = HIJACK_RATE_PER_S,
        burst: float = HIJACK_RATE_BURST,
    ) -> None:
        from aatc.viz.server import Site

        self.run = run
        self.host, self.port = host, port
        self.out_dir = out_dir
        self.site = Site([out_dir] if out_dir else [], js_root, live=self._status)
        self.hub = LiveHub(
            list(run.bench.uids),
            run.is_flying,
            run.environment,
            run.steer,
            run.start,
            rate_per_s=rate_per_s,
            burst=burst,
            save=self.save,
        )
        self.run.on_tick = self._from_run
        self.run.on_end = self._ended
        self._sockets: dict[str, Any] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: Any = None
        self._ready = threading.Event()
        self._done: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self.log_path: Path | None = None
        self.startup_error: BaseException | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def _status(self) -> dict[str, Any]:
        return {
            "ws": "/ws",
            "name": self.run.bench.s.name,
            "started": self.hub.started,
            "finished": self.run.finished,
            "speed": self.run.speed,
        }

    def save(self) -> dict[str, Any]:
        """The ``saved`` message: the session as a scenario, also written to
        ``out_dir/session-<UTC time>.json`` when the server has an ``out_dir``."""
        from aatc.scenario.io import ScenarioError

        try:
            doc = self.run.session()
        except ScenarioError as exc:  # a bug, not the user's: say what the loader said
            raise ValueError(str(exc)) from exc
        msg: dict[str, Any] = {"type": "saved", "scenario": doc, "path": None}
        if self.out_dir is not None:
            msg["path"] = str(write_session(self.out_dir, doc))
        return msg

    # --- from the bench's thread -------------------------------------------------

    def _from_run(self, messages: list[dict[str, Any]]) -> None:
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._after_tick, messages)

    def _after_tick(self, messages: list[dict[str, Any]]) -> None:
        gone = [u for u in self.hub.holders if not self.run.is_flying(u)]
        out = self.hub.grounded(gone)
        self._broadcast(messages + out.broadcast)

    def _ended(self, result: Any) -> None:
        msg: dict[str, Any] = {"type": "finished"}
        if result is not None:
            msg["report"] = result.report
            if self.out_dir is not None:
                from aatc.viz.report import write_outputs

                _, self.log_path = write_outputs(self.out_dir, [result.report], [result.log])
                msg["log"] = str(self.log_path)
                if self.run.steered:
                    try:
                        msg["session"] = str(write_session(self.out_dir, self.run.session()))
                    except Exception as exc:  # the log is written; say why the session is not
                        log.exception("live: cannot save the session")
                        msg["session_error"] = str(exc)
        if self.run.error:
            msg["error"] = self.run.error
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._broadcast, [msg])

    # --- the event loop ------------------------------------------------------------

    def _broadcast(self, messages: list[dict[str, Any]]) -> None:
        from websockets.asyncio.server import broadcast

        targets = [self._sockets[c] for c in self.hub.connected() if c in self._sockets]
        for m in messages:
            broadcast(targets, dumps(m))

    def _http(self, connection: Any, request: Any) -> Any:
        """Every path but ``/ws`` is the app's HTTP route."""
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        from aatc.viz.server import Reply, route

        if request.path.split("?")[0] == "/ws":
            return None
        reply = route(self.site, request.path)
        body = reply.body
        if reply.file is not None:
            try:
                body = reply.file.read_bytes()
            except OSError as exc:
                body = f"cannot read {reply.file.name}: {exc.strerror}".encode()
                reply = Reply(HTTPStatus.NOT_FOUND, body=body, cache=False)
        headers = Headers(
            [
                ("Content-Type", reply.content_type),
                ("Content-Length", str(len(body))),
                ("Cache-Control", "max-age=300" if reply.cache else "no-store"),
            ]
        )
        return Response(int(reply.status), reply.status.phrase, headers, body)

    async def _client(self, ws: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        cid = self.hub.join()
        self._sockets[cid] = ws
        try:
            async for raw in ws:
                try:
                    out = self.hub.handle(cid, raw)
                except Exception as exc:  # one message must not cost the user the connection
                    log.exception("live: internal error on a message from %s", cid)
                    out = Outgoing([_error(None, f"internal error: {exc}")])
                for m in out.reply:
                    await ws.send(dumps(m))
                self._broadcast(out.broadcast)
        except ConnectionClosed:
            pass
        finally:
            self._sockets.pop(cid, None)
            self._broadcast(self.hub.leave(cid).broadcast)

    async def _main(self) -> None:
        from websockets.asyncio.server import serve

        self._loop = asyncio.get_running_loop()
        self._done = asyncio.Event()
        async with serve(
            self._client,
            self.host,
            self.port,
            process_request=self._http,
            max_size=MAX_MESSAGE_BYTES,
            # A browser tab in the background still answers pings.
            ping_interval=20,
        ) as server:
            self._server = server
            sock = next(iter(server.sockets))
            self.port = int(sock.getsockname()[1])
            self._ready.set()
            await self._done.wait()

    def serve_forever(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:
            self.startup_error = exc
            self._ready.set()
            raise
        finally:
            self.run.stop()

    def start(self) -> None:
        """In a background thread (tests); returns once the port is open."""

        def body() -> None:
            with contextlib.suppress(BaseException):
                self.serve_forever()

        self._thread = threading.Thread(target=body, name="aatc-live-ws", daemon=True)
        self._thread.start()
        self._ready.wait(20)
        if self.startup_error is not None:
            raise self.startup_error

    def autostart(self) -> None:
        """Start the run without waiting for a browser's ``start``."""
        self.hub.started = self.run.start()

    def wait(self, poll_s: float = 0.5) -> None:
        """Until the server stops (Ctrl-C in the caller's thread interrupts it)."""
        while self._thread is not None and self._thread.is_alive():
            self._thread.join(poll_s)

    def close(self) -> None:
        self.run.stop()
        if self._loop is not None and self._done is not None:
            self._loop.call_soon_threadsafe(self._done.set)
        if self._thread is not None:
            self._thread.join(10)
