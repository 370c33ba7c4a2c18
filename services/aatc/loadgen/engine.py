"""The load generator's real-time loop (the thin edge around the pure parts).

One thread does the work, every ``step_s`` (20 ms): take the commands that
arrived (``aatc.client.fleet.Fleet.drain``), advance the drones' physics to
now, send the reports that fall due (drone ``i`` reports at phase
``phase[i]`` of every second: a van der Corput sequence, evenly spread for
any number of drones, so a ramp that adds drones keeps them spread), and
every ``sep_check_s`` check separation.  Beside it: a *registrar* thread
registers drones (new ones of a ramp step; landed ones on their next
mission) without stopping the loop, and a *poller* thread reads the
service's status and ``/proc`` once a second.
"""

from __future__ import annotations

import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from scipy.spatial import cKDTree

from aatc.client.core import Client, ServiceError
from aatc.client.fleet import Fleet
from aatc.config import free_port
from aatc.constants import TICK_S
from aatc.geo import LocalFrame
from aatc.loadgen.cpu import service_cpu_us_per_drone_s
from aatc.loadgen.flood import Flooder
from aatc.loadgen.geofence import ZoneProbe
from aatc.loadgen.ledger import Ledger, percentiles_ms
from aatc.loadgen.missions import MissionError, MissionSource
from aatc.loadgen.procstat import ProcWatch, read_rss_kb
from aatc.loadgen.registrar import Registrar, outcome, tally
from aatc.loadgen.sim import DroneSim, SeparationMonitor
from aatc.nodes.service import RT_BATCH_S
from aatc.service.types import CommandKind

__all__ = ["LoadConfig", "LoadError", "ramp_sustained", "run_load"]

#: A registered drone takes off only when no airborne drone is this close (m).
TAKEOFF_CLEAR_M = 30.0
#: How long the dev node may take to say it is ready.
DEVNODE_READY_S = 60.0


class LoadError(RuntimeError):
    """The load test could not run (no service, a refused environment...)."""


@dataclass
class LoadConfig:
    drones: int = 1000
    duration_s: float = 60.0
    seed: int = 1
    #: Ramp: start at ``drones``, add ``ramp_step`` every ``ramp_step_s`` up to ``ramp_max``,
    #: until fewer than ``ramp_within_1s`` of a step's reports get a command within 1 s.
    ramp: bool = False
    ramp_step: int = 2000
    ramp_step_s: float = 30.0
    ramp_max: int = 40_000
    ramp_within_1s: float = 0.999
    #: Routers of a running service (None: start a dev node in a separate process).
    connect: list[str] | None = None
    config_file: str | None = None
    #: Load the missions' environment into the service (replaces its drones).
    load_env: bool = True
    #: The dev node's real-time batch period (ignored with ``connect``).
    rt_batch_s: float = RT_BATCH_S
    #: More processes to watch in /proc, by name (e.g. the routers of a cluster).
    watch: dict[str, int] = field(default_factory=dict)
    step_s: float = 0.02
    sep_check_s: float = 0.25
    register_in_flight: int = 16
    #: Seconds at the start of a ramp step left out of its verdict (registration).
    settle_s: float = 8.0
    progress: Callable[[str], None] | None = None
    #: Flood: one more drone, registered, publishing its own telemetry at this rate
    #: (0: none), to show that the service's rate limit keeps it from slowing the others.
    flood_hz: float = 0.0
    #: The flooding drone's uid (default: ``<tag>flood``).
    flood_uid: str | None = None
    #: Add a live zone (a square of ``zone_side_m`` round the middle of the missions' starts)
    #: this many seconds into the flight, and judge how the drones are steered round it
    #: (``aatc.loadgen.geofence``); None: no zone.
    zone_at_s: float | None = None
    zone_side_m: float = 2000.0


def _van_der_corput(n: int, start: int = 0) -> np.ndarray:
    """Phases in [0, 1) for drones ``start .. start + n - 1``: evenly spread for any prefix."""
    i = np.arange(start, start + n, dtype=np.int64) + 1
    out = np.zeros(n)
    denom = 1.0
    while (i > 0).any():
        denom *= 2.0
        out += (i & 1) / denom
        i >>= 1
    return out


class _DevNodeProcess:
    """``python -m aatc.loadgen.devserve`` on a free loopback port, until ``stop``."""

    def __init__(self, rt_batch_s: float, config_file: str | None) -> None:
        last = ""
        for _ in range(3):
            self.endpoint = f"tcp/127.0.0.1:{free_port()}"
            cmd = [sys.executable, "-m", "aatc.loadgen.devserve", "--listen", self.endpoint]
            cmd += ["--rt-batch-s", str(rt_batch_s)]
            if config_file:
                cmd += ["--config", config_file]
            self.proc = subprocess.Popen(
                cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
            )
            assert self.proc.stdout is not None
            # Its output, line by line (log lines may come before the ready line); the
            # reader keeps the pipe from filling up for as long as the node runs.
            self._lines: queue.Queue[str | None] = queue.Queue()
            threading.Thread(target=self._drain, daemon=True).start()
            seen = []
            deadline = time.monotonic() + DEVNODE_READY_S
            while time.monotonic() < deadline:
                try:
                    line = self._lines.get(timeout=max(deadline - time.monotonic(), 0.0))
                except queue.Empty:
                    break
                if line is None:  # it exited
                    break
                seen.append(line)
                if "ready" in line:
                    self._lines = None  # type: ignore[assignment]
                    return
            last = "".join(seen)
            self.stop()
        raise LoadError(f"the dev node did not start:\n{last}")

    def _drain(self) -> None:
        assert self.proc.stdout is not None
        lines = self._lines
        for line in self.proc.stdout:
            if self._lines is not None:
                lines.put(line)
        if self._lines is not None:
            lines.put(None)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


class _Poller(threading.Thread):
    """Service status and /proc, once a second, into ``samples`` (by wall second)."""

    def __init__(self, client: Client, watch: ProcWatch, t0: float) -> None:
        super().__init__(name="loadgen-poller", daemon=True)
        self.client, self.watch, self.t0 = client, watch, t0
        self.samples: dict[int, dict[str, Any]] = {}
        self.stop = threading.Event()
        self._last_served: dict[str, int] | None = None

    def poll(self) -> dict[str, Any]:
        rec: dict[str, Any] = {}
        try:
            st = self.client.status(timeout_s=2.0)
            served = dict(st.served)
            rec["service_drones"] = dict(st.drones)
            rec["service_drops"] = dict(st.drops)
            prev = self._last_served
            self._last_served = served
            if prev is not None:
                d = {k: served.get(k, 0) - prev.get(k, 0) for k in served}
                batches = max(d.get("rt_batches", 0), 0)
                rec["svc_batches"] = batches
                rec["svc_compute_ms_per_s"] = d.get("batch_us", 0) / 1000.0
                rec["svc_area_ms_per_s"] = d.get("area_us", 0) / 1000.0
                rec["svc_cpu_ms_per_s"] = d.get("batch_cpu_us", 0) / 1000.0
                rec["svc_batch_mean_ms"] = (
                    d.get("batch_us", 0) / 1000.0 / batches if batches else None
                )
                rec["svc_commands"] = d.get("commands", 0)
                rec["svc_telemetry"] = d.get("telemetry", 0)
            rec["svc_batch_max_ms"] = served.get("batch_max_us", 0) / 1000.0
            # Load shedding (a dev node): its measured load, and the drones it holds.
            if "load_pct" in served:
                rec["svc_load_pct"] = served["load_pct"]
                rec["svc_held"] = served.get("held", 0)
                rec["svc_delay_ms"] = served.get("delay_ms")
        except (ServiceError, TimeoutError) as exc:
            rec["status_error"] = str(exc)
        rec["procs"] = {
            s.name: {"cpu_pct": s.cpu_pct, "rss_mb": round(s.rss_mb, 1)}
            for s in self.watch.sample()
        }
        return rec

    def run(self) -> None:
        nxt = time.monotonic()
        while not self.stop.is_set():
            rec = self.poll()
            self.samples[int(time.monotonic() - self.t0)] = rec
            nxt += 1.0
            self.stop.wait(max(0.0, nxt - time.monotonic()))


def run_load(cfg: LoadConfig, source: MissionSource) -> dict[str, Any]:
    """Run the load test; returns the result document (see ``aatc.loadgen.report``)."""
    say = cfg.progress or (lambda _line: None)
    node: _DevNodeProcess | None = None
    procs = {"loadgen": _self_pid()}
    if cfg.connect:
        endpoints = list(cfg.connect)
        where = f"service at {', '.join(endpoints)}"
    else:
        node = _DevNodeProcess(cfg.rt_batch_s, cfg.config_file)
        endpoints = [node.endpoint]
        procs["devnode"] = node.proc.pid
        where = f"dev node (pid {node.proc.pid}, batch {cfg.rt_batch_s:g} s) at {node.endpoint}"
    procs.update(cfg.watch)
    try:
        client = Client(endpoints, cfg.config_file)
    except Exception:
        if node is not None:
            node.stop()
        raise
    try:
        return _run(cfg, source, client, procs, where, say, endpoints)
    finally:
        client.close()
        if node is not None:
            node.stop()


#: The id of the load test's live zone.
ZONE_ID = "loadtest-zone"


def _send_zone(
    client: Client,
    probe: ZoneProbe,
    ring: np.ndarray | None,
    now: float,
    t0: float,
    pos_m: np.ndarray,
    airborne: np.ndarray,
    wp_m: np.ndarray,
) -> None:
    """Arm ``probe`` and add the zone as the operator, on a thread of its own: the service
    answers once every area took it, and the loop must keep flying meanwhile."""
    probe.arm(now, pos_m, airborne, wp_m)

    def add() -> None:
        try:
            client.add_zone(ZONE_ID, np.asarray(ring))
            probe.reply_s = time.monotonic() - t0
        except Exception as exc:  # said in the result: the run goes on
            probe.reply_error = f"{type(exc).__name__}: {exc}"

    threading.Thread(target=add, name="aatc-loadgen-zone", daemon=True).start()


def _self_pid() -> int:
    import os

    return os.getpid()


def _run(
    cfg: LoadConfig,
    source: MissionSource,
    client: Client,
    procs: dict[str, int],
    where: str,
    say: Callable[[str], None],
    endpoints: list[str] | None = None,
) -> dict[str, Any]:
    say(f"service: {where}")
    if cfg.load_env:
        try:
            client.load_environment(source.environment(), clock="realtime")
        except ServiceError as exc:
            raise LoadError(f"the service refused the environment: {exc.message}") from None
    st = client.status()
    if st.clock != "realtime":
        raise LoadError(f"the service runs the {st.clock} clock; the load test needs realtime")
    svc_pid = procs.get("devnode")
    base_rss_kb = read_rss_kb(svc_pid)[0] if svc_pid else None

    n_max = cfg.ramp_max if cfg.ramp else cfg.drones
    say(f"missions: {source.description}; generating {n_max}")
    flood_mission = None
    if cfg.flood_hz > 0:
        try:  # a mission of its own, where there is one more
            *missions, flood_mission = source.missions(n_max + 1)
        except MissionError:
            missions = source.missions(n_max)
            flood_mission = missions[-1]
    else:
        missions = source.missions(n_max)
    tag = f"lt{int(time.time()) % 1_000_000:06d}-"
    uids = [f"{tag}{i}" for i in range(n_max)]
    frame = LocalFrame.around(float(missions[0][0, 0]), float(missions[0][0, 1]))
    starts = np.array([m[0] for m in missions])
    start_m = frame.to_local(starts[:, 0], starts[:, 1], starts[:, 2])

    probe: ZoneProbe | None = None
    zone_ring: np.ndarray | None = None
    if cfg.zone_at_s is not None:
        if cfg.ramp:
            raise LoadError("a zone (zone_at_s) and a ramp do not go together: one at a time")
        mid = 0.5 * (start_m[:, :2].min(axis=0) + start_m[:, :2].max(axis=0))
        h = 0.5 * cfg.zone_side_m
        sq = mid + np.array([(-h, -h), (h, -h), (h, h), (-h, h), (-h, -h)])
        probe = ZoneProbe(shapely.Polygon(sq))
        zone_ring = frame.to_lnglatalt(sq)[:, :2]

    n0 = cfg.drones
    fleet = Fleet(client, tag, uids[:n0])
    sim = DroneSim(start_m[:n0])
    ledger = Ledger(n0, service_offset_s=_service_offset(client))
    phase = _van_der_corput(n0)
    registered = np.zeros(n0, bool)

    t_reg = time.monotonic()
    replies = fleet.register(np.arange(n0), missions[:n0], cfg.register_in_flight)
    failures: dict[str, int] = {}
    ok0 = np.zeros(n0, bool)
    for j, reply in enumerate(replies):
        ok0[j], why = outcome(reply)
        tally(failures, why)
    reg_s = time.monotonic() - t_reg
    registered[:] = ok0
    say(
        f"registered {int(ok0.sum())}/{n0} drones in {reg_s:.1f} s "
        f"({n0 / max(reg_s, 1e-9):.0f}/s)"
        + (f"; refused or no route: {failures}" if failures else "")
    )
    if not ok0.any():
        raise LoadError(f"no drone could register: {failures}")
    reg_rss_kb = read_rss_kb(svc_pid)[0] if svc_pid else None

    flooder = None
    if flood_mission is not None:
        flooder = Flooder(
            list(endpoints or []), cfg.config_file, cfg.flood_uid or f"{tag}flood",
            flood_mission, cfg.flood_hz,
        )  # fmt: skip
        flooder.start()
        if flooder.pid:
            procs["flooder"] = flooder.pid
        say(f"flood: {flooder.result['uid']} floods its telemetry at {cfg.flood_hz:g}/s")

    # In a process of its own: the generator's loop would starve its threads (registrar.py).
    registrar = Registrar(
        list(endpoints or []), cfg.config_file, uids, cfg.register_in_flight, failures
    )
    registrar.start()
    if registrar.pid:
        procs["registrar"] = registrar.pid
    sim.airborne[:] = registered
    monitor = SeparationMonitor()
    t0 = time.monotonic()
    poller = _Poller(client, ProcWatch(procs), t0)
    poller.start()

    recv_count: dict[int, int] = {}
    los_by_sec: dict[int, int] = {}
    lag_by_sec: dict[int, float] = {}
    n_by_sec: dict[int, int] = {}
    renewing: set[int] = set()
    waiting: list[int] = []
    landed_total = 0
    renewed_total = 0
    steps: list[dict[str, Any]] = []
    ramp_verdict: dict[str, Any] | None = None
    step_start = 0.0
    #: Registrations refused as busy (a service at capacity) before this ramp step.
    busy_at_step = 0
    #: When every drone of the current ramp step was registered (None: not yet).
    step_ready: float | None = 0.0
    #: The current ramp step's drones whose registration has not come back yet.
    awaiting = np.zeros(n0, bool)
    end_s = cfg.ramp_max * 1e9 if cfg.ramp else cfg.duration_s
    last_now = 0.0
    last_sep = 0.0
    sec_shown = 0
    t_latest_send = t0

    #: The waypoint each drone's last command steered to (local metres; NaN: none yet).
    wp_m = np.full((len(start_m), 3), np.nan)

    def drain(now: float) -> None:
        nonlocal landed_total
        arr = fleet.drain()
        if not len(arr):
            return
        ledger.received(arr.index, arr.recv_s, arr.tick_s)
        if probe is not None and arr.next_wp is not None:
            got = np.isfinite(arr.next_wp).all(axis=1)
            wps = np.full((len(arr), 3), np.nan)
            if got.any():
                g = arr.next_wp[got]
                wps[got] = frame.to_local(g[:, 0], g[:, 1], g[:, 2])
                wp_m[arr.index[got]] = wps[got]
            hold = arr.kind == int(CommandKind.HOLD)
            probe.commands(now, arr.index, wps, sim.pos_m[arr.index], hold)
        land = sim.take_commands(arr.index, arr.kind, arr.vel_enu_mps, now)
        sec = int(now)
        recv_count[sec] = recv_count.get(sec, 0) + len(arr)
        if land.size:
            landed_total += len(land)
            registered[land] = False
            lla = frame.to_lnglatalt(sim.pos_m[land])
            wps = []
            for j, i in enumerate(land.tolist()):  # landings: a few a second
                wps.append(source.renew(i, lla[j]))
                renewing.add(i)
            fleet.new_flight(land)
            registrar.submit(land, wps)

    def take_registrations() -> None:
        nonlocal renewed_total
        for idx, ok in registrar.take():
            awaiting[idx] = False
            good = idx[ok]
            ledger.restart(good)
            waiting.extend(good.tolist())
            back = [i for i in good.tolist() if i in renewing]
            renewed_total += len(back)
            renewing.difference_update(idx.tolist())

    def take_off() -> None:
        """Registered drones enter the airspace once no drone flies within ``TAKEOFF_CLEAR_M``.

        Like a drone waiting on its pad: the service knows a drone only from
        its first report, so one that popped up under another would be a loss
        of separation the service never had a chance to prevent.
        """
        if not waiting:
            return
        cand = np.array(waiting, np.int64)
        air = np.nonzero(sim.airborne)[0]
        go = np.ones(len(cand), bool)
        if len(air):
            d, _ = cKDTree(sim.pos_m[air]).query(
                sim.pos_m[cand], distance_upper_bound=TAKEOFF_CLEAR_M
            )
            go = ~np.isfinite(d)
        up = cand[go]
        # Two waiting drones close together: the first goes now, the other later.
        if len(up) > 1:
            ids = np.nonzero(go)[0]
            pairs = cKDTree(sim.pos_m[up]).query_pairs(TAKEOFF_CLEAR_M, output_type="ndarray")
            for _a, b in pairs:  # drones waiting at once: a few
                go[ids[b]] = False
            up = cand[go]
        sim.airborne[up] = True
        sim.vel_mps[up] = 0.0
        sim.cmd_t_s[up] = np.nan
        registered[up] = True
        waiting[:] = cand[~go].tolist()

    try:
        while True:
            now = time.monotonic() - t0
            if now >= end_s:
                break
            drain(now)
            take_registrations()
            sim.step(now - last_now, now)
            # Reports due: phases crossed since the last step (whole seconds wrap).
            if int(now) > int(last_now):
                due = (phase > last_now % 1.0) | (phase <= now % 1.0)
            else:
                due = (phase > last_now % 1.0) & (phase <= now % 1.0)
            if last_now == 0.0:
                due = phase <= now % 1.0
            due &= registered & sim.airborne
            idx = np.nonzero(due)[0]
            if len(idx):
                lla = frame.to_lnglatalt(sim.pos_m[idx])
                t_send = time.monotonic()
                fleet.send_telemetry(idx, lla, sim.vel_mps[idx], t=max(now, 0.0))
                ledger.sent(idx, t_send, int(now))
                t_latest_send = t_send
            sec = int(now)
            lag_by_sec[sec] = max(lag_by_sec.get(sec, 0.0), now - last_now - cfg.step_s)
            n_by_sec[sec] = int((registered & sim.airborne).sum())
            if probe is not None and probe.sent_s is None and now >= (cfg.zone_at_s or 0.0):
                _send_zone(client, probe, zone_ring, now, t0, sim.pos_m, sim.airborne, wp_m)
                say(f"zone: sent at {now:.1f} s; {probe.result()['affected']} drones affected")
            if now - last_sep >= cfg.sep_check_s:
                take_off()
                if probe is not None:
                    probe.check(sim.pos_m, sim.airborne)
                los = monitor.check(sim.pos_m, sim.airborne)
                if los:
                    los_by_sec[sec] = los_by_sec.get(sec, 0) + los
                last_sep = now
            last_now = now
            if sec > sec_shown:
                sec_shown = sec
                ledger.finish_second(sec - 3)
                say(_progress_line(sec - 1, ledger, recv_count, n_by_sec, los_by_sec, poller))
                if cfg.ramp:
                    if step_ready is None and not awaiting.any():
                        step_ready = now
                    verdict = _ramp_step(
                        cfg, ledger, step_start, step_ready, now, len(fleet), n_by_sec,
                        registrar.busy - busy_at_step,
                    )  # fmt: skip
                    if verdict is not None:
                        steps.append(verdict)
                        say(
                            f"ramp: {verdict['drones']} drones ({verdict['flying']} flying): "
                            f"{100 * verdict['within_1s']:.2f}% within 1 s, "
                            f"p99 {verdict['p99_ms']} ms: {'ok' if verdict['ok'] else 'BEHIND'}"
                            + (f" ({verdict['why']})" if "why" in verdict else "")
                        )
                        if not verdict["ok"] or len(fleet) >= cfg.ramp_max:
                            ramp_verdict = verdict
                            break
                        k = min(cfg.ramp_step, cfg.ramp_max - len(fleet))
                        new = fleet.add(uids[len(fleet) : len(fleet) + k])
                        sim.grow(start_m[new])
                        ledger.grow(k)
                        phase = np.concatenate([phase, _van_der_corput(k, len(phase))])
                        registered = np.concatenate([registered, np.zeros(k, bool)])
                        awaiting = np.concatenate([np.zeros(len(awaiting), bool), np.ones(k, bool)])
                        registrar.submit(new, [missions[i] for i in new.tolist()])
                        step_start, step_ready = now, None
                        busy_at_step = registrar.busy
            time.sleep(max(0.0, cfg.step_s - (time.monotonic() - t0 - now)))
        # Let the last commands in (a report sent now has a second to be answered).
        stop_at = time.monotonic() + 1.5 * TICK_S
        while time.monotonic() < stop_at:
            now = time.monotonic() - t0
            drain(now)
            time.sleep(cfg.step_s)
    finally:
        registrar.close()
        poller.stop.set()
        poller.join(5.0)
        flood_doc = flooder.stop() if flooder is not None else None
    ledger.close_all()
    final = poller.poll()
    end_rss_kb = read_rss_kb(svc_pid)[0] if svc_pid and "devnode" in poller.watch.procs else None
    tracked = len(fleet)
    mem = None
    if base_rss_kb is not None and end_rss_kb is not None:
        mem = {
            "service_rss_base_mb": round(base_rss_kb / 1024, 1),
            "service_rss_registered_mb": round((reg_rss_kb or 0) / 1024, 1),
            "service_rss_end_mb": round(end_rss_kb / 1024, 1),
            "drones_tracked": tracked,
            "kb_per_drone": round((end_rss_kb - base_rss_kb) / max(tracked, 1), 2),
        }
    del t_latest_send
    return _result(
        cfg,
        source,
        where,
        ledger,
        recv_count,
        los_by_sec,
        lag_by_sec,
        n_by_sec,
        poller.samples,
        final,
        monitor,
        fleet,
        {
            "registration_s": round(reg_s, 2),
            "registrations_per_s": round(n0 / max(reg_s, 1e-9), 1),
            "registration_failures": failures,
            "landed": landed_total,
            "renewed": renewed_total,
            "memory": mem,
            "ramp_steps": steps,
            "ramp_verdict": ramp_verdict,
            "registrar_error": registrar.error,
            # Refused as busy (the service at capacity) and asked again after its retry-after.
            "registrations_busy": registrar.busy,
            # The flooding drone is not in the fleet: every latency above is the others'.
            "flood": flood_doc,
            "zone": probe.result() if probe is not None else None,
        },
    )


def _service_offset(client: Client, tries: int = 5) -> float | None:
    """Local monotonic time minus the service clock, from the fastest of a few status queries."""
    best: tuple[float, float] | None = None
    for _ in range(tries):
        t0 = time.monotonic()
        try:
            st = client.status(timeout_s=2.0)
        except (ServiceError, TimeoutError):
            continue
        t1 = time.monotonic()
        if best is None or t1 - t0 < best[0]:
            best = (t1 - t0, (t0 + t1) / 2 - st.t)
    return None if best is None else best[1]


def _ramp_step(
    cfg: LoadConfig,
    ledger: Ledger,
    step_start: float,
    ready: float | None,
    now: float,
    n: int,
    flying_by_sec: dict[int, int],
    busy: int = 0,
) -> dict[str, Any] | None:
    """At the end of a ramp step, its verdict over the reports sent after it settled.

    A step's time runs from when all its drones are registered (``ready``),
    so it is judged with the drones it asked for; ``flying`` is the fewest
    that reported in a second of its window (the others wait on their pads).
    A step whose registrations are not all answered within a step's time is
    behind: the service does not take new drones in at that load (``busy``: how
    many of its registrations the service refused as at capacity).
    """
    if ready is None and now - step_start < cfg.ramp_step_s:
        return None
    if ready is not None and now - ready < cfg.ramp_step_s:
        return None
    begin = step_start if ready is None else ready
    lo, hi = int(begin + cfg.settle_s), int(now) - 1  # the last second is still open
    sent = ok = 0
    lats = []
    for s in range(lo, hi):
        st = ledger.seconds.get(s)
        if st is None:
            continue
        sent += st.sent
        ok += st.received - st.late
        lats.append(st.latencies())
    lat = np.concatenate(lats) if lats else np.zeros(0)
    within = ok / sent if sent else 0.0
    p = percentiles_ms(lat)
    out = {
        "drones": n,
        "flying": min((flying_by_sec.get(s, 0) for s in range(lo, hi)), default=0),
        "from_s": lo,
        "to_s": hi,
        "sent": sent,
        "within_1s": round(within, 5),
        **p,
        "ok": bool(ready is not None and sent and within >= cfg.ramp_within_1s),
    }
    if busy:
        out["registrations_busy"] = busy
    if ready is None:
        out["why"] = f"registrations not all answered within {cfg.ramp_step_s:g} s" + (
            f" (the service refused {busy} as busy: at capacity, retry later)" if busy else ""
        )
    return out


def _progress_line(
    sec: int,
    ledger: Ledger,
    recv_count: dict[int, int],
    n_by_sec: dict[int, int],
    los_by_sec: dict[int, int],
    poller: _Poller,
) -> str:
    st = ledger.seconds.get(sec)
    sent = st.sent if st else 0
    lat = st.latencies() if st else np.zeros(0)
    p = percentiles_ms(lat)
    fmt = lambda v: "-" if v is None else f"{v:.0f}"  # noqa: E731
    svc = poller.samples.get(sec) or poller.samples.get(sec - 1) or {}
    procs = svc.get("procs", {})
    cpu = " ".join(f"{k} {v['cpu_pct']:.0f}% {v['rss_mb']:.0f}MB" for k, v in procs.items())
    comp = svc.get("svc_compute_ms_per_s")
    late = (st.late if st else 0) + (st.missed if st else 0)
    return (
        f"t={sec:4d}s drones {n_by_sec.get(sec, 0):6d} sent {sent:6d} "
        f"cmds {recv_count.get(sec, 0):6d} "
        f"lat p50 {fmt(p['p50_ms'])} p99 {fmt(p['p99_ms'])} max {fmt(p['max_ms'])} ms "
        f"late/missed {late} LoS {sum(los_by_sec.values())} | svc compute "
        f"{'-' if comp is None else f'{comp:.0f}'} ms/s | {cpu}"
    )


def _result(
    cfg: LoadConfig,
    source: MissionSource,
    where: str,
    ledger: Ledger,
    recv_count: dict[int, int],
    los_by_sec: dict[int, int],
    lag_by_sec: dict[int, float],
    n_by_sec: dict[int, int],
    samples: dict[int, dict[str, Any]],
    final: dict[str, Any],
    monitor: SeparationMonitor,
    fleet: Fleet,
    extra: dict[str, Any],
) -> dict[str, Any]:
    seconds = sorted(set(ledger.seconds) | set(n_by_sec))
    per_second = []
    all_lat = []
    sent = received = late = missed = 0
    for s in seconds:
        st = ledger.seconds.get(s)
        lat = st.latencies() if st else np.zeros(0)
        all_lat.append(lat)
        rec = {
            "t": s,
            "drones": n_by_sec.get(s, 0),
            "sent": st.sent if st else 0,
            "answered": st.received if st else 0,
            "received": recv_count.get(s, 0),
            **percentiles_ms(lat),
            "late": st.late if st else 0,
            "missed": st.missed if st else 0,
            "los": los_by_sec.get(s, 0),
            "loop_lag_ms": round(1000 * lag_by_sec.get(s, 0.0), 1),
        }
        smp = samples.get(s, {})
        for k in (
            "svc_compute_ms_per_s", "svc_cpu_ms_per_s", "svc_area_ms_per_s",
            "svc_batch_mean_ms", "svc_batch_max_ms", "svc_load_pct", "svc_held",
            "svc_delay_ms",
        ):  # fmt: skip
            if smp.get(k) is not None:
                rec[k] = round(float(smp[k]), 2)
        rec["procs"] = smp.get("procs", {})
        per_second.append(rec)
        if st:
            sent += st.sent
            received += st.received
            late += st.late
            missed += st.missed
    lat = np.concatenate(all_lat) if all_lat else np.zeros(0)
    within = (received - late) / sent if sent else 0.0
    cpu: dict[str, dict[str, float]] = {}
    for rec in per_second:
        for name, v in rec["procs"].items():
            c = cpu.setdefault(name, {"cpu": [], "rss": []})  # type: ignore[arg-type]
            c["cpu"].append(v["cpu_pct"])  # type: ignore[attr-defined]
            c["rss"].append(v["rss_mb"])  # type: ignore[attr-defined]
    procs = {
        name: {
            "cpu_pct_median": round(float(np.median(v["cpu"])), 1),
            "cpu_pct_max": round(float(np.max(v["cpu"])), 1),
            "rss_mb_max": round(float(np.max(v["rss"])), 1),
        }
        for name, v in cpu.items()
        if v["cpu"]
    }
    comp = [r["svc_compute_ms_per_s"] for r in per_second if "svc_compute_ms_per_s" in r]
    cpu_ms = [r["svc_cpu_ms_per_s"] for r in per_second if "svc_cpu_ms_per_s" in r]
    bmax = [r["svc_batch_max_ms"] for r in per_second if "svc_batch_max_ms" in r]
    bmean = [r["svc_batch_mean_ms"] for r in per_second if "svc_batch_mean_ms" in r]
    summary = {
        "service": where,
        "missions": source.description,
        "drones": len(fleet),
        "duration_s": len(seconds),
        "telemetry_sent": sent,
        "commands_answered": received,
        "commands_received": int(sum(recv_count.values())),
        **percentiles_ms(lat),
        "within_1s": round(within, 6),
        "late": late,
        "missed": missed,
        "unmatched_commands": ledger.unmatched,
        "client_drops": dict(fleet.drops),
        "losses_of_separation": monitor.losses,
        "min_separation_m": None
        if not np.isfinite(monitor.min_distance_m)
        else round(monitor.min_distance_m, 2),
        "loop_lag_max_ms": round(1000 * max(lag_by_sec.values(), default=0.0), 1),
        "svc_compute_ms_per_s_median": round(float(np.median(comp)), 1) if comp else None,
        "svc_cpu_ms_per_s_median": round(float(np.median(cpu_ms)), 1) if cpu_ms else None,
        "svc_batch_mean_ms_median": round(float(np.median(bmean)), 2) if bmean else None,
        "svc_batch_max_ms": round(float(np.max(bmax)), 1) if bmax else None,
        "service_drops": final.get("service_drops"),
        "service_drones": final.get("service_drones"),
        "processes": procs,
        # Every watched service process's CPU (the dev node, or the whole cluster with
        # --watch-cluster) per report sent: the one figure that compares deployments.
        "cluster_cpu_us_per_drone_s": service_cpu_us_per_drone_s(per_second),
        **extra,
    }
    if cfg.ramp:
        for step in summary.get("ramp_steps") or []:
            step["cpu_us_per_drone_s"] = service_cpu_us_per_drone_s(
                per_second, step["from_s"], step["to_s"]
            )
        summary["ramp_sustained"] = ramp_sustained(summary.get("ramp_steps") or [])
    return {"config": _config_doc(cfg), "summary": summary, "per_second": per_second}


def ramp_sustained(steps: list[dict[str, Any]]) -> int:
    """The most drones a ramp's passing steps held (0: not even the first step)."""
    return max((int(st["drones"]) for st in steps if st["ok"]), default=0)


def _config_doc(cfg: LoadConfig) -> dict[str, Any]:
    keys_ = (
        "drones", "duration_s", "seed", "ramp", "ramp_step", "ramp_step_s", "ramp_max",
        "ramp_within_1s", "connect", "load_env", "rt_batch_s", "step_s", "sep_check_s",
        "flood_hz", "flood_uid",
    )  # fmt: skip
    return {k: getattr(cfg, k) for k in keys_}
