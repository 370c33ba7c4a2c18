"""The telemetry gate: a node's one way to its guard, once per report from the key and once
decoded."""

from __future__ import annotations

from aatc.nodes.gate import TelemetryGate
from aatc.wire import keys
from aatc.wire.guard import DroneGuard


def _gate(new: bool = False, **guard: float) -> TelemetryGate:
    return TelemetryGate(DroneGuard(**guard), "test node", new=new)  # type: ignore[arg-type]


def _uid(uid: str) -> str | None:
    """The uid as a node reads it from the drone's telemetry key."""
    return keys.uid_from_key(keys.drone_telemetry(uid, "gcpvj0"))


def test_admit_passes_a_tracked_drone_and_counts_the_others() -> None:
    gate = _gate()
    gate.track("d1", 0.0)
    assert gate.admit(_uid("d1"), 0.0, limit=True) == "d1"
    # A uid a key has to escape comes back as it was registered.
    gate.track("a/b c", 0.0)
    assert gate.admit(_uid("a/b c"), 0.0, limit=True) == "a/b c"
    assert gate.admit(_uid("stranger"), 0.0, limit=True) is None
    assert gate.admit(keys.uid_from_key("aatc/not/a/drone/key"), 0.0, limit=True) is None
    assert gate.take_drops() == {"unknown_uid": 1, "bad_key": 1}
    assert gate.take_drops() == {}


def test_admit_rate_limits_in_real_time_only() -> None:
    gate = _gate(telemetry_rate_per_s=1.0, telemetry_burst=2.0)
    gate.track("d1", 0.0)
    key = _uid("d1")
    assert [gate.admit(key, 0.0, limit=True) for _ in range(3)] == ["d1", "d1", None]
    assert gate.take_drops() == {"rate_limited": 1}
    assert all(gate.admit(key, 0.0, limit=False) == "d1" for _ in range(5))


def test_accept_tracks_new_drones_up_to_the_limit_when_the_gate_lets_them_in() -> None:
    closed = _gate(max_tracked=1)
    assert closed.accept("d1", 1.0, 1.0, check_time=True) is None
    assert "d1" not in closed  # a gate for registered drones never tracks from a report
    gate = _gate(new=True, max_tracked=1)
    assert gate.accept("d1", 1.0, 1.0, check_time=True) is None
    assert "d1" in gate and len(gate) == 1
    why = gate.accept("d2", 1.0, 1.0, check_time=True)
    assert why is not None and why[0] == "full"
    assert "'d2'" in why[1] and "test node" in why[1] and "1 drones" in why[1]
    assert "d2" not in gate


def test_accept_checks_the_time_against_the_drones_clock_and_keeps_it_alive() -> None:
    gate = _gate(new=True, max_drift_s=5.0, expiry_s=10.0)
    # The drone's clock runs 100 s ahead of the service's; its first report says so.
    assert gate.accept("d1", 101.0, 1.0, check_time=True) is None
    assert gate.accept("d1", 108.0, 8.0, check_time=True) is None
    late = gate.accept("d1", 102.0, 9.0, check_time=True)
    assert late is not None and late[0] == "stale_time" and "'d1'" in late[1]
    ahead = gate.accept("d1", 120.0, 9.0, check_time=True)
    assert ahead is not None and ahead[0] == "future_time"
    # Lockstep does not check the time.
    assert gate.accept("d1", 0.0, 9.0, check_time=False) is None
    # Last seen at 9 s: still there at 18 s, gone at 19 s.
    assert gate.expire(18.0) == [] and gate.expire(19.0) == ["d1"]
    assert gate.tracked() == [] and gate.sizes()["tracked"] == 0


def test_a_report_not_seen_does_not_keep_its_drone_alive() -> None:
    gate = _gate(new=True, expiry_s=10.0)
    assert gate.accept("d1", 0.0, 0.0, check_time=True) is None
    # A replay (the node drops it after the gate) arrives later: no proof of life.
    assert gate.accept("d1", 15.0, 15.0, check_time=True, seen=False) is None
    assert gate.expire(10.0) == ["d1"]
