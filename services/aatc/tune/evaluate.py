"""Evaluate entities (sets of APF constants) on a scenario suite, in parallel.

Each entity flies every scenario through the in-process bench
(``aatc.bench.inproc``) and gets the 2017 cost (``aatc.tune.ga.run_cost``).
With ``workers > 1`` a ``multiprocessing`` pool does the flying; each worker
builds the scenarios' environments once, in its initializer, because that
(the planning grid) is the costly part and it does not depend on the
constants.

Results are deterministic and independent of the worker count and of the
order in which workers finish: the bench has no randomness, every task
carries its entity's index, and results are stored by that index.

With a drone class (``aatc tune --drone-class NAME``) an entity is that
class's set: the drones of the class fly it, every other drone flies the
base book's set for its own class (the default set unless the base names
it), and the cost counts the drones of the class only.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from types import TracebackType
from typing import Any

import numpy as np

from aatc.bench.inproc import fly_inproc
from aatc.bench.sim import BenchConfig
from aatc.planning import GridError
from aatc.reactive.constants import APFConstants, ConstantsBook
from aatc.scenario.model import Scenario
from aatc.service.environment import Environment
from aatc.tune.ga import GENES, UNREACHED_COST, run_cost

__all__ = [
    "EntityResult",
    "Evaluator",
    "SuiteError",
    "constants_for",
    "counted_uids",
    "default_workers",
    "entity_book",
]

#: Progress callback: (entities done, entities asked).
Progress = Callable[[int, int], None]

#: The bench as the tuner runs it: no per-tick frames (the event log is not kept).
TUNE_BENCH = BenchConfig(record_frames=False)


def default_workers() -> int:
    """The cores this process may use (the affinity mask, not the machine's total)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def constants_for(genes: Sequence[float], base: APFConstants) -> APFConstants:
    """``base`` with the tuned fields (``GENES``) replaced by ``genes``."""
    values = {name: float(v) for name, v in zip(GENES, genes, strict=True)}
    return replace(base, **values)


def entity_book(
    genes: Sequence[float], base: ConstantsBook, drone_class: str | None = None
) -> ConstantsBook:
    """``base`` with the tuned set (class ``drone_class``'s, or the default) given ``genes``.

    A class the base does not hold starts from the base's default set.
    """
    return base.with_set(drone_class, constants_for(genes, base.for_class(drone_class)))


def counted_uids(scenario: Scenario, drone_class: str | None) -> frozenset[str]:
    """The drones whose costs count: those of ``drone_class``, or every drone for None."""
    return frozenset(
        d.uid for d in scenario.drones if drone_class is None or d.drone_class == drone_class
    )


@dataclass(frozen=True)
class EntityResult:
    """One entity's cost: the total and per scenario (suite order)."""

    cost: float
    scenario_costs: tuple[float, ...]
    #: The error text when a run raised (its scenario then costs as if no
    #: drone reached its goal), else None.
    error: str | None = None


class SuiteError(ValueError):
    """A scenario's environment cannot be built (e.g. its area is too large)."""


class _Suite:
    """Scenarios with their environments, built once; flies one entity over them."""

    def __init__(
        self,
        scenarios: Sequence[Scenario],
        base: ConstantsBook,
        config: BenchConfig,
        drone_class: str | None = None,
    ) -> None:
        self.scenarios = list(scenarios)
        self.drone_class = drone_class
        self.counted = [counted_uids(sc, drone_class) for sc in self.scenarios]
        self.envs = []
        for sc in self.scenarios:
            try:
                self.envs.append(Environment.from_scenario(sc))
            except GridError as exc:
                raise SuiteError(f"scenario {sc.name!r}: {exc}") from None
        self.base = base
        self.config = config

    def evaluate(self, genes: Sequence[float]) -> EntityResult:
        costs: list[float] = []
        error = None
        book = entity_book(genes, self.base, self.drone_class)
        for sc, env, counted in zip(self.scenarios, self.envs, self.counted, strict=True):
            try:
                report = fly_inproc(sc, book, self.config, env).report
                drones = [d for d in report["drones"] if d["uid"] in counted]
                costs.append(run_cost((d["reached"], d["energy_j"]) for d in drones))
            except Exception as exc:  # constants the simulation cannot fly are simply bad
                # An entity whose run raises reaches nothing on that scenario;
                # the tuner reports the error instead of losing the generation.
                costs.append(UNREACHED_COST * len(counted))
                error = error or f"{sc.name}: {type(exc).__name__}: {exc}"
        return EntityResult(float(sum(costs)), tuple(costs), error)


# The worker process's suite, built by the pool initializer, or why it could not be.
_WORKER_SUITE: _Suite | None = None
_WORKER_ERROR: str | None = None


def _init_worker(
    scenarios: Sequence[Scenario],
    base: ConstantsBook,
    config: BenchConfig,
    drone_class: str | None = None,
) -> None:
    global _WORKER_SUITE, _WORKER_ERROR
    # Ctrl-C reaches the whole process group: the parent stops the pool;
    # workers that took the KeyboardInterrupt too could hang it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        _WORKER_SUITE = _Suite(scenarios, base, config, drone_class)
    except Exception as exc:
        # A raising initializer makes multiprocessing.Pool respawn the worker
        # forever; keep the error and fail the first task with it instead.
        _WORKER_ERROR = f"{type(exc).__name__}: {exc}"


def _work(task: tuple[int, tuple[float, ...]]) -> tuple[int, EntityResult]:
    if _WORKER_SUITE is None:
        raise RuntimeError(f"tuning worker could not build its suite: {_WORKER_ERROR}")
    index, genes = task
    return index, _WORKER_SUITE.evaluate(genes)


def _context() -> Any:
    # fork starts a worker in milliseconds with the parent's imports (spawn
    # re-imports numpy, scipy, shapely and numba: seconds per worker); results
    # do not depend on the start method.
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("fork" if "fork" in methods else "spawn")


class Evaluator:
    """Costs of entities on one suite, on ``workers`` processes (1: this process).

    Use as a context manager, or call :meth:`close`, to stop the workers.
    """

    def __init__(
        self,
        scenarios: Sequence[Scenario],
        base: APFConstants | ConstantsBook | None = None,
        workers: int = 1,
        config: BenchConfig = TUNE_BENCH,
        drone_class: str | None = None,
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        if not scenarios:
            raise ValueError("the suite has no scenarios")
        self.scenarios = list(scenarios)
        self.base = ConstantsBook.of(base)
        self.drone_class = drone_class
        self.workers = workers
        # Built here whatever the worker count: with one worker this process
        # flies; with more, a scenario whose environment cannot be built fails
        # here, with its own exception, before any worker starts.
        self._local = _Suite(self.scenarios, self.base, config, drone_class)
        self._pool: Any = None
        if workers > 1:
            self._pool = _context().Pool(
                workers,
                initializer=_init_worker,
                initargs=(self.scenarios, self.base, config, drone_class),
            )

    def evaluate(self, genes: np.ndarray, progress: Progress | None = None) -> list[EntityResult]:
        """One result per row of ``genes`` (shape (n, len(GENES))), in row order."""
        genes = np.atleast_2d(np.asarray(genes, dtype=float))
        tasks = [(i, tuple(float(v) for v in row)) for i, row in enumerate(genes)]
        results: list[EntityResult | None] = [None] * len(tasks)
        if progress:
            progress(0, len(tasks))
        if self._pool is None:
            stream: Any = (_local_work(self._local, t) for t in tasks)
        else:
            # chunksize 1: entities take about the same time, and the progress
            # bar moves with each one rather than in lumps.
            stream = self._pool.imap_unordered(_work, tasks, chunksize=1)
        for done, (i, result) in enumerate(stream, start=1):
            results[i] = result
            if progress:
                progress(done, len(tasks))
        assert all(r is not None for r in results)
        return results  # type: ignore[return-value]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _local_work(suite: _Suite, task: tuple[int, tuple[float, ...]]) -> tuple[int, EntityResult]:
    index, genes = task
    return index, suite.evaluate(genes)
