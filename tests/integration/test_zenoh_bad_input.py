"""Bad input against a running service (``aatc serve``, a separate process).

While the bench flies a scenario over Zenoh lockstep, an attacker with its own
Zenoh session sends, every tick, to every endpoint: malformed msgpack, non-map
payloads, wrong schema versions, wrong types, NaN and infinite values,
oversized payloads, unknown fields, unknown and duplicate uids, a uid that
does not match its key, replayed and out-of-order sequence numbers, and
telemetry for a drone that never registered.  The service must answer each
query with an error reply naming the problem, count each dropped publication
by reason, keep serving the bench's drones without a missed command, and end
in the state it reaches without the attack: the same report and events.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import replace

import msgpack
import numpy as np
import pytest
import zenoh
from zenoh_proc import SCENARIOS, Serve, without_wall_time

from aatc.bench.sim import BenchConfig, run_scenario
from aatc.client import ServiceError, connect
from aatc.client.core import Client
from aatc.harness.lockstep import LockstepLink
from aatc.scenario.io import load_scenario, scenario_to_json
from aatc.scenario.local import waypoints_array
from aatc.wire import keys
from aatc.wire.messages import (
    MAX_BYTES,
    SCHEMA_VERSION,
    EnvRequest,
    LockstepIngest,
    LockstepTick,
    RegisterRequest,
    Telemetry,
)

FAST = BenchConfig(record_frames=False)


def _p(obj: object) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


class Attacker:
    """Sends the bad inputs; remembers what it expects the service to count."""

    def __init__(self, client: Client, scenario, last_sent) -> None:
        self.client = client
        #: uid -> seq of the genuine drone's last report (what the service last accepted).
        self.last_sent = last_sent
        self.session = client.session
        self.scenario = scenario
        self.expected_drops: Counter[str] = Counter()
        self.error_codes: Counter[str] = Counter()
        self.error_messages: list[str] = []
        self.genuine: dict[str, bytes] = {}
        # Watch the genuine drones' telemetry, to replay it (copy out only).
        self._sub = self.session.declare_subscriber(
            keys.DRONE_TELEMETRY_ALL, lambda s: self._seen(str(s.key_expr), s.payload.to_bytes())
        )

    def _seen(self, key: str, payload: bytes) -> None:
        try:
            msg = Telemetry.decode(payload)
        except Exception:
            return  # our own garbage
        # Not our own misrouted one (its key's cell is not its position's).
        if msg.uid != "ghost" and key == keys.drone_telemetry_at(msg.uid, *msg.pos[:2]):
            self.genuine[msg.uid] = payload

    def close(self) -> None:
        self._sub.undeclare()

    def put(self, key: str, payload: bytes, code: str) -> None:
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        self.expected_drops[code] += 1

    def ask(self, key: str, payload: bytes, code: str) -> None:
        with pytest.raises(ServiceError) as err:
            self.client.query(key, payload, timeout_s=10.0)
        assert err.value.code == code, (key, err.value)
        assert err.value.message
        self.error_codes[code] += 1
        self.error_messages.append(err.value.message)

    def barrage(self, t: float, session_no: int, flying: list[str]) -> None:
        uid = flying[0]
        key = keys.drone_telemetry_at(uid, 0.0, 51.5)
        good = {"v": SCHEMA_VERSION, "uid": uid, "seq": 10**9, "t": t,
                "pos": [0.0, 51.5, 50.0], "vel": [0.0, 0.0, 0.0]}  # fmt: skip
        # A report on the key of a cell its position is not in (routed to the wrong area).
        self.put(keys.drone_telemetry_at(uid, 0.05, 51.5), _p(good), "cell_mismatch")
        # Publications: each one dropped and counted by reason.
        self.put(key, b"\xc1\xc1 not msgpack", "malformed")
        self.put(key, b"", "malformed")
        self.put(key, _p([1, 2, 3]), "malformed")
        self.put(key, _p({**good, "v": 99}), "version")
        self.put(key, _p({**good, "seq": "seven"}), "invalid")
        self.put(key, _p({**good, "pos": [0.0, math.nan, 50.0]}), "invalid")
        self.put(key, _p({**good, "vel": [math.inf, 0.0, 0.0]}), "invalid")
        self.put(key, _p({**good, "pos": [0.0, 95.0, 50.0]}), "invalid")
        self.put(key, _p({**good, "seq": True}), "invalid")
        self.put(key, _p({**good, "extra": 1}), "invalid")
        self.put(key, _p({**good, "pad": "x" * 2000}), "too_large")
        self.put(key, _p({**good, "uid": "someone-else"}), "uid_mismatch")
        ghost = {**good, "uid": "ghost"}
        self.put(keys.drone_telemetry_at("ghost", 0.0, 51.5), _p(ghost), "unknown_uid")
        if uid in self.genuine:
            last = self.genuine[uid]
            msg = Telemetry.decode(last)
            # Normally the drone's latest report; if ours lags, an older one.
            newest = self.last_sent(uid) == msg.seq
            at = keys.drone_telemetry_at(uid, msg.pos[0], msg.pos[1])
            self.put(at, last, "replayed_seq" if newest else "out_of_order_seq")
            older = replace(msg, seq=msg.seq - 1, t=msg.t + 0.5)
            if older.seq >= 1:
                self.put(at, older.encode(), "out_of_order_seq")

        # Queries: each one answered with an error naming the problem.
        spec = next(d for d in self.scenario.drones if d.uid == uid)
        wps = waypoints_array(spec.waypoints)
        reg = keys.drone_register(uid)
        self.ask(reg, b"\x92\x01", "malformed")
        self.ask(reg, b"x" * (MAX_BYTES["register"] + 1), "too_large")
        self.ask(reg, _p({"v": 2, "uid": uid, "wps": "north"}), "invalid")
        bad_wps = wps.copy()
        bad_wps[1, 0] = math.nan
        self.ask(reg, _p({"v": 2, "uid": uid, "wps": bad_wps.tolist()}), "invalid")
        self.ask(reg, _p({"v": 2, "uid": uid, "wps": [[0.0, 0.0, 1e300]] * 2}), "invalid")
        self.ask(reg, RegisterRequest("other", wps, t).encode(), "uid_mismatch")
        self.ask(reg, RegisterRequest(uid, wps, t, max_speed_mps=1.0).encode(), "invalid")
        # A duplicate uid: registering a drone that is flying.
        self.ask(reg, RegisterRequest(uid, wps, t).encode(), "refused")
        self.ask(keys.ENV, b"\xff", "malformed")
        self.ask(keys.ENV, EnvRequest({"name": "x"}, "lockstep").encode(), "invalid")
        self.ask(keys.ENV, EnvRequest(scenario_to_json(self.scenario), "sundial").encode(),
                 "invalid")  # fmt: skip
        self.ask(keys.LOCKSTEP_INGEST, LockstepIngest(session_no + 7, t, ()).encode(), "session")
        self.ask(keys.LOCKSTEP_INGEST, LockstepIngest(session_no, t, (("ghost", 1),)).encode(),
                 "unknown_uid")  # fmt: skip
        self.ask(keys.LOCKSTEP_TICK, LockstepTick(session_no + 7, t).encode(), "session")
        self.ask(keys.LOCKSTEP_TICK, _p({"v": 2, "sess": session_no, "t": -math.inf}), "invalid")
        if t >= 2.0:  # the bench ticked at t - 1: that tick cannot run again
            self.ask(keys.LOCKSTEP_TICK, LockstepTick(session_no, t - 1.0).encode(),
                     "out_of_order")  # fmt: skip


class _Hostile:
    """The bench's link, with an attack before every tick's genuine exchange."""

    def __init__(self, link: LockstepLink, attacker: Attacker) -> None:
        self.link, self.attacker = link, attacker
        self.flying: list[str] = []

    def register(self, reg):
        res = self.link.register(reg)
        if res.routed:
            self.flying.append(reg.uid)
        return res

    def ingest(self, batch):
        if len(batch):
            t = float(batch.time_s[0])
            self.attacker.barrage(t, self.link.session, list(batch.uids))
        return self.link.ingest(batch)

    def tick(self, now_s):
        return self.link.tick(now_s)

    def drain_events(self):
        return self.link.drain_events()


def _drops_settled(client: Client, want: Counter[str], timeout_s: float = 10.0):
    """Publications from another session may still be in flight: poll, bounded."""
    deadline = time.monotonic() + timeout_s
    while True:
        status = client.status()
        if Counter(status.drops) == want or time.monotonic() > deadline:
            return status
        time.sleep(0.05)


def test_bad_input_is_answered_or_counted_and_changes_nothing() -> None:
    sc = load_scenario(SCENARIOS / "demo.json")
    with Serve() as serve:
        with connect(serve.endpoints) as client:
            clean = run_scenario(sc, LockstepLink(client, sc), FAST)
            clean_status = client.status()
        with connect(serve.endpoints) as client, connect(serve.endpoints) as evil:
            link = LockstepLink(client, sc)
            attacker = Attacker(evil, sc, lambda uid: client.drone(uid).seq)
            dirty = run_scenario(sc, _Hostile(link, attacker), FAST)
            attacker.close()
            status = _drops_settled(client, attacker.expected_drops)
    assert without_wall_time(dirty.report) == without_wall_time(clean.report)
    assert dirty.events == clean.events
    assert dirty.report["missed_commands"] == 0
    assert dirty.report["drones_landed"] == dirty.report["drones_total"]
    # The service's state afterwards equals the state without the attack.
    assert status.drones == clean_status.drones
    # Every bad publication was counted under its reason; every kind occurred.
    assert Counter(status.drops) == attacker.expected_drops
    for code in ("malformed", "version", "invalid", "too_large", "uid_mismatch", "cell_mismatch",
                 "unknown_uid", "replayed_seq", "out_of_order_seq"):  # fmt: skip
        assert attacker.expected_drops[code] > 0, code
    # Every bad query got an error reply, counted by the service too.
    for code, n in attacker.error_codes.items():
        assert status.errors.get(code, 0) == n, code
    assert "internal" not in status.errors
    text = "\n".join(attacker.error_messages)
    for phrase in ("malformed msgpack", "over the", "register.wps", "already registered",
                   "does not match the key", "env.scn", "session", "not after"):  # fmt: skip
        assert phrase in text, phrase
    assert np.isfinite(dirty.report["total_energy_j"])


def test_garbage_before_any_environment_is_refused_clearly() -> None:
    with Serve() as serve, connect(serve.endpoints) as client:
        with pytest.raises(ServiceError) as err:
            client.drone("d1").register([(0.0, 51.5, 50.0), (0.01, 51.5, 50.0)])
        assert err.value.code == "not_ready" and keys.ENV in err.value.message
        client.drone("d1").send_telemetry((0.0, 51.5, 50.0), (0.0, 0.0, 0.0), 1.0)
        status = _drops_settled(client, Counter({"not_ready": 1}))
        assert status.drops == {"not_ready": 1} and status.env is None
