"""``aatc adsb-feed``: a receiver's live ADS-B traffic, published to the service over Zenoh.

Sources: an SBS-1 (BaseStation) TCP stream (``--sbs HOST:PORT``, port 30003
of dump1090/readsb), or readsb/dump1090 ``aircraft.json`` polled from a URL
or a file (``--readsb``).  Decoding is ``aatc.scenario.formats`` (pure); this
module only moves bytes: it reads the source, turns each position into a
:class:`~aatc.wire.live_manned.LiveReport` (velocity from ground speed,
track and vertical rate) and publishes, every ``period_s``, the reports that
arrived since the last batch on ``aatc/manned/live``.  Aircraft come at
their own rate: nothing is resampled or held back.

A report's time is the message's own (UTC, what receivers write), or, with
``stamp="arrival"``, when it arrived (for a receiver whose clock is not UTC).
"""

from __future__ import annotations

import json
import logging
import math
import socket
import threading
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path

import zenoh

from aatc.scenario.formats.readsb import read_snapshots
from aatc.scenario.formats.sbs import Report, SbsDecoder
from aatc.wire.live_manned import LIVE_MANNED, LiveReport, encode_live

__all__ = ["AdsbFeed", "live_report"]

log = logging.getLogger("aatc.adsb_feed")

FT_M = 0.3048
KT_MPS = 1852.0 / 3600.0
#: A batch at most this often: the service ticks at 10 Hz in real time.
PERIOD_S = 0.2


def live_report(r: Report, arrival_s: float | None = None) -> LiveReport:
    """One decoded position as the wire's report (metres, m/s east/north/up)."""
    vel = None
    if math.isfinite(r.gs_kt) and math.isfinite(r.track_deg):
        gs = r.gs_kt * KT_MPS
        trk = math.radians(r.track_deg)
        vu = r.vrate_fpm * FT_M / 60.0 if math.isfinite(r.vrate_fpm) else 0.0
        vel = (gs * math.sin(trk), gs * math.cos(trk), vu)
    t = r.t_s if arrival_s is None else arrival_s
    return LiveReport(r.icao24, r.callsign, t, r.lng, r.lat, r.alt_ft * FT_M, vel)


class AdsbFeed:
    """Reads one source on a thread of its own and publishes batches until ``close``."""

    def __init__(
        self,
        session: zenoh.Session,
        *,
        sbs: tuple[str, int] | None = None,
        readsb: str | None = None,
        feed_id: str = "adsb-feed",
        period_s: float = PERIOD_S,
        poll_s: float = 1.0,
        stamp: str = "message",
        below_ft: float | None = None,
        on_error: Callable[[str], None] | None = None,
    ) -> None:
        if (sbs is None) == (readsb is None):
            raise ValueError("give exactly one source: sbs (host, port) or readsb (URL or file)")
        if stamp not in ("message", "arrival"):
            raise ValueError(f"stamp: want message or arrival, got {stamp!r}")
        self.session = session
        self.feed_id = feed_id
        self.period_s = period_s
        self.poll_s = poll_s
        self.stamp = stamp
        self.below_ft = below_ft
        self.on_error = on_error or (lambda msg: log.warning("%s", msg))
        self.published = 0
        self.bad_lines = 0
        self._pending: list[LiveReport] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._pub = session.declare_publisher(LIVE_MANNED)
        target = self._read_sbs if sbs is not None else self._poll_readsb
        self._sbs, self._readsb = sbs, readsb
        self._reader = threading.Thread(target=target, name="adsb-feed-read", daemon=True)
        self._sender = threading.Thread(target=self._send, name="adsb-feed-send", daemon=True)
        self._reader.start()
        self._sender.start()

    def _take(self, r: Report) -> None:
        if self.below_ft is not None and r.alt_ft > self.below_ft:
            return  # far above any drone: not an obstacle worth the traffic
        rep = live_report(r, time.time() if self.stamp == "arrival" else None)
        with self._lock:
            self._pending.append(rep)

    def _read_sbs(self) -> None:
        assert self._sbs is not None
        host, port = self._sbs
        dec = SbsDecoder()
        while not self._stop.is_set():
            try:
                with socket.create_connection((host, port), timeout=5.0) as sock:
                    sock.settimeout(0.5)  # wake to see close()
                    buf = b""
                    log.info("adsb-feed: reading SBS from %s:%d", host, port)
                    while not self._stop.is_set():
                        try:
                            chunk = sock.recv(65536)
                        except TimeoutError:
                            continue
                        if not chunk:
                            break  # the server closed: connect again
                        buf += chunk
                        *lines, buf = buf.split(b"\n")
                        for raw in lines:
                            try:
                                r = dec.feed(raw.decode("ascii", "replace"))
                            except ValueError as exc:
                                self.bad_lines += 1
                                self.on_error(f"SBS {host}:{port}: bad line: {exc}")
                                continue
                            if r is not None:
                                self._take(r)
            except OSError as exc:
                self.on_error(f"SBS {host}:{port}: {exc}; retrying in 1 s")
            self._stop.wait(1.0)

    def _poll_readsb(self) -> None:
        assert self._readsb is not None
        src = self._readsb
        while not self._stop.is_set():
            try:
                if src.startswith(("http://", "https://")):
                    with urllib.request.urlopen(src, timeout=5.0) as resp:
                        text = resp.read().decode("utf-8")
                else:
                    text = Path(src).read_text()
                skipped: list[str] = []
                reports, _left, _n = read_snapshots([json.loads(text)], skipped)
                for msg in skipped:
                    self.on_error(f"readsb {src}: {msg}")
                for r in reports:
                    self._take(r)
            except (OSError, ValueError) as exc:  # JSONDecodeError is a ValueError
                self.on_error(f"readsb {src}: {exc}")
            self._stop.wait(self.poll_s)

    def _send(self) -> None:
        while not self._stop.wait(self.period_s):
            with self._lock:
                batch, self._pending = self._pending, []
            # One message a batch, split only when a very busy sky would exceed a message.
            for k in range(0, len(batch), 500):
                self._pub.put(encode_live(self.feed_id, batch[k : k + 500]))
                self.published += len(batch[k : k + 500])

    def close(self) -> None:
        self._stop.set()
        self._reader.join(5.0)
        self._sender.join(5.0)
        self._pub.undeclare()

    def __enter__(self) -> AdsbFeed:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()
