"""The pure genetic algorithm (``aatc.tune.ga``): grid, elitism, selection,
crossover, mutation, reproducibility, and that it actually optimises."""

from __future__ import annotations

import numpy as np
import pytest

from aatc.tune.ga import (
    GENES,
    GRID,
    UNREACHED_COST,
    GAConfig,
    crossover,
    elite_indices,
    grid_points,
    initial_population,
    mutate,
    next_generation,
    run_cost,
    select_parents,
    selection_probabilities,
)


def _rows(a: np.ndarray) -> set[tuple[float, ...]]:
    return {tuple(r) for r in a.tolist()}


# --- cost ------------------------------------------------------------------------


def test_run_cost_is_energy_if_reached_else_the_penalty() -> None:
    assert run_cost([(True, 1234.5), (False, 99.0), (True, 10.0)]) == 1244.5 + UNREACHED_COST
    assert run_cost([]) == 0.0
    assert UNREACHED_COST == 100_000.0


# --- initial population ------------------------------------------------------------


def test_grid_is_the_2017_grid() -> None:
    g = grid_points()
    assert g.shape == (320, 4)
    assert len(_rows(g)) == 320
    for j, name in enumerate(GENES):
        assert sorted(set(g[:, j])) == list(GRID[name])
    assert GRID["attraction"] == (0.8, 0.9, 1.0, 1.1)
    assert GRID["repulsion"] == (100.0, 200.0, 300.0, 400.0, 500.0)
    assert GRID["return_gain"] == (0.1, 0.3, 0.5, 0.7)
    assert GRID["influence_m"] == (300.0, 400.0, 500.0, 600.0)


def test_initial_population_is_a_seeded_sample_of_the_grid() -> None:
    a = initial_population(240, np.random.default_rng(7))
    assert a.shape == (240, 4)
    assert len(_rows(a)) == 240  # no point twice
    assert _rows(a) <= _rows(grid_points())
    assert np.array_equal(a, initial_population(240, np.random.default_rng(7)))
    assert not np.array_equal(a, initial_population(240, np.random.default_rng(8)))
    # Every grid value of every gene is in the sample of 240 of the default seed.
    default = initial_population(240, np.random.default_rng(2017))
    for j, name in enumerate(GENES):
        assert set(default[:, j]) == set(GRID[name])


def test_initial_population_beyond_the_grid_adds_points_inside_its_box() -> None:
    assert _rows(initial_population(320, np.random.default_rng(0))) == _rows(grid_points())
    a = initial_population(400, np.random.default_rng(0))
    assert a.shape == (400, 4)
    assert _rows(a[:320]) == _rows(grid_points())
    extra = a[320:]
    g = grid_points()
    assert np.all(extra >= g.min(axis=0)) and np.all(extra <= g.max(axis=0))
    assert len(_rows(extra) - _rows(g)) == 80


# --- elitism -----------------------------------------------------------------------


def test_elites_are_the_cheapest_and_ties_go_to_the_lower_index() -> None:
    costs = np.array([5.0, 1.0, 3.0, 1.0, 2.0])
    assert elite_indices(costs, 3).tolist() == [1, 3, 4]


def test_next_generation_keeps_the_elites_unchanged_with_their_costs() -> None:
    rng = np.random.default_rng(1)
    pop = initial_population(20, rng)
    costs = rng.uniform(1e5, 2e5, 20)
    cfg = GAConfig(population=20, elites=4, mutation=0.05)
    new, known = next_generation(pop, costs, cfg, rng)
    order = np.argsort(costs)[:4]
    assert new.shape == (20, 4)
    assert np.array_equal(new[:4], pop[order])
    assert np.array_equal(known[:4], costs[order])
    assert np.all(np.isnan(known[4:]))
    # Children are new points (crossover and mutation moved them).
    assert not (_rows(new[4:]) & _rows(pop))


def test_elitism_never_loses_the_best_over_generations() -> None:
    # A smooth cost with its minimum inside the grid's box: the best cost of
    # each generation never rises, and the search improves on the grid.
    target = np.array([0.93, 260.0, 0.42, 450.0])
    scale = np.array([0.1, 100.0, 0.2, 100.0])

    def cost(p: np.ndarray) -> np.ndarray:
        return 1000.0 + 1000.0 * np.sum(((p - target) / scale) ** 2, axis=1)

    rng = np.random.default_rng(3)
    cfg = GAConfig(population=30, elites=3, mutation=0.05)
    pop = initial_population(30, rng)
    c = cost(pop)
    bests = [c.min()]
    for _ in range(25):
        pop, known = next_generation(pop, c, cfg, rng)
        fresh = cost(pop)
        assert np.allclose(known[:3], fresh[:3])  # the carried costs are the elites' own
        c = np.where(np.isnan(known), fresh, known)
        bests.append(c.min())
    assert np.all(np.diff(bests) <= 0)
    assert bests[-1] - 1000.0 < 0.1 * (bests[0] - 1000.0)  # most of the excess removed


def test_without_elites_every_place_is_a_child() -> None:
    rng = np.random.default_rng(2)
    pop = initial_population(10, rng)
    new, known = next_generation(pop, np.arange(1.0, 11.0), GAConfig(10, 0, 0.05), rng)
    assert new.shape == (10, 4) and np.all(np.isnan(known))


# --- selection ---------------------------------------------------------------------


def test_selection_is_in_proportion_to_one_over_cost() -> None:
    costs = np.array([1.0, 2.0, 4.0, 8.0])
    p = selection_probabilities(costs)
    assert np.allclose(p, np.array([8, 4, 2, 1]) / 15)
    pairs = select_parents(costs, 50_000, np.random.default_rng(11))
    assert pairs.shape == (50_000, 2)
    freq = np.bincount(pairs.ravel(), minlength=4) / pairs.size
    # 100,000 draws: the standard error of a frequency is below 0.0016.
    assert np.allclose(freq, p, atol=0.006)
    # With replacement: the same entity is drawn many times, and the two
    # parents of a pair are independent draws (so a pair may repeat one).
    assert (pairs[:, 0] == pairs[:, 1]).mean() == pytest.approx(np.sum(p**2), abs=0.01)


@pytest.mark.parametrize("bad", [[1.0, 0.0], [1.0, -2.0], [1.0, np.inf], [1.0, np.nan], []])
def test_selection_rejects_costs_it_cannot_weigh(bad: list[float]) -> None:
    with pytest.raises(ValueError):
        selection_probabilities(np.array(bad))


# --- crossover and mutation --------------------------------------------------------


def test_crossover_averages_each_gene_of_the_pair() -> None:
    pop = np.array([[1.0, 100.0, 0.1, 300.0], [0.8, 500.0, 0.7, 600.0], [2.0, 2.0, 2.0, 2.0]])
    kids = crossover(pop, np.array([[0, 1], [2, 2], [1, 2]]))
    assert np.allclose(kids[0], [0.9, 300.0, 0.4, 450.0])
    assert np.allclose(kids[1], pop[2])
    assert np.allclose(kids[2], [1.4, 251.0, 1.35, 301.0])


def test_mutation_is_gaussian_with_sd_proportional_to_the_value() -> None:
    n = 40_000
    genes = np.tile([1.0, 300.0, 0.5, 400.0], (n, 1))
    out = mutate(genes, 0.05, (0.0, 0.0, 0.0, 0.0), np.random.default_rng(5))
    rel = out / genes - 1.0  # N(0, 0.05^2) for every gene
    assert np.allclose(rel.mean(axis=0), 0.0, atol=0.002)
    assert np.allclose(rel.std(axis=0), 0.05, rtol=0.03)
    # Gaussian: about 68.3% within one sd, 95.4% within two.
    assert np.mean(np.abs(rel) < 0.05) == pytest.approx(0.683, abs=0.01)
    assert np.mean(np.abs(rel) < 0.10) == pytest.approx(0.954, abs=0.01)
    # Independent genes.
    assert abs(np.corrcoef(rel[:, 0], rel[:, 1])[0, 1]) < 0.03


def test_mutation_floors_at_the_lower_bound_and_zero_rate_is_identity() -> None:
    genes = np.tile([1.0, 300.0, 0.5, 400.0], (5000, 1))
    lower = (0.0, 0.0, 0.0, 13.0)
    out = mutate(genes, 1.5, lower, np.random.default_rng(6))
    assert np.all(out >= np.array(lower))
    assert np.any(out[:, 3] == 13.0)  # some were floored exactly there
    same = mutate(genes, 0.0, lower, np.random.default_rng(6))
    assert np.array_equal(same, genes)


# --- reproducibility and configuration ---------------------------------------------


def test_the_generator_state_alone_decides_the_next_generation() -> None:
    rng = np.random.default_rng(9)
    pop = initial_population(12, rng)
    costs = np.linspace(1e5, 3e5, 12)
    cfg = GAConfig(12, 2, 0.05)
    state = rng.bit_generator.state
    a, _ = next_generation(pop, costs, cfg, rng)
    again = np.random.Generator(np.random.PCG64())
    again.bit_generator.state = state
    b, _ = next_generation(pop, costs, cfg, again)
    assert np.array_equal(a, b)
    assert rng.bit_generator.state == again.bit_generator.state


@pytest.mark.parametrize(
    "kwargs",
    [
        {"population": 1},
        {"population": 10, "elites": 10},
        {"elites": -1},
        {"mutation": -0.1},
        {"mutation": float("nan")},
        {"lower": (0.0, 0.0)},
    ],
)
def test_bad_configurations_are_refused(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        GAConfig(**kwargs)


def test_the_defaults_are_the_2017_procedure() -> None:
    cfg = GAConfig()
    assert (cfg.population, cfg.elites, cfg.mutation) == (240, 10, 0.05)
