"""``aatc.client``: the drone client library (``core``, ``fleet``, ``planner``).
The bench's link over it is ``aatc.harness.lockstep``.  See ``docs/protocol.md``."""

from aatc.client.core import (
    Client,
    ConnectError,
    Drone,
    ServiceError,
    ServiceUnavailableError,
    connect,
)
from aatc.service.types import CommandKind
from aatc.wire.messages import Command, RegisterReply

__all__ = [
    "Client",
    "Command",
    "CommandKind",
    "ConnectError",
    "Drone",
    "RegisterReply",
    "ServiceError",
    "ServiceUnavailableError",
    "connect",
]
