"""Fuzz a running dev node over real Zenoh while valid drones fly.

``aatc serve`` (real time, its own process, loopback) serves 8 drones that
report once a second for about 12 s.  Meanwhile another session sends a few
thousand random and mutated messages on every key the service listens to:
telemetry of unregistered uids and of its own registered drone, registration
(mutated valid ones, random uids), the environment (random bytes and values
only: a valid environment would legitimately replace the session), lockstep
ingest and tick (a real-time service refuses both), status.  Every report of
the valid drones gets its command, the node stays up and answers, and its
tracked drones and memory stay bounded.

Spoofing a valid drone's own keys is not part of this: in dev mode anyone may
(``docs/security.md``); in the cluster the ACLs and per-drone credentials stop it.
"""

from __future__ import annotations

import random
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh
from fuzzkit import derive
from nodes import ROOT, tel_key

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "integration"))
from zenoh_proc import Serve

from aatc.client import connect
from aatc.loadgen.procstat import read_rss_kb
from aatc.scenario.io import load_scenario
from aatc.scenario.local import waypoints_array
from aatc.wire import keys
from aatc.wire.messages import (
    LockstepIngest,
    LockstepTick,
    RegisterRequest,
    Telemetry,
)

SCENARIO = ROOT / "scenarios" / "converging_8way.json"
FLY_S = 12
ATTACK_MESSAGES = 4000


def _attack(session: zenoh.Session, wps: np.ndarray, stop: threading.Event, out: dict) -> None:
    rng = random.Random(12)
    tel = [Telemetry("evil", 10**6, 1.0, tuple(wps[0]), (0.0, 0.0, 0.0)).encode(),
           Telemetry("ghost", 5, 1.0, tuple(wps[0]), (1.0, 0.0, 0.0)).encode()]  # fmt: skip
    reg = [RegisterRequest("evil2", wps).encode(), RegisterRequest("x", wps, 3.0, 40.0).encode()]
    lock = [LockstepIngest(1, 1.0, (("p1", 1),)).encode(), LockstepTick(1, 2.0).encode()]
    sent = 0
    queries = []
    while sent < ATTACK_MESSAGES and not stop.is_set():
        for _ in range(40):
            r = rng.random()
            if r < 0.45:
                uid = rng.choice(["evil", "ghost", f"rnd{rng.randint(0, 10**6)}"])
                payload = derive(rng, tel, tel)
                session.put(tel_key(uid, payload), payload)
            elif r < 0.6:
                payload = derive(rng, reg, reg)
                uid = rng.choice(["evil2", "x", f"rnd{rng.randint(0, 10**6)}"])
                queries.append(session.get(keys.drone_register(uid), payload=payload, timeout=5.0))
            elif r < 0.7:
                # Random bytes and values only (no valid environment at all).
                junk = rng.randbytes(rng.randint(0, 300)) if r < 0.65 else derive(rng, [b""], [b""])
                queries.append(session.get(keys.ENV, payload=junk, timeout=5.0))
            elif r < 0.9:
                key = rng.choice([keys.LOCKSTEP_INGEST, keys.LOCKSTEP_TICK])
                queries.append(session.get(key, payload=derive(rng, lock, lock), timeout=5.0))
            else:
                queries.append(session.get(keys.STATUS, payload=rng.randbytes(8), timeout=5.0))
            sent += 1
        # Collect answers as they come; never more than a few hundred queries open.
        while len(queries) > 200:
            for reply in queries.pop(0):
                out["errors" if reply.err is not None else "ok"] += 1
        time.sleep(0.01)
    for q in queries:
        for reply in q:
            out["errors" if reply.err is not None else "ok"] += 1
    out["sent"] = sent


def test_a_running_node_fuzzed_over_zenoh_keeps_serving_its_drones() -> None:
    sc = load_scenario(SCENARIO)
    with (
        Serve("--scenario", str(SCENARIO), "--clock", "realtime") as serve,
        connect(serve.endpoints) as client,
        connect(serve.endpoints) as evil,
    ):
        if True:  # the body runs with the service up
            rss0 = read_rss_kb(serve.proc.pid)[0]
            drones = []
            for d in sc.drones:
                h = client.drone(d.uid)
                assert h.register(waypoints_array(d.waypoints)).accepted
                got: list = []
                h.on_command(got.append)
                drones.append((h, waypoints_array(d.waypoints)[0], got))
            wps = waypoints_array(sc.drones[0].waypoints)
            # The attacker's own drone, registered: its key floods reach the decoder.
            evil.drone("evil").register(wps)
            stop = threading.Event()
            out = {"ok": 0, "errors": 0, "sent": 0}
            attacker = threading.Thread(target=_attack, args=(evil.session, wps, stop, out))
            attacker.start()
            sent = 0
            try:
                t0 = time.monotonic()
                for k in range(FLY_S):
                    for h, pos, _ in drones:
                        h.send_telemetry(pos, (0.0, 0.0, 0.0), float(k))
                        sent += 1
                    time.sleep(max(0.0, t0 + k + 1 - time.monotonic()))
                time.sleep(1.5)  # the last reports' commands
            finally:
                stop.set()
                attacker.join(60.0)
            status = client.status()
            rss1 = read_rss_kb(serve.proc.pid)[0]
            assert serve.proc.poll() is None, "the service died"
    # Every valid report got its command (one per report at 1 Hz).
    for h, _, got in drones:
        assert len(got) >= FLY_S, (h.uid, len(got))
    assert out["sent"] >= ATTACK_MESSAGES // 2, out
    # Every attack query was answered (mostly with errors), and nothing broke inside.
    assert out["errors"] > 0 and "internal" not in status.errors, status.errors
    assert sum(status.drops.values()) > 0
    # Bounded: only registered drones are tracked (the valid ones, the attacker's, and
    # whatever mutated registrations passed); memory grew by little.
    tracked = sum(status.drones.values())
    assert tracked <= len(drones) + 1 + status.served.get("registrations", 0), status.drones
    assert rss1 - rss0 < 200 * 1024, (rss0, rss1)
    print(
        f"zenoh fuzz: {out['sent']} attack messages, {out['errors']} error replies, "
        f"{sent} valid reports; drops {status.drops}; RSS {rss0 // 1024} -> {rss1 // 1024} MB"
    )
