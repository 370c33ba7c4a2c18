"""The bench over Zenoh: a ``ServiceLink`` built on the drone client library.

Each simulated drone is a ``aatc.client.Drone``: it registers, publishes its
telemetry and receives its commands exactly as a real drone does.  Only the
clock is the bench's: after the drones have published a tick's telemetry the
link asks the service to ingest it (listing what was sent, so the service can
wait for all of it), then to run the tick, and then waits, up to the
command deadline, for every commanded drone's command to arrive on its own
subscription.  A drone whose command does not arrive in time gets none this
tick: the bench counts a missed command and the drone follows the link-loss
contract (its last command for ``LINK_LOSS_HOLD_S``, then hover).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from aatc.bench.sim import BenchConfig, ScenarioRun, open_bench, run_scenario
from aatc.client.core import QUERY_TIMEOUT_S, Client, ServiceError, ServiceUnavailableError
from aatc.constants import TICK_S
from aatc.reactive.constants import APFConstants, ConstantsBook
from aatc.scenario.io import scenario_to_json
from aatc.scenario.model import Scenario
from aatc.service.types import (
    CommandBatch,
    IngestReport,
    Registration,
    RegistrationResult,
    TelemetryBatch,
)
from aatc.wire.messages import Command

__all__ = ["COMMAND_DEADLINE_S", "LockstepLink", "fly_zenoh"]

#: How long after a tick's answer a drone waits for its command: one tick.
COMMAND_DEADLINE_S = TICK_S


class LockstepLink:
    """``ServiceLink`` over Zenoh for one scenario (loads its environment first)."""

    def __init__(
        self,
        client: Client,
        scenario: Scenario,
        constants: APFConstants | ConstantsBook | None = None,
        command_deadline_s: float = COMMAND_DEADLINE_S,
        ingest_timeout_s: float = QUERY_TIMEOUT_S,
    ) -> None:
        self.client = client
        self.command_deadline_s = command_deadline_s
        #: How long an ingest may wait for the service (it waits for the telemetry).
        self.ingest_timeout_s = ingest_timeout_s
        env = client.load_environment(
            scenario_to_json(scenario),
            "lockstep",
            constants.to_dict() if constants is not None else None,
        )
        self.session = env.session
        self._events: list[dict[str, Any]] = []

    def register(self, reg: Registration) -> RegistrationResult:
        drone = self.client.drone(reg.uid)
        try:
            rep = drone.register(reg.waypoints, t=reg.time_s, drone_class=reg.drone_class)
        except ServiceError as exc:
            if exc.code not in ("refused", "invalid"):
                raise  # not about this drone: the service is not ready, or another bench took it
            # The in-process core answers a refused registration as "invalid".
            return RegistrationResult(reg.uid, False, "invalid", exc.message)
        self._events.extend(rep.events)
        return RegistrationResult(
            rep.uid, rep.accepted, rep.status, rep.message, rep.route, rep.route_length_m
        )

    def ingest(self, batch: TelemetryBatch) -> IngestReport:
        expect = []
        pos, vel, t = batch.pos.tolist(), batch.vel_enu_mps.tolist(), batch.time_s.tolist()
        for i, uid in enumerate(batch.uids):  # each drone publishes its own report
            expect.append((uid, self.client.drone(uid).send_telemetry(pos[i], vel[i], t[i])))
        now = float(batch.time_s[0]) if len(batch) else 0.0
        try:
            rep = self.client.lockstep_ingest(self.session, now, expect, self.ingest_timeout_s)
        except (ServiceError, ServiceUnavailableError) as exc:
            return IngestReport(0, tuple((u, f"no ingest: {exc}") for u, _ in expect))
        return IngestReport(rep.accepted, rep.rejected)

    def tick(self, now_s: float) -> CommandBatch:
        try:
            rep = self.client.lockstep_tick(self.session, now_s, timeout_s=self.command_deadline_s)
        except (ServiceError, ServiceUnavailableError):
            return CommandBatch.empty(now_s)  # every drone misses this tick's command
        self._events.extend(rep.events)
        deadline = time.monotonic() + self.command_deadline_s
        got: list[Command] = []
        for uid, seq in rep.commanded:
            cmd = self.client.drone(uid).wait_command(now_s, max(deadline - time.monotonic(), 0.0))
            if cmd is not None and cmd.tick == now_s and cmd.seq == seq:
                got.append(cmd)
        return _batch(now_s, got)

    def drain_events(self) -> list[dict[str, Any]]:
        events, self._events = self._events, []
        return events


def _batch(now_s: float, cmds: Sequence[Command]) -> CommandBatch:
    if not cmds:
        return CommandBatch.empty(now_s)
    nan3 = (np.nan, np.nan, np.nan)
    return CommandBatch(
        now_s,
        tuple(c.uid for c in cmds),
        np.array([c.kind for c in cmds], np.int8),
        np.array([c.vel for c in cmds], float),
        np.array([c.next_waypoint or nan3 for c in cmds], float),
        np.array([c.waypoint_index for c in cmds], np.int64),
        tuple(c.reason for c in cmds),
    )


def fly_zenoh(
    scenario: Scenario,
    endpoints: Sequence[str],
    constants: APFConstants | ConstantsBook | None = None,
    config: BenchConfig | None = None,
    command_deadline_s: float = COMMAND_DEADLINE_S,
    config_file: str | None = None,
    stop: Callable[[float], bool] | None = None,
) -> ScenarioRun:
    """Fly ``scenario`` against the service reachable at ``endpoints``, lockstep.

    ``stop(t)``, asked after each tick ``t``: True ends the flight there (the drones
    still flying count as timed out), as a drill does once it has seen enough after its
    fault; None flies the scenario to its end."""
    with Client(endpoints, config_file) as client:
        link = LockstepLink(client, scenario, constants, command_deadline_s)
        if stop is None:
            return run_scenario(scenario, link, config)
        bench = open_bench(scenario, link, config)
        bench.start()
        while bench.step() and not stop(bench.t):
            pass
        return bench.finish()
