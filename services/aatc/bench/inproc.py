"""Fly a scenario against the service core in this process (no Zenoh).

The fast path: the genetic algorithm and the unit tests use it; ``aatc run
--inproc`` too.  The Zenoh path builds the same ``Area`` behind a node.
"""

from __future__ import annotations

from aatc.bench.sim import BenchConfig, ScenarioRun, run_scenario
from aatc.planning.result import LegPlanner
from aatc.reactive.constants import APFConstants, ConstantsBook
from aatc.scenario.model import Scenario
from aatc.service.area import Area
from aatc.service.environment import Environment

__all__ = ["fly_inproc"]


def fly_inproc(
    scenario: Scenario,
    constants: APFConstants | ConstantsBook | None = None,
    config: BenchConfig | None = None,
    env: Environment | None = None,
    planner: LegPlanner | None = None,
) -> ScenarioRun:
    """Build the scenario's environment and an ``Area``, then run the bench on it.

    Pass ``env`` to reuse an environment (its grid is the costly part) across
    runs of the same scenario, as the tuner does.  ``planner`` routes the drones
    instead of the environment's grid planner: a region scenario's long-range
    planner over a patch store (``aatc.planning.region``), with an environment
    built without a grid.
    """
    env = env or Environment.from_scenario(scenario, grid=planner is None)
    area = Area(env, constants=constants, planner=planner)
    return run_scenario(scenario, area, config, local=env.local)
