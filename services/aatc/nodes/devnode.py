"""Single-node dev mode: a router and the service node in one process.

``aatc serve`` runs one until interrupted; ``aatc run`` (the embedded
default) starts one on a free loopback port, flies the bench against it over
real Zenoh TCP links, and stops it.

Dev mode is open: no authentication, no access control (``docs/security.md``).
``DevNode.local`` listens on 127.0.0.1 only, and the router logs one line at
start saying so (``aatc.nodes.router.announce_dev_mode``).
"""

from __future__ import annotations

from collections.abc import Sequence

import zenoh

from aatc.config import ConfigError, free_port
from aatc.nodes.router import open_router
from aatc.nodes.service import INGEST_DEADLINE_S, ServiceNode
from aatc.wire.messages import EnvRequest

__all__ = ["DevNode"]


class DevNode:
    """Router + service.  ``endpoints`` are what clients connect to."""

    def __init__(
        self,
        listen: Sequence[str],
        config_file: str | None = None,
        node_id: str = "svc-1",
        term: int = 1,
        initial_env: EnvRequest | None = None,
        ingest_deadline_s: float = INGEST_DEADLINE_S,
        **service: object,
    ) -> None:
        """``service``: further ``ServiceNode`` options (``route_timeout_s``...)."""
        self.endpoints = list(listen)
        self.session: zenoh.Session = open_router(listen, config_file=config_file)
        try:
            self.service = ServiceNode(
                self.session,
                node_id,
                term,
                ingest_deadline_s,
                initial_env=initial_env,
                **service,  # type: ignore[arg-type]
            )
        except Exception:
            self.session.close()
            raise

    @classmethod
    def local(cls, attempts: int = 5, **kwargs: object) -> DevNode:
        """On a free port of 127.0.0.1 (retried: another process may take it first)."""
        last: Exception | None = None
        for _ in range(attempts):
            try:
                return cls([f"tcp/127.0.0.1:{free_port()}"], **kwargs)  # type: ignore[arg-type]
            except ConfigError as exc:
                last = exc
        raise ConfigError(f"no free loopback port after {attempts} attempts: {last}")

    def close(self) -> None:
        self.service.close()
        self.session.close()

    def __enter__(self) -> DevNode:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()
