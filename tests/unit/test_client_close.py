"""A client whose Zenoh session closes uncleanly still closes, and says so."""

from __future__ import annotations

import logging
import queue
import threading

import pytest
import zenoh

from aatc.client.core import Client


class _StuckSession:
    def close(self) -> None:
        raise zenoh.ZError("close operation timed out! at somewhere.rs:135.")


def test_a_session_that_times_out_closing_does_not_raise(caplog: pytest.LogCaptureFixture) -> None:
    client = Client.__new__(Client)
    client._closed, client._drones, client._inbox = False, {}, queue.SimpleQueue()
    client._thread = threading.Thread(target=client._inbox.get)
    client._thread.start()
    client.session = _StuckSession()  # type: ignore[assignment]
    with caplog.at_level(logging.WARNING, logger="aatc.client"):
        client.close()
    assert client._closed and not client._thread.is_alive()
    assert "closed uncleanly" in caplog.text and "close operation timed out" in caplog.text
