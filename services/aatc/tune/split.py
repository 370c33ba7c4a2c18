"""The train/validation split of the scenario suite (``scenarios/``).

The tuner fits the constants to the training scenarios and reports, every
generation, the cost of its best entity on the validation scenarios, which
it never saw: a tuned set that only got better on the training suite has
over-fitted.  Each kind of conflict in the suite has a scenario on both
sides (``docs/tuning.md`` gives the pairing); the validation side is about a
third of the suite and of its flying time.  A unit test checks that the two
lists partition ``scenarios/*.json``.
"""

from __future__ import annotations

__all__ = ["TRAIN", "VALIDATE"]

#: File names under ``scenarios/``: what the tuner fits.
TRAIN: tuple[str, ...] = (
    "converging_8way.json",
    "crossing.json",
    "demo.json",
    "great_london_beehive.json",
    "great_wall_of_imperial_college.json",
    "head_on.json",
    "manned_crossing.json",
    "overtaking.json",
    "queen_threat.json",
    "rogue_drone.json",
)

#: File names under ``scenarios/``: what the tuned set is judged on.
VALIDATE: tuple[str, ...] = (
    "imperial_tunnel.json",
    "london_real_airspace.json",
    "multi_drone_collision.json",
    "nightmare_of_hyde_park.json",
    "silent_drone.json",
    "unreachable_goal.json",
)
