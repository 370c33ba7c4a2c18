"""The drills' reading of who holds which role, from liveliness events alone."""

from __future__ import annotations

from aatc.harness.drill import roles_from_events
from aatc.wire import keys


def _put(wall: float, area: str, node: str, role: str, term: int) -> tuple[float, str, str]:
    return (wall, "PUT", keys.alive_area(area, node, role, term))


def _delete(wall: float, area: str, node: str, role: str, term: int) -> tuple[float, str, str]:
    return (wall, "DELETE", keys.alive_area(area, node, role, term))


def test_the_tokens_alive_at_the_start_name_the_pair() -> None:
    events = [_put(0.0, "a1", "a1-a", "active", 1), _put(0.0, "a1", "a1-b", "backup", 1)]
    events.append(_put(0.0, "a2", "a2-a", "active", 1))
    assert roles_from_events(events, "a1") == {"a1-a": "active", "a1-b": "backup"}
    assert roles_from_events(events, "a2") == {"a2-a": "active"}
    assert roles_from_events(events, "a3") == {}


def test_a_promoted_backup_is_active_though_its_old_token_goes_after_the_new_one() -> None:
    # backend.py declares the new token before it undeclares the old one.
    events = [_put(0.0, "a1", "a1-a", "active", 1), _put(0.0, "a1", "a1-b", "backup", 1)]
    events += [_delete(5.0, "a1", "a1-a", "active", 1)]
    events += [_put(6.0, "a1", "a1-b", "active", 2), _delete(6.0, "a1", "a1-b", "backup", 1)]
    assert roles_from_events(events, "a1") == {"a1-b": "active"}
    # A new term in the same role, old token dropped afterwards: still active.
    events += [_put(9.0, "a1", "a1-b", "active", 3), _delete(9.1, "a1", "a1-b", "active", 2)]
    assert roles_from_events(events, "a1") == {"a1-b": "active"}
    # The restarted member rejoins as backup.
    events += [_put(12.0, "a1", "a1-a", "backup", 3)]
    assert roles_from_events(events, "a1") == {"a1-b": "active", "a1-a": "backup"}


def test_a_member_whose_every_token_is_gone_holds_no_role() -> None:
    events = [_put(0.0, "a1", "a1-a", "active", 1), _delete(3.0, "a1", "a1-a", "active", 1)]
    events.append((4.0, "PUT", "aatc/alive/fe/fe-1"))  # not a member's token
    assert roles_from_events(events, "a1") == {}
