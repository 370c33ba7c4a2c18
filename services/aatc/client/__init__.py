"""``aatc.client``: the drone client library (``core``) and the bench's link
over it (``lockstep``).  See ``docs/protocol.md``."""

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
