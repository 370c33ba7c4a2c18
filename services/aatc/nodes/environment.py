"""An environment request made into what a node serves: one home for every node.

The dev node's service and each area member take the same ``env`` message (a
scenario document, optional APF constants, a clock) and must refuse the same bad
ones with the same errors, naming the field: ``build_environment`` parses and
validates it into a ``LoadedEnvironment``, or raises ``WireError("invalid", ...)``.
An area member of a region cluster plans by its own share of the region's airspace
(``aatc.service.airspace.AreaAirspace``) instead of the scenario's zones.
"""

from __future__ import annotations

from dataclasses import dataclass

from aatc.reactive.constants import ConstantsBook, ConstantsError
from aatc.scenario.io import ScenarioError, parse_scenario
from aatc.scenario.model import Scenario
from aatc.service.airspace import AreaAirspace
from aatc.service.environment import Environment, RegionTooLargeError
from aatc.wire.messages import EnvRequest, WireError

__all__ = ["LoadedEnvironment", "build_environment"]


@dataclass(frozen=True)
class LoadedEnvironment:
    """A valid environment request, ready for an ``Area``."""

    scenario: Scenario
    constants: ConstantsBook
    env: Environment
    #: Routes leaving the planning box come from the planner replicas (a region).
    remote_routes: bool


def build_environment(req: EnvRequest, airspace: AreaAirspace | None = None) -> LoadedEnvironment:
    """Parse and check ``req``; with ``airspace``, plan by that share of a region's
    airspace over its box (the scenario's zones must be some of it)."""
    try:
        scenario = parse_scenario(req.scenario, source="env.scn")
    except ScenarioError as exc:
        raise WireError("invalid", str(exc)) from None
    try:
        constants = (
            ConstantsBook.from_dict(req.constants, "env.apf") if req.constants else ConstantsBook()
        )
    except ConstantsError as exc:
        raise WireError("invalid", str(exc)) from None
    try:
        if airspace is not None:
            scenario = airspace.scenario_for(scenario)
            env = Environment.over_box(scenario, airspace.frame, airspace.bounds_m)
        else:
            try:
                env = Environment.from_scenario(scenario)
            except RegionTooLargeError:
                # Too large for a grid: every route comes from the planner replicas.
                env = Environment.from_scenario(scenario, grid=False)
    except (ScenarioError, ValueError) as exc:  # GridError: an area too large for the grid
        raise WireError("invalid", f"env.scn: {exc}") from None
    region = bool(scenario.settings.region) or airspace is not None
    return LoadedEnvironment(scenario, constants, env, region)
