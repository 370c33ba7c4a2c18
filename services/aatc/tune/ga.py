"""The 2017 genetic algorithm over the reactive layer's four APF constants.

Pure: arrays in, arrays out, all randomness from the ``numpy.random.Generator``
the caller passes (so a checkpoint of its state makes a resumed run continue
exactly where it stopped).  Evaluating an entity (flying the scenarios) is
``aatc.tune.evaluate``; the loop, checkpoints and outputs are
``aatc.tune.runner``.

An *entity* is one row of genes, in the order of :data:`GENES`: attraction,
repulsion, return gain and influence distance (``APFConstants`` fields).  One
generation, as the 2017 team ran it (``docs/tuning.md``):

1. every entity is evaluated: cost = sum over scenarios and drones of the
   drone's energy (J) if it reached its goal, else :data:`UNREACHED_COST`;
2. the ``elites`` cheapest entities go on unchanged (elitism);
3. the other ``population - elites`` places are children: each has two
   parents drawn from the whole evaluated population with probability in
   proportion to 1/cost, with replacement (so the draws are already a random
   pairing), and is the parents' average, gene by gene (crossover);
4. each gene of each child is mutated by a Gaussian of standard deviation
   ``mutation x value`` and floored at the gene's lower bound (so that, e.g.,
   a large mutation rate cannot produce a negative gain).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "GENES",
    "GRID",
    "UNREACHED_COST",
    "GAConfig",
    "crossover",
    "elite_indices",
    "grid_points",
    "initial_population",
    "mutate",
    "next_generation",
    "run_cost",
    "select_parents",
    "selection_probabilities",
]

#: The tuned ``APFConstants`` fields, in gene order.
GENES: tuple[str, ...] = ("attraction", "repulsion", "return_gain", "influence_m")

#: The 2017 initial grid, per gene: attraction 0.8-1.1 step 0.1, repulsion
#: 100-500 step 100, return 0.1-0.7 step 0.2, influence 300-600 m step 100.
#: Written out rather than ``np.arange``-ed so that the values are exactly
#: these decimals (arange's 0.8 + 3 * 0.1 is 1.1000000000000003).
GRID: dict[str, tuple[float, ...]] = {
    "attraction": (0.8, 0.9, 1.0, 1.1),
    "repulsion": (100.0, 200.0, 300.0, 400.0, 500.0),
    "return_gain": (0.1, 0.3, 0.5, 0.7),
    "influence_m": (300.0, 400.0, 500.0, 600.0),
}

#: Cost of a drone that did not reach its goal (the 2017 value; a drone that
#: reaches its goal costs its energy, a few tens of kJ on the suite).
UNREACHED_COST = 100_000.0


@dataclass(frozen=True)
class GAConfig:
    """The algorithm's sizes (the defaults are the 2017 procedure)."""

    population: int = 240
    elites: int = 10
    #: Mutation standard deviation as a fraction of the gene's value.
    mutation: float = 0.05
    #: Lowest value per gene (mutation floors children there); the runner
    #: derives it from the constants' validity rules.
    lower: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.population < 2:
            raise ValueError(f"population must be at least 2, got {self.population}")
        if not 0 <= self.elites < self.population:
            raise ValueError(
                f"elites must be at least 0 and below the population ({self.population}), "
                f"got {self.elites}"
            )
        if not (np.isfinite(self.mutation) and self.mutation >= 0):
            raise ValueError(f"mutation must be finite and >= 0, got {self.mutation}")
        if len(self.lower) != len(GENES):
            raise ValueError(f"lower needs one bound per gene ({len(GENES)}), got {self.lower}")


def run_cost(drones: Iterable[tuple[bool, float]]) -> float:
    """The 2017 cost of one scenario run: ``(reached, energy_j)`` per drone."""
    return float(sum(energy if reached else UNREACHED_COST for reached, energy in drones))


def grid_points() -> np.ndarray:
    """All 320 points of the 2017 grid, shape (320, 4), in lexicographic gene order."""
    return np.array(list(itertools.product(*(GRID[g] for g in GENES))), dtype=float)


def initial_population(size: int, rng: np.random.Generator) -> np.ndarray:
    """``size`` entities from the 2017 grid.

    Up to the grid's 320 points: a uniform sample without replacement (the
    2017 population of 240 could not hold the whole grid; a sample covers
    it evenly in expectation and the seed makes it reproducible), kept in grid
    order.  Beyond 320: the whole grid plus points drawn uniformly from the
    grid's bounding box, since repeating a grid point would only repeat a
    deterministic evaluation.
    """
    if size < 1:
        raise ValueError(f"population must be at least 1, got {size}")
    grid = grid_points()
    if size <= len(grid):
        return grid[np.sort(rng.choice(len(grid), size=size, replace=False))]
    lo, hi = grid.min(axis=0), grid.max(axis=0)
    extra = rng.uniform(lo, hi, size=(size - len(grid), len(GENES)))
    return np.vstack([grid, extra])


def _check_costs(costs: np.ndarray) -> np.ndarray:
    costs = np.asarray(costs, dtype=float)
    if costs.ndim != 1 or not len(costs):
        raise ValueError("costs must be a non-empty vector")
    if not np.all(np.isfinite(costs)) or np.any(costs <= 0):
        raise ValueError("every cost must be finite and > 0 (selection weighs by 1/cost)")
    return costs


def elite_indices(costs: np.ndarray, elites: int) -> np.ndarray:
    """Indices of the ``elites`` cheapest entities, cheapest first.

    A stable sort, so that ties go to the lower index: the result depends only
    on the costs, never on sort internals.
    """
    return np.argsort(_check_costs(costs), kind="stable")[:elites]


def selection_probabilities(costs: np.ndarray) -> np.ndarray:
    """Each entity's chance of being drawn as a parent: in proportion to 1/cost."""
    w = 1.0 / _check_costs(costs)
    return w / w.sum()


def select_parents(costs: np.ndarray, children: int, rng: np.random.Generator) -> np.ndarray:
    """Parent index pairs, shape (children, 2), drawn with replacement by 1/cost.

    Every draw is independent, so consecutive draws paired up are the random
    pairing of a sample drawn with replacement.
    """
    p = selection_probabilities(costs)
    return rng.choice(len(p), size=(children, 2), replace=True, p=p)


def crossover(population: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """One child per pair: the two parents' average, gene by gene."""
    return 0.5 * (population[pairs[:, 0]] + population[pairs[:, 1]])


def mutate(
    genes: np.ndarray, mutation: float, lower: Sequence[float], rng: np.random.Generator
) -> np.ndarray:
    """Add N(0, (mutation x value)^2) to each gene, then floor it at ``lower``."""
    noisy = genes + rng.standard_normal(genes.shape) * (mutation * np.abs(genes))
    return np.maximum(noisy, np.asarray(lower, dtype=float))


def next_generation(
    population: np.ndarray, costs: np.ndarray, config: GAConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Breed the next generation from an evaluated one.

    Returns ``(population, known_costs)``: the elites first (cheapest first),
    then the children; ``known_costs`` holds the elites' costs (an elite is
    unchanged and the bench is deterministic, so it need not fly again) and
    NaN for every child.
    """
    population = np.asarray(population, dtype=float)
    costs = _check_costs(costs)
    if population.shape != (len(costs), len(GENES)):
        raise ValueError(
            f"population shape {population.shape} does not match {len(costs)} costs "
            f"x {len(GENES)} genes"
        )
    elite = elite_indices(costs, config.elites)
    n_children = config.population - len(elite)
    # Draw order is part of the reproducibility contract: parents, then noise.
    pairs = select_parents(costs, n_children, rng)
    children = mutate(crossover(population, pairs), config.mutation, config.lower, rng)
    new = np.vstack([population[elite], children])
    known = np.concatenate([costs[elite], np.full(n_children, np.nan)])
    return new, known
