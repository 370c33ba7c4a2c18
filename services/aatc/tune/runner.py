"""The tuning run: generations of ``aatc.tune.ga`` over ``aatc.tune.evaluate``.

This is where the tuner touches files.  Its outputs, all in one directory:

* ``checkpoint.json`` after every generation: the settings, the evaluated
  generation (genes and costs), the random generator's state and the history,
  so that ``--resume`` breeds the next generation exactly as an uninterrupted
  run would have;
* ``best_constants.json``: the cheapest entity's constants as a complete
  ``APFConstants`` file (``aatc run --constants FILE`` loads it); with a
  drone class, a constants book (``ConstantsBook``): the base's default set
  and classes, with the tuned class's set;
* ``history.json`` and ``history.png``: per generation the best and mean
  training cost and the validation cost of the best entity, beside the
  baseline (the untuned constants) on both suites.

Every expected failure (no file matches a pattern, an invalid scenario, a
corrupt checkpoint, a resume with other settings) raises :class:`TuneError`
with a message meant for the user.
"""

from __future__ import annotations

import glob
import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from aatc.reactive.constants import APFConstants, ConstantsBook, ConstantsError
from aatc.scenario.io import ScenarioError, load_scenarios, scenario_to_json
from aatc.scenario.model import Scenario
from aatc.tune.evaluate import (
    EntityResult,
    Evaluator,
    Progress,
    SuiteError,
    constants_for,
    counted_uids,
)
from aatc.tune.ga import GENES, GAConfig, grid_points, initial_population, next_generation

__all__ = [
    "CHECKPOINT",
    "TuneError",
    "TuneResult",
    "TuneSettings",
    "load_suite",
    "run_tuning",
]

CHECKPOINT = "checkpoint.json"
BEST = "best_constants.json"
HISTORY = "history.json"
PLOT = "history.png"
_FORMAT = "aatc-tune-checkpoint"
_VERSION = 1
#: Lowest influence distance beyond the repulsion's safe distance: the
#: constants require influence > d_safe, and a mutation must not break that.
INFLUENCE_CLEARANCE_M = 1.0


class TuneError(ValueError):
    """Bad input to the tuner; the message is for the user."""


@dataclass(frozen=True)
class SuiteEntry:
    """A scenario of a suite, identified by name and the digest of its content."""

    path: str
    name: str
    sha256: str


@dataclass(frozen=True)
class Suite:
    scenarios: tuple[Scenario, ...]
    entries: tuple[SuiteEntry, ...]


def _digest(sc: Scenario) -> str:
    text = json.dumps(scenario_to_json(sc), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def load_suite(patterns: Sequence[str], option: str) -> Suite:
    """Scenarios from files matching ``patterns`` (globs or paths), sorted by path.

    Each pattern must match at least one file; a file matched twice counts once.
    """
    paths: list[Path] = []
    seen: set[Path] = set()
    for pattern in patterns:
        matches = sorted(glob.glob(pattern, recursive=True))
        if not matches:
            raise TuneError(f"{option}: no file matches {pattern!r}")
        for m in matches:
            key = Path(m).resolve()
            if key not in seen and Path(m).is_file():
                seen.add(key)
                paths.append(Path(m))
    if not paths:
        raise TuneError(f"{option}: {' '.join(patterns)} match(es) no file")
    scenarios: list[Scenario] = []
    entries: list[SuiteEntry] = []
    errors: list[str] = []
    for path in sorted(paths):
        try:
            found = load_scenarios(path)
        except ScenarioError as exc:
            errors.append(str(exc))
            continue
        for sc in found:
            scenarios.append(sc)
            entries.append(SuiteEntry(str(path), sc.name, _digest(sc)))
    if errors:
        raise TuneError(f"{option}: invalid scenario(s):\n" + "\n".join(errors))
    names = [e.name for e in entries]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise TuneError(f"{option}: scenario name(s) used twice: {', '.join(dup)}")
    return Suite(tuple(scenarios), tuple(entries))


@dataclass(frozen=True)
class TuneSettings:
    """Everything that determines the run's results, except how many generations."""

    population: int = 240
    elites: int = 10
    mutation: float = 0.05
    seed: int = 2017

    def ga_config(self, base: APFConstants) -> GAConfig:
        lower = tuple(
            base.safe_distance_m + INFLUENCE_CLEARANCE_M if g == "influence_m" else 0.0
            for g in GENES
        )
        return GAConfig(self.population, self.elites, self.mutation, lower)


@dataclass
class TuneResult:
    #: The tuned set (the drone class's, with ``--drone-class``).
    best: APFConstants
    best_cost: float
    best_validation_cost: float
    baseline: dict[str, float]
    history: list[dict[str, Any]]
    out_dir: Path
    #: What ``best_constants.json`` holds: the base book with the tuned set in it.
    book: ConstantsBook | None = None
    drone_class: str | None = None


#: Called with each finished generation's history entry (and its wall time).
Report = Callable[[dict[str, Any], float], None]


def run_tuning(
    train: Suite,
    validate: Suite,
    settings: TuneSettings,
    generations: int,
    out_dir: str | os.PathLike[str],
    *,
    base: APFConstants | ConstantsBook | None = None,
    workers: int = 1,
    resume: bool = False,
    progress_for: Callable[[int], Progress] | None = None,
    report: Report | None = None,
    drone_class: str | None = None,
) -> TuneResult:
    """Run (or, with ``resume``, continue) the tuning up to ``generations`` generations.

    Generation 1 is the initial grid population; each later one is bred from
    the one before.  ``progress_for(g)`` gives the progress callback of
    generation ``g``'s evaluation (from 1).  With ``drone_class`` the tuned
    set is that class's (starting from the base's set for it, or its default
    set): only that class's drones fly the entities, and only they are costed.
    """
    if generations < 1:
        raise TuneError(f"--generations must be at least 1, got {generations}")
    if workers < 1:
        raise TuneError(f"--workers must be at least 1, got {workers}")
    if settings.seed < 0:
        raise TuneError(f"--seed must be >= 0, got {settings.seed}")
    book = ConstantsBook.of(base)
    # ``base`` is from here on the set being tuned; ``book`` holds all the others.
    base = book.for_class(drone_class)
    try:
        config = settings.ga_config(base)
    except ValueError as exc:
        raise TuneError(str(exc)) from None
    _check_grid_valid(base)
    _check_disjoint(train, validate)
    if drone_class is not None:
        _check_class_flies(drone_class, train, "--train")
        _check_class_flies(drone_class, validate, "--validate")
    out = Path(out_dir)
    ckpt_path = out / CHECKPOINT
    identity = _identity(settings, book, train, validate, drone_class)

    if resume:
        ckpt = _load_checkpoint(ckpt_path)
        _check_same(ckpt["settings"], identity)
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = ckpt["rng_state"]
        population = np.array(ckpt["population"], dtype=float)
        costs = np.array(ckpt["costs"], dtype=float)
        history: list[dict[str, Any]] = ckpt["history"]
        wall: list[float] = ckpt["wall_s"]
        baseline: dict[str, float] = ckpt["baseline"]
        done = len(history)
    else:
        if ckpt_path.exists():
            raise TuneError(
                f"{ckpt_path} exists: pass --resume to continue that run, or choose another --out"
            )
        out.mkdir(parents=True, exist_ok=True)
        rng = np.random.default_rng(settings.seed)
        population = initial_population(settings.population, rng)
        costs = np.full(len(population), np.nan)
        history, wall, baseline, done = [], [], {}, 0

    if done >= generations:  # nothing left to run: refresh the outputs from the checkpoint
        _write_outputs(out, book, drone_class, history, wall, baseline)
        return _result(history, baseline, book, drone_class, out)
    base_genes = np.array([[getattr(base, g) for g in GENES]])
    validation_cache = {_key(h["best"]): h["validation_cost"] for h in history}
    try:
        validator = Evaluator(validate.scenarios, book, workers=1, drone_class=drone_class)
        trainer = Evaluator(train.scenarios, book, workers, drone_class=drone_class)
    except SuiteError as exc:
        raise TuneError(str(exc)) from None
    with trainer:
        if not baseline:
            baseline = {
                "train_cost": trainer.evaluate(base_genes)[0].cost,
                "validation_cost": validator.evaluate(base_genes)[0].cost,
            }
        if resume:
            _check_reproduces(trainer, population, costs)
        for g in range(done, generations):
            t0 = time.perf_counter()
            if g > 0:
                population, costs = next_generation(population, costs, config, rng)
            todo = np.nonzero(np.isnan(costs))[0]
            progress = progress_for(g + 1) if progress_for else None
            results = trainer.evaluate(population[todo], progress) if len(todo) else []
            costs = costs.copy()
            costs[todo] = [r.cost for r in results]
            best_i = int(np.argmin(costs))  # the first of equal costs, as in elitism
            best = population[best_i]
            key = _key(_genes_dict(best))
            if key not in validation_cache:
                validation_cache[key] = validator.evaluate(best[None, :])[0].cost
            entry = {
                "generation": g + 1,
                "best_cost": float(costs[best_i]),
                "mean_cost": float(np.mean(costs)),
                "validation_cost": validation_cache[key],
                "best": _genes_dict(best),
                "evaluated": len(todo),
                "failed": _failures(results),
            }
            history.append(entry)
            wall.append(round(time.perf_counter() - t0, 3))
            _save_checkpoint(ckpt_path, identity, population, costs, rng, history, wall, baseline)
            _write_outputs(out, book, drone_class, history, wall, baseline)
            if report:
                report(entry, wall[-1])
    return _result(history, baseline, book, drone_class, out)


def _result(
    history: list[dict[str, Any]],
    baseline: dict[str, float],
    book: ConstantsBook,
    drone_class: str | None,
    out: Path,
) -> TuneResult:
    top = _overall_best(history)
    best = _constants(top["best"], book.for_class(drone_class))
    return TuneResult(
        best=best,
        best_cost=top["best_cost"],
        best_validation_cost=top["validation_cost"],
        baseline=baseline,
        history=history,
        out_dir=out,
        book=book.with_set(drone_class, best),
        drone_class=drone_class,
    )


# --- helpers -------------------------------------------------------------------


def _check_disjoint(train: Suite, validate: Suite) -> None:
    # Judging the result on a scenario it was tuned on would hide over-fitting.
    names = {e.name for e in train.entries} & {e.name for e in validate.entries}
    digests = {e.sha256 for e in train.entries} & {e.sha256 for e in validate.entries}
    both = sorted(names | {e.name for e in validate.entries if e.sha256 in digests})
    if both:
        raise TuneError(
            f"scenario(s) in both --train and --validate: {', '.join(both)} "
            "(validation must use scenarios the tuning did not see)"
        )


def _check_class_flies(drone_class: str, suite: Suite, option: str) -> None:
    # A suite without the class's drones would cost every entity 0 on it.
    if not any(counted_uids(sc, drone_class) for sc in suite.scenarios):
        raise TuneError(
            f"{option}: no drone of class {drone_class!r} (the scenarios' droneClass) "
            "in these scenarios: nothing to tune the class's constants on"
        )


def _check_reproduces(trainer: Evaluator, population: np.ndarray, costs: np.ndarray) -> None:
    """Fly the checkpoint's best entity again: its cost must be the recorded one.

    Elites carry their costs from generation to generation, so a run resumed
    with a bench or service that flies differently (the code changed since
    the checkpoint) would compare costs of two different simulations.
    """
    i = int(np.argmin(costs))
    again = trainer.evaluate(population[i][None, :])[0].cost
    if again != costs[i]:
        raise TuneError(
            f"--resume: the checkpoint's best entity now costs {again!r}, not the recorded "
            f"{costs[i]!r}: the simulation changed since the checkpoint was written "
            "(start a new run in another --out)"
        )


def _check_grid_valid(base: APFConstants) -> None:
    # The untuned constants must admit every grid point (e.g. a safe distance
    # beyond the grid's smallest influence would make part of it unflyable).
    grid = grid_points()
    for corner in (grid.min(axis=0), grid.max(axis=0)):
        try:
            constants_for(corner, base).validate()
        except ConstantsError as exc:
            raise TuneError(f"--constants: the initial grid is invalid with them: {exc}") from None


def _genes_dict(genes: np.ndarray) -> dict[str, float]:
    return {g: float(v) for g, v in zip(GENES, genes, strict=True)}


def _key(genes: dict[str, float]) -> tuple[float, ...]:
    return tuple(float(genes[g]) for g in GENES)


def _constants(genes: dict[str, float], base: APFConstants) -> APFConstants:
    return constants_for(_key(genes), base).validate()


def _failures(results: Sequence[EntityResult]) -> list[str]:
    # Only the first few texts: one bad region of the space fails many alike.
    return [r.error for r in results if r.error][:5]


def _overall_best(history: list[dict[str, Any]]) -> dict[str, Any]:
    # With elites >= 1 the last generation's best is the best ever; with 0 it
    # may not be, and the output is the best entity seen.
    return min(history, key=lambda h: h["best_cost"])


def _identity(
    settings: TuneSettings,
    book: ConstantsBook,
    train: Suite,
    validate: Suite,
    drone_class: str | None,
) -> dict[str, Any]:
    return {
        **asdict(settings),
        "genes": list(GENES),
        "base_constants": book.to_dict(),
        "drone_class": drone_class,
        "train": [asdict(e) for e in train.entries],
        "validate": [asdict(e) for e in validate.entries],
    }


def _check_same(saved: dict[str, Any], now: dict[str, Any]) -> None:
    diffs = []
    for k in now:
        if k in ("train", "validate"):
            # The same scenarios, wherever the files are now.
            a = [(e["name"], e["sha256"]) for e in saved.get(k, [])]
            b = [(e["name"], e["sha256"]) for e in now[k]]
            if a != b:
                diffs.append(f"--{k} scenarios differ ({len(a)} then, {len(b)} now, or content)")
        elif saved.get(k) != now[k]:
            diffs.append(f"{k}: {saved.get(k)!r} in the checkpoint, {now[k]!r} now")
    if diffs:
        raise TuneError("--resume with other settings than the checkpoint's: " + "; ".join(diffs))


def _atomic_json(path: Path, doc: Any, indent: int | None = 1) -> None:
    # Write then rename: an interrupted run never leaves a half-written file.
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=indent, allow_nan=False)
        fh.write("\n")
    os.replace(tmp, path)


def _save_checkpoint(
    path: Path,
    identity: dict[str, Any],
    population: np.ndarray,
    costs: np.ndarray,
    rng: np.random.Generator,
    history: list[dict[str, Any]],
    wall: list[float],
    baseline: dict[str, float],
) -> None:
    # Python's json writes floats as their shortest repr, which reads back
    # bit for bit: the resumed run breeds from exactly these numbers.
    _atomic_json(
        path,
        {
            "format": _FORMAT,
            "version": _VERSION,
            "settings": identity,
            "population": population.tolist(),
            "costs": costs.tolist(),
            "rng_state": rng.bit_generator.state,
            "history": history,
            "wall_s": wall,
            "baseline": baseline,
        },
    )


def _load_checkpoint(path: Path) -> dict[str, Any]:
    """Read and check a checkpoint; any defect is a TuneError naming it."""

    def bad(what: str) -> TuneError:
        return TuneError(f"{path}: corrupt checkpoint: {what}")

    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except FileNotFoundError:
        raise TuneError(f"--resume: no checkpoint {path} (run without --resume first)") from None
    except OSError as exc:
        raise TuneError(f"{path}: cannot read: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise bad(f"invalid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != _FORMAT:
        raise bad(f"not a tuning checkpoint (format is not {_FORMAT!r})")
    if doc.get("version") != _VERSION:
        raise bad(f"version {doc.get('version')!r}, this aatc reads {_VERSION}")
    for key, kind in (
        ("settings", dict),
        ("population", list),
        ("costs", list),
        ("rng_state", dict),
        ("history", list),
        ("wall_s", list),
        ("baseline", dict),
    ):
        if not isinstance(doc.get(key), kind):
            raise bad(f"{key!r} missing or not a {kind.__name__}")
    try:
        pop = np.array(doc["population"], dtype=float)
        costs = np.array(doc["costs"], dtype=float)
    except (TypeError, ValueError):
        raise bad("population or costs hold non-numbers") from None
    n = doc["settings"].get("population")
    if pop.shape != (n, len(GENES)) or costs.shape != (n,):
        raise bad(f"population/costs shapes {pop.shape}/{costs.shape} for population {n!r}")
    if not (np.all(np.isfinite(pop)) and np.all(np.isfinite(costs)) and np.all(costs > 0)):
        raise bad("population or costs hold non-finite or non-positive values")
    if not doc["history"]:
        raise bad("empty history")
    for i, h in enumerate(doc["history"]):
        if not isinstance(h, dict) or h.get("generation") != i + 1:
            raise bad(f"history[{i}] is not generation {i + 1}")
        try:
            for k in ("best_cost", "mean_cost", "validation_cost"):
                if not math.isfinite(float(h[k])):
                    raise ValueError(k)
            _key(h["best"])
        except (KeyError, TypeError, ValueError):
            raise bad(f"history[{i}] lacks a finite cost or the best genes") from None
    if len(doc["wall_s"]) != len(doc["history"]):
        raise bad("wall_s and history lengths differ")
    if not {"train_cost", "validation_cost"} <= set(doc["baseline"]):
        raise bad("baseline lacks train_cost or validation_cost")
    try:
        np.random.Generator(np.random.PCG64()).bit_generator.state = doc["rng_state"]
    except (TypeError, ValueError, KeyError) as exc:
        raise bad(f"rng_state: {exc}") from None
    return doc


def _write_outputs(
    out: Path,
    book: ConstantsBook,
    drone_class: str | None,
    history: list[dict[str, Any]],
    wall: list[float],
    baseline: dict[str, float],
) -> None:
    top = _overall_best(history)
    best = _constants(top["best"], book.for_class(drone_class))
    tmp = out / (BEST + ".tmp")
    # One set as before without classes; a book (default + classes) with them.
    book.with_set(drone_class, best).save(tmp)
    os.replace(tmp, out / BEST)
    _atomic_json(
        out / HISTORY,
        {
            "genes": list(GENES),
            "drone_class": drone_class,
            "baseline": baseline,
            "best": {**top["best"], "generation": top["generation"]},
            "generations": history,
            "generation_wall_s": wall,
        },
    )
    _plot(out / PLOT, history, baseline)


def _plot(path: Path, history: list[dict[str, Any]], baseline: dict[str, float]) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    gens = [h["generation"] for h in history]
    fig = Figure(figsize=(7, 6), dpi=110)
    FigureCanvasAgg(fig)
    # Two panels: the suites differ in size, so their costs differ in scale.
    train_ax, val_ax = fig.subplots(2, 1, sharex=True)
    train_ax.plot(gens, [h["mean_cost"] for h in history], "o-", color="tab:gray", label="mean")
    train_ax.plot(gens, [h["best_cost"] for h in history], "o-", color="tab:blue", label="best")
    train_ax.axhline(baseline["train_cost"], color="k", ls=":", label="untuned constants")
    train_ax.set_title("training suite: cost per generation")
    val_ax.plot(
        gens,
        [h["validation_cost"] for h in history],
        "s-",
        color="tab:orange",
        label="best training entity",
    )
    val_ax.axhline(baseline["validation_cost"], color="k", ls=":", label="untuned constants")
    val_ax.set_title("validation suite")
    val_ax.set_xlabel("generation")
    val_ax.xaxis.get_major_locator().set_params(integer=True)
    for ax in (train_ax, val_ax):
        ax.set_ylabel("cost (J)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("aatc tune (cost: energy, or 100,000 per drone not at its goal)", fontsize=9)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, format="png")
    os.replace(tmp, path)
