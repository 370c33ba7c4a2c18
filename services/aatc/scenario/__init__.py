"""The scenario format: model, load/validate/save."""

from aatc.scenario.io import (
    ScenarioError,
    ScenarioIssue,
    load_scenario,
    load_scenarios,
    parse_scenario,
    save_scenario,
    scenario_to_json,
)
from aatc.scenario.model import (
    Action,
    DroneSpec,
    MannedAircraft,
    NoFlyZone,
    Scenario,
    ScenarioSettings,
    Waypoint,
)

__all__ = [
    "Action",
    "DroneSpec",
    "MannedAircraft",
    "NoFlyZone",
    "Scenario",
    "ScenarioError",
    "ScenarioIssue",
    "ScenarioSettings",
    "Waypoint",
    "load_scenario",
    "load_scenarios",
    "parse_scenario",
    "save_scenario",
    "scenario_to_json",
]
