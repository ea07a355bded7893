"""Studies: a grid of training runs on identical data, evaluated by the harness, kept as data.

A study (`tasks/studies/<name>.yaml`) names a recipe, the datasets every run trains on (task,
quality, episodes, collection seed), the evaluation (tasks, episodes per task) and its runs: a
name, recipe overrides and training seeds. `generalist study run NAME` trains and evaluates every
run x seed that has no result yet, so an interrupted study continues where it stopped (each run
also resumes from its own checkpoints). Every finished run leaves one small JSON file,
`results/<study>/<run>-seed<N>.json` (the resolved recipe, the data sizes, the training steps and
wall time, the harness summary per task), committed with the project; `generalist study render`
rewrites the README's tables from those files, so every number there can be traced to a file.

A table cell is the mean over seeds of the per-seed value with a 95% confidence interval: Student
t over the seeds when there are two or more, Wilson over the episodes for a single seed (the
harness's bootstrap for a normalised score). A study's `table` is `success` (BabyAI success
rates per run, the default) or `scores` (normalised scores; with `multi_task: RUN` or a list of
runs, each against the single-task `pdit` and `dt` runs of its network that trained as many steps
as it gives their task, per task and per domain).
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import checks
from ._specs import named_spec_file
from .errors import InvalidValueError, MissingFileError, UnknownNameError
from .io import atomic_write_text

logger = logging.getLogger(__name__)

#: Student t's 0.975 quantile for 1..10 degrees of freedom; beyond, its Cornish-Fisher expansion.
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228)
_Z975 = 1.959964


def t_quantile(dof: int) -> float:
    """The 0.975 quantile of Student's t with `dof` degrees of freedom (two-sided 95%)."""
    if dof < 1:
        raise ValueError("a t interval needs at least one degree of freedom (two values)")
    if dof <= len(_T975):
        return _T975[dof - 1]
    z = _Z975
    return z + (z ** 3 + z) / (4 * dof) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * dof ** 2)


def wilson_interval(successes: int, trials: int) -> tuple[float, float]:
    """95% Wilson score interval of a success rate (sound at 0 and 1, unlike the normal one)."""
    if trials < 1:
        raise ValueError("a success interval needs at least one episode")
    p, z2 = successes / trials, _Z975 ** 2
    centre = (p + z2 / (2 * trials)) / (1 + z2 / trials)
    half = _Z975 * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials ** 2)) / (1 + z2 / trials)
    return max(0.0, centre - half), min(1.0, centre + half)


def mean_interval(values: Sequence[float], low: float | None = None, high: float | None = None) -> tuple[float, float, float]:
    """Mean and 95% Student t interval over independent runs (seeds), clipped to [low, high]."""
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, mean, mean
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = t_quantile(n - 1) * sd / math.sqrt(n)
    lo, hi = mean - half, mean + half
    return mean, lo if low is None else max(low, lo), hi if high is None else min(high, hi)


# --------------------------------------------------------------------------------------------
# The study file
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DataSpec:
    """One dataset every run trains on: collected once, with this seed, then only checked. Its
    size is a number of episodes (BabyAI's bot data) or of steps (MuJoCo and Atari rollouts, whole
    episodes until the count is reached), exactly one of the two.

    A `medium-replay` buffer's size is an outcome, not a request: the SAC run stops at its first
    evaluation at the medium target. Its `steps` is where that run stopped, and `train_steps` /
    `eval_every` are the run's budget and evaluation interval, which a fresh collection needs to
    stop at the same point (docs/data.md gives each body's).

    `epsilon` (Atari only) is the behaviour policy's epsilon-greedy noise when not its quality's
    default (`generalist.data.collect.ATARI_EPSILON`): noise makes the expert miss a serve or a
    ball now and then, so the data shows how it recovers, states its own play never reaches.

    `model_run` (BabyAI `handover` only) names the study's run whose seed-0 model plays before
    the bot takes over (generalist.data.handover), `handover_steps` the most steps it plays: that
    run must be trained first."""

    task: str
    quality: str
    episodes: int | None = None
    steps: int | None = None
    seed: int = 0
    train_steps: int | None = None
    eval_every: int | None = None
    epsilon: float | None = None
    model_run: str | None = None
    handover_steps: int | None = None

    def size(self) -> str:
        return f"{self.episodes} episodes" if self.episodes is not None else f"{self.steps} steps"

    def matches(self, card: dict[str, Any]) -> bool:
        """Whether a data card records this collection (its seed, the size asked for and, where
        the study gives one, the expert's epsilon)."""
        if card["seed"] != self.seed:
            return False
        if self.epsilon is not None and card_epsilon(card) != self.epsilon:
            return False
        if self.model_run is not None and card["source"].get("model_steps") != self.handover_steps:
            return False
        if self.episodes is not None:
            return card["episodes"] == self.episodes
        sizes = card.get("sizes", {})
        return sizes.get("unit") == "steps" and sizes.get("requested") == self.steps


def _data_spec(raw: dict[str, Any], where: str) -> DataSpec:
    task = _require(raw, "task", str, f"{where} data")
    sized = [key for key in ("episodes", "steps") if key in raw]
    if len(sized) != 1:
        raise InvalidValueError(f"{where} data {task}: give exactly one of 'episodes' and 'steps', got {sized or 'neither'}")
    size = _require(raw, sized[0], int, f"{where} data {task}")
    quality = _require(raw, "quality", str, f"{where} data {task}")
    training = {key: _require(raw, key, int, f"{where} data {task}") for key in ("train_steps", "eval_every") if key in raw}
    if quality == "medium-replay":
        if sized != ["steps"] or "train_steps" not in training:
            raise InvalidValueError(f"{where} data {task} medium-replay: give 'steps' (where the SAC run reached "
                                    "medium) and 'train_steps' (its budget; 'eval_every' too if not the default)")
    elif training:
        raise InvalidValueError(f"{where} data {task} {quality}: {sorted(training)} only size a medium-replay buffer")
    noise = {}
    if "epsilon" in raw:
        epsilon = raw["epsilon"]
        if not task.startswith("atari/") or quality == "random":
            raise InvalidValueError(f"{where} data {task} {quality}: 'epsilon' is the noise of an Atari behaviour "
                                    "policy (expert or mixed)")
        checks.require(epsilon, checks.number(0.0, 1.0), f"{where} data {task}: field 'epsilon'")
        noise = {"epsilon": float(epsilon)}
    handover = {}
    if quality == "handover" or "model_run" in raw or "handover_steps" in raw:
        if quality != "handover" or sized != ["episodes"] or "model_run" not in raw:
            raise InvalidValueError(f"{where} data {task} {quality}: handover data needs 'model_run' (the run whose "
                                    "model plays first) and 'episodes'; 'model_run' and 'handover_steps' are for "
                                    "handover data only")
        from .data.handover import DEFAULT_MODEL_STEPS

        handover = {"model_run": _require(raw, "model_run", str, f"{where} data {task}"),
                    "handover_steps": _require(raw, "handover_steps", int, f"{where} data {task}")
                    if "handover_steps" in raw else DEFAULT_MODEL_STEPS}
    return DataSpec(task=task, quality=quality, seed=int(raw.get("seed", 0)), **{sized[0]: size}, **training, **noise,
                    **handover)


@dataclass(frozen=True)
class RunSpec:
    name: str
    overrides: tuple[str, ...]
    seeds: tuple[int, ...]


@dataclass(frozen=True)
class Study:
    name: str
    description: str
    recipe: str
    overrides: tuple[str, ...]
    data: tuple[DataSpec, ...]
    eval_tasks: tuple[str, ...]
    eval_episodes: int
    runs: tuple[RunSpec, ...]
    #: `success` (BabyAI success rates per run) or `scores` (normalised scores per task and
    #: domain, one multi-task run against the single-task runs, as issue 12's comparison)
    table: str = "success"
    #: for a `scores` table: the runs whose models cover every task, one set of tables each (the
    #: single-task runs of its network are its references); without any, one row per run
    multi_tasks: tuple[str, ...] = ()

    def run(self, name: str) -> RunSpec:
        for run in self.runs:
            if run.name == name:
                return run
        raise UnknownNameError(f"study {self.name!r} has no run {name!r}; its runs: {', '.join(r.name for r in self.runs)}")


def study_path(name_or_path: str | Path) -> Path:
    """A study file: an existing path, or the name of one under tasks/studies/."""
    return named_spec_file("studies", name_or_path, "study")


def _require(raw: dict[str, Any], key: str, kind: type, where: str) -> Any:
    if key not in raw:
        raise InvalidValueError(f"{where}: missing field {key!r}")
    if not isinstance(raw[key], kind) or isinstance(raw[key], bool):
        raise InvalidValueError(f"{where}: field {key!r} must be {kind.__name__}, got {raw[key]!r}")
    return raw[key]


def load_study(name_or_path: str | Path) -> Study:
    """Parse and check a study file (every field present and of the right type)."""
    path = study_path(name_or_path)
    raw = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    where = str(path)
    known = {"name", "description", "recipe", "overrides", "data", "evaluation", "runs", "table"}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise InvalidValueError(f"{where}: unknown field(s) {unknown}; expected {sorted(known)}")
    data = tuple(_data_spec(d, where) for d in _require(raw, "data", list, where))
    evaluation = _require(raw, "evaluation", dict, where)
    if _require(evaluation, "episodes", int, f"{where} evaluation") and not evaluation.get("tasks"):
        raise InvalidValueError(f"{where} evaluation: 'tasks' must list the tasks to evaluate (or set episodes: 0)")
    runs = tuple(RunSpec(name=name, overrides=tuple(_require(r, "overrides", list, f"{where} run {name}")),
                         seeds=tuple(_require(r, "seeds", list, f"{where} run {name}")))
                 for name, r in _require(raw, "runs", dict, where).items())
    if unknown_players := [d.model_run for d in data if d.model_run and d.model_run not in {r.name for r in runs}]:
        raise InvalidValueError(f"{where} data: 'model_run' names no run: {', '.join(map(repr, unknown_players))}")
    table = raw.get("table", {"kind": "success"})
    kind = _require(table, "kind", str, f"{where} table")
    if kind not in ("success", "scores"):
        raise InvalidValueError(f"{where} table: 'kind' must be 'success' or 'scores', got {kind!r}")
    multi_task = table.get("multi_task", [])
    multi_tasks = [multi_task] if isinstance(multi_task, str) else multi_task
    if multi_tasks and (kind != "scores" or not isinstance(multi_tasks, list)
                        or not all(isinstance(m, str) for m in multi_tasks)):
        raise InvalidValueError(f"{where} table: 'multi_task' is a run name or a list of them, and only for a 'scores' table")
    if unknown_runs := [m for m in multi_tasks if m not in {r.name for r in runs}]:
        raise InvalidValueError(f"{where} table: 'multi_task' names no run: {', '.join(map(repr, unknown_runs))}")
    return Study(name=_require(raw, "name", str, where), description=str(raw.get("description", "")).strip(),
                 recipe=_require(raw, "recipe", str, where), overrides=tuple(raw.get("overrides", [])),
                 data=data, eval_tasks=tuple(evaluation.get("tasks", [])),
                 eval_episodes=_require(evaluation, "episodes", int, f"{where} evaluation"), runs=runs,
                 table=kind, multi_tasks=tuple(multi_tasks))


# --------------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------------


def run_id(run: RunSpec, seed: int) -> str:
    return f"{run.name}-seed{seed}"


def run_model_dir(runs_dir: str | Path, study: Study, run_name: str, seed: int = 0) -> Path:
    """Where `run_one` leaves the final model of one run x seed."""
    return Path(runs_dir) / study.name / run_id(study.run(run_name), seed) / "model"


def result_path(results_dir: str | Path, study: Study, run: RunSpec, seed: int) -> Path:
    return Path(results_dir) / study.name / f"{run_id(run, seed)}.json"


def card_epsilon(card: dict[str, Any]) -> float | None:
    """The epsilon-greedy noise a data card's behaviour policy played with (None where it has none)."""
    return card.get("source", {}).get("epsilon")


def training_datasets(study: Study, run: RunSpec) -> set[tuple[str, str]]:
    """`{(task, quality)}` of every dataset `run` trains on (its recipe's mixture and dataset
    qualities): a study command needs only its runs' data."""
    from .recipes import dataset_quality, load_recipe, mixture_weights

    recipe = load_recipe(study.recipe, [*study.overrides, *run.overrides])
    return {(task, dataset_quality(recipe, task)) for task in mixture_weights(recipe)}


def data_key(study: Study, task: str, quality: str) -> str:
    """A dataset's key in a summary's `data`: its task, or task and quality where the study has
    two qualities of that task."""
    return task if [spec.task for spec in study.data].count(task) == 1 else f"{task}/{quality}"


def ensure_data(study: Study, needed: set[tuple[str, str]] | None = None,
                runs_dir: str | Path = "runs") -> dict[str, dict[str, Any]]:
    """Collect each dataset the study names (those in `needed`, `{(task, quality)}`, when given)
    if it is missing; refuse one that exists with another size or seed (the runs must train on
    identical data). Returns the data sizes and each dataset's mean return (the behaviour
    policy's score, which expert-normalised scores use). Handover data is played by a model
    of the study's own, found under `runs_dir`.

    A dataset no chosen run trains on is neither collected nor checked, so a buffer re-collected
    for other runs (a resumed `medium-replay` SAC run stops where it stops) holds up only those."""
    from .data.collect import collect
    from .data.storage import dataset_dir, load_card

    undeclared = sorted((needed or set()) - {(spec.task, spec.quality) for spec in study.data})
    if undeclared:
        raise InvalidValueError(f"study {study.name!r}: its runs train on " + ", ".join(f"{t} {q}" for t, q in undeclared)
                                + ", which its 'data' does not name (the runs must train on data the study pins)")
    sizes = {}
    for spec in study.data:
        if needed is not None and (spec.task, spec.quality) not in needed:
            continue
        if not (dataset_dir(spec.task, spec.quality) / "data_card.json").is_file():
            logger.info("collecting %s %s: %s, seed %d", spec.task, spec.quality, spec.size(), spec.seed)
            if spec.quality == "medium-replay":  # trains SAC to the medium point (about an hour per body here)
                training = {"eval_every": spec.eval_every} if spec.eval_every else {}
                collect(spec.task, spec.quality, seed=spec.seed, train_steps=spec.train_steps, **training)
            elif spec.model_run is not None:
                model = run_model_dir(runs_dir, study, spec.model_run)
                if not (model / "config.json").is_file():
                    raise MissingFileError(f"{spec.task}: its handover data is played by run {spec.model_run!r}, which "
                                           f"has no model at {model}; train it first: generalist study run "
                                           f"{study.name} --only {spec.model_run}")
                collect(spec.task, spec.quality, episodes=spec.episodes, seed=spec.seed, model=str(model),
                        handover_steps=spec.handover_steps)
            else:
                collect(spec.task, spec.quality, episodes=spec.episodes, steps=spec.steps, seed=spec.seed,
                        epsilon=spec.epsilon)
        card = load_card(spec.task, spec.quality)
        if not spec.matches(card):
            # epsilons are named where the study names one
            card_noise, spec_noise = (("", "") if spec.epsilon is None else
                                      (f", epsilon {card_epsilon(card)}", f", epsilon {spec.epsilon}"))
            raise InvalidValueError(
                f"{spec.task}: the {spec.quality} dataset at {dataset_dir(spec.task, spec.quality)} has "
                f"{card['episodes']} episodes ({card['steps']} steps) from seed {card['seed']}"
                f"{card_noise}, but study {study.name!r} expects "
                f"{spec.size()} from seed {spec.seed}{spec_noise}; move it away (it is re-collected) "
                "or use another GENERALIST_HOME")
        sizes[data_key(study, spec.task, spec.quality)] = {
            "quality": spec.quality, "episodes": card["episodes"], "steps": card["steps"], "seed": card["seed"],
            "return_mean": card["return"]["mean"], "shards": {k: v["sha256"] for k, v in card["shards"].items()}}
    return sizes


#: The training-loss curve of a summary has this many points (the mean logged loss of each bin).
CURVE_POINTS = 6


def _metrics(out: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in (out / "metrics.jsonl").read_text(encoding="utf-8").splitlines() if line]


def loss_curve(out: Path, steps: int) -> list[list[float]]:
    """`[[bin end step, mean logged loss in the bin], ...]`, CURVE_POINTS equal bins of the run:
    single logged losses are one batch each, too noisy to compare runs by."""
    rows = _metrics(out)
    width = max(1, steps // CURVE_POINTS)
    curve = []
    for end in range(width, steps + 1, width):
        losses = [r["loss"] for r in rows if "loss" in r and end - width < r["step"] <= end]
        if losses:
            curve.append([end, round(sum(losses) / len(losses), 4)])
    return curve


def evaluation_curve(out: Path) -> list[dict[str, Any]]:
    """The periodic evaluations of a run whose recipe sets `evaluation.every` (mean return per
    task, and the mean normalised score), one row per evaluated step; [] without them."""
    return [{key.removeprefix("eval/"): value for key, value in row.items()}
            for row in _metrics(out) if any(key.startswith("eval/") for key in row)]


def _evaluate(study: Study, model_dir: Path, out: Path, name: str) -> dict[str, Any]:
    """The harness on every evaluation task the model has a head for (a single-task run of a
    multi-task study is evaluated on its own task); per task its summary and number of successes."""
    from .evaluation import Settings, run_evaluation, weights_digest
    from .factory import load_model

    model = load_model(model_dir, "cpu")
    tasks = [t for t in study.eval_tasks if t in model.config.task_names]
    settings = Settings(model=str(model_dir.resolve()), weights=weights_digest(model_dir), episodes=study.eval_episodes)
    records = run_evaluation(tasks, out, settings, model=model)
    failed = [t for t, r in records.items() if r["status"] != "done"]
    if failed:
        raise RuntimeError(f"{name}: evaluation failed on {failed}; see {out}")
    summaries = {}
    for task, record in records.items():
        summary = {k: v for k, v in record["summary"].items() if k != "targets"}
        has_success = summary.get("success_rate") is not None
        summary["successes"] = sum(bool(e["success"]) for e in record["episodes"]) if has_success else None
        # the headline target's episode returns: what per-domain means and IQMs resample
        summary["returns"] = [round(float(e["return"]), 4) for e in record["episodes"] if e["target"] == summary["target"]]
        summaries[task] = summary
    return {"protocol": "the harness: the task cards' seeds, their target returns, greedy, last checkpoint",
            "episodes": study.eval_episodes, "tasks": summaries}


def run_one(study: Study, run: RunSpec, seed: int, runs_dir: str | Path, results_dir: str | Path,
            data: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Train and evaluate one run x seed (no evaluation when the study's episodes are 0: a
    training-loss study); writes and returns its summary."""
    from .precision import cpu_name
    from .recipes import load_recipe
    from .training import train, training_time

    out = Path(runs_dir) / study.name / run_id(run, seed)
    overrides = [*study.overrides, *run.overrides, f"training.seed={seed}", f"output_dir={out}"]
    recipe = load_recipe(study.recipe, overrides)
    model_dir = train(recipe)
    steps, timing = recipe["training"]["steps"], training_time(out)
    summary = {
        "study": study.name, "run": run.name, "seed": seed, "overrides": list(run.overrides),
        "recipe": recipe, "data": data,
        "training": {"steps": steps, "wall_seconds": timing["train_seconds"], "pieces": timing["pieces"],
                     "mixed_precision": json.loads((out / "ranks" / "rank-0.json").read_text())["mixed_precision"],
                     "cpu": cpu_name(),
                     "loss_curve": loss_curve(out, steps),
                     **({"evaluation_curve": curve} if (curve := evaluation_curve(out)) else {})},
        "evaluation": None,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if study.eval_episodes:
        started = time.perf_counter()
        summary["evaluation"] = _evaluate(study, model_dir, out / "evaluation", run_id(run, seed))
        # what the harness cost, so the next study can be sized (training's cost is above)
        summary["evaluation"]["wall_seconds"] = round(time.perf_counter() - started, 3)
    path = result_path(results_dir, study, run, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(summary, indent=1) + "\n")
    logger.info("%s: %s", run_id(run, seed), path)
    return summary


def run_study(study: Study, runs_dir: str | Path = "runs", results_dir: str | Path = "results",
              only: Sequence[str] | None = None, seeds: Sequence[int] | None = None) -> list[Path]:
    """Every run x seed (of the runs `only` and the seeds `seeds`, when given) that has no result
    file yet; returns the new files. Two commands with different seeds can share a study's
    runs and results folders: each seed has its own checkpoint folder and summary."""
    chosen = [study.run(name) for name in only] if only else list(study.runs)
    if seeds is not None:
        undeclared = sorted(set(seeds) - {seed for run in chosen for seed in run.seeds})
        if undeclared:
            raise InvalidValueError(f"study {study.name!r}: seeds {undeclared} belong to none of the runs "
                                    f"{[run.name for run in chosen]} (each run's seeds are in the study file)")
        chosen = [RunSpec(run.name, run.overrides, kept) for run in chosen
                  if (kept := tuple(s for s in run.seeds if s in seeds))]
    needed = {run.name: training_datasets(study, run) for run in chosen}
    data = ensure_data(study, set().union(*needed.values()), runs_dir)
    written = []
    for run in chosen:
        # a summary records the datasets its run trained on
        own_keys = {data_key(study, task, quality) for task, quality in needed[run.name]}
        own = {key: entry for key, entry in data.items() if key in own_keys}
        for seed in run.seeds:
            path = result_path(results_dir, study, run, seed)
            if path.is_file():
                logger.info("%s: done already (%s)", run_id(run, seed), path)
                continue
            run_one(study, run, seed, runs_dir, results_dir, own)
            written.append(path)
    return written


# --------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------


def load_results(study: Study, results_dir: str | Path = "results") -> dict[str, list[dict[str, Any]]]:
    """`{run name: [summary per seed]}` for every run of the study with at least one result."""
    found: dict[str, list[dict[str, Any]]] = {}
    for run in study.runs:
        rows = [json.loads(p.read_text(encoding="utf-8")) for seed in run.seeds
                if (p := result_path(results_dir, study, run, seed)).is_file()]
        if rows:
            found[run.name] = rows
    return found


def _short(task: str) -> str:
    return task.split("/", 1)[-1]


def success_cell(rows: Sequence[dict[str, Any]], task: str) -> str:
    """'mean [low, high]' of the success rate over seeds (Wilson over episodes for one seed)."""
    cells = [r["evaluation"]["tasks"][task] for r in rows if task in r["evaluation"]["tasks"]]
    if not cells:
        return ""
    if len(cells) == 1:
        mean = cells[0]["success_rate"]
        low, high = wilson_interval(cells[0]["successes"], cells[0]["episodes"])
    else:
        mean, low, high = mean_interval([c["success_rate"] for c in cells], 0.0, 1.0)
    return f"{mean:.3f} [{low:.2f}, {high:.2f}]"


def _mean_cell(values: Sequence[float]) -> str:
    """The mean over seeds to three decimals; empty where no seed has the value."""
    return f"{sum(values) / len(values):.3f}" if values else ""


def return_cell(rows: Sequence[dict[str, Any]], task: str) -> str:
    return _mean_cell([r["evaluation"]["tasks"][task]["mean_return"] for r in rows if task in r["evaluation"]["tasks"]])


def final_loss_cell(rows: Sequence[dict[str, Any]]) -> str:
    """The mean over seeds of the last loss-curve point (the logged losses of the run's last sixth)."""
    return _mean_cell([r["training"]["loss_curve"][-1][1] for r in rows if r["training"].get("loss_curve")])


def _minutes(rows: Sequence[dict[str, Any]]) -> str:
    """Mean training wall time per seed; unknown when a run resumed a checkpoint written before
    `training.TrainingClock` kept it."""
    seconds = [r["training"]["wall_seconds"] for r in rows]
    return "unknown" if None in seconds else f"{sum(seconds) / len(seconds) / 60:.0f} min"


def render_loss_table(results: dict[str, list[dict[str, Any]]]) -> str:
    """A training-loss study's table: the loss curve's points (mean over seeds) and wall time."""
    first = next(iter(results.values()))[0]["training"]["loss_curve"]
    head = "| run | seeds | " + " | ".join(f"loss to step {end}" for end, _ in first) + " | training |"
    rule = "|---|---|" + "---|" * (len(first) + 1)
    rows = []
    for name, runs in results.items():
        curves = [r["training"]["loss_curve"] for r in runs]
        points = [sum(c[i][1] for c in curves) / len(curves) for i in range(min(map(len, curves)))]
        rows.append(f"| `{name}` | {len(runs)} | " + " | ".join(f"{p:.3f}" for p in points) + f" | {_minutes(runs)} |")
    return "\n".join(["Training loss, the mean of the logged losses of each sixth of the run (mean over seeds), "
                      "and training wall time per run:", "", head, rule, *rows])


def render_table(study: Study, results: dict[str, list[dict[str, Any]]]) -> str:
    """The study's Markdown tables: success rate per task, then the BabyAI return and wall time
    (a training-loss study: its loss table)."""
    if not results:
        return "(no results yet: `generalist study run " + study.name + "`)"
    if not study.eval_episodes:
        return render_loss_table(results)
    if study.table == "scores":
        return render_scores_tables(study, results)
    tasks = list(study.eval_tasks)
    head = "| run | seeds | " + " | ".join(_short(t) for t in tasks) + " |"
    rule = "|---|---|" + "---|" * len(tasks)
    success_rows = [f"| `{name}` | {len(rows)} | " + " | ".join(success_cell(rows, t) for t in tasks) + " |"
                    for name, rows in results.items()]
    return_rows = [f"| `{name}` | {len(rows)} | " + " | ".join(return_cell(rows, t) for t in tasks)
                   + f" | {final_loss_cell(rows)} | {_minutes(rows)} |" for name, rows in results.items()]
    return "\n".join([
        "Success rate, mean over seeds [95% CI: Student t over seeds; Wilson over episodes for one seed]:", "",
        head, rule, *success_rows, "",
        "Mean return (BabyAI's 1 - 0.9 * steps / max steps on success, else 0), the final training loss (the mean "
        "logged loss of the run's last sixth) and training wall time per run:", "",
        head + " final loss | training |", rule + "---|---|", *return_rows])


#: JAT's expert-normalised domain scores in percent (Gallouedec et al. 2024, "Jack of All Trades,
#: Master of Some"), rounded as issue 12 quotes them; the paper's table was not re-read here.
JAT_EXPERT_NORMALISED = {"babyai": 99.0, "mujoco": 85.0, "atari": 14.0}


def _variant(summary: dict[str, Any]) -> str:
    from .configuration_pdit import PDiTConfig

    return summary["recipe"]["model"].get("variant", PDiTConfig().variant)


def _quality(summary: dict[str, Any], task: str) -> str:
    from .recipes import dataset_quality

    return dataset_quality(summary["recipe"], task)


def _training_data(summary: dict[str, Any], task: str) -> dict[str, Any] | None:
    """The summary's record of the dataset its run trained `task` on (size, seed, mean return,
    shard digests); None if the run did not train on `task`."""
    data = summary["data"]
    return data.get(f"{task}/{_quality(summary, task)}", data.get(task))


def _behaviour_return(summary: dict[str, Any], task: str) -> float:
    """The mean return of the dataset a run trained `task` on: the behaviour policy's score."""
    return _training_data(summary, task)["return_mean"]


def episode_scores(summary: dict[str, Any], task: str) -> tuple[Any, Any]:
    """Per-episode scores of one run on one task: normalised by the card's references (the DQN
    human score for Atari, D4RL's expert for MuJoCo, the maximum return for BabyAI) and
    expert-normalised (JAT's convention: 100 * (R - random) / (behaviour - random), the behaviour
    policy's score being the mean return of the run's own training data for the task)."""
    from .tasks import get_task

    card = get_task(task)
    returns = np.asarray(summary["evaluation"]["tasks"][task]["returns"], np.float64)
    random = card.references.random
    expert = 100.0 * (returns - random) / (_behaviour_return(summary, task) - random)
    return card.normalized_score(returns), expert


def _interval(value: float, low: float, high: float) -> str:
    return f"{value:.1f} [{low:.1f}, {high:.1f}]"


def _score_cell(rows: Sequence[dict[str, Any]], task: str) -> tuple[str, float | None]:
    """'mean [low, high]' of the normalised score: Student t over seeds, or for one seed the
    harness's bootstrap over episodes; and the mean itself."""
    cells = [r["evaluation"]["tasks"][task] for r in rows]
    if not cells:
        return "", None
    if len(cells) == 1:
        mean, (low, high) = cells[0]["normalized_score"], cells[0]["normalized_score_ci"]
    else:
        mean, low, high = mean_interval([c["normalized_score"] for c in cells])
    return _interval(mean, low, high), mean


def _above_random(rows: Sequence[dict[str, Any]], task: str) -> bool:
    """Whether the normalised score's 95% CI lies above 0 (the random policy): only then is a
    ratio to it a fraction of something learnt."""
    cells = [r["evaluation"]["tasks"][task] for r in rows]
    if len(cells) == 1:
        return cells[0]["normalized_score_ci"][0] > 0
    return mean_interval([c["normalized_score"] for c in cells])[1] > 0


def _same_network(summary: dict[str, Any], recipe: dict[str, Any], task: str) -> bool:
    """Whether a run's model settings are `recipe`'s, the variant aside, and so are its tokenizer
    settings that shape `task`'s tokens (a MuJoCo setting does not change a BabyAI network)."""
    from .tasks import get_task
    from .tokenization import MODALITY_SETTINGS

    shaping = MODALITY_SETTINGS[get_task(task).modality]
    def network(r: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
        return ({k: v for k, v in r["model"].items() if k != "variant"},
                {k: v for k, v in r["tokenizer"].items() if k in shaping})
    return network(summary["recipe"]) == network(recipe)


def steps_per_task(recipe: dict[str, Any]) -> dict[str, int]:
    """The gradient steps each task gets, in expectation, in `recipe`'s run: one task per
    optimiser step, drawn with the mixture's probabilities."""
    from .data.sampler import mixture_probabilities
    from .recipes import mixture_weights

    probabilities = mixture_probabilities(mixture_weights(recipe), recipe.get("temperature", 1.0))
    return {task: round(recipe["training"]["steps"] * p) for task, p in probabilities.items()}


@dataclass(frozen=True)
class MultiTaskRun:
    """What a multi-task run's single-task reference must share with it: the network (its
    recipe's model and tokenizer settings), the steps per task and, once the multi-task run has
    a result (`summary`), the very data it trained that task on (the shards' digests: a dataset
    collected again with the same policy, seed and size on other hardware is another sample,
    since MuJoCo rollouts diverge with the floating point)."""
    recipe: dict[str, Any]
    steps: dict[str, int]
    summary: dict[str, Any] | None = None

    def comparable(self, summary: dict[str, Any]) -> str | None:
        """The task a single-task run trained alone, if it has this run's network, trained the
        steps this run gives that task and, where this run trained on that dataset too, on the
        same data; None otherwise."""
        evaluated = list(summary["evaluation"]["tasks"])
        if len(evaluated) != 1:
            return None
        task = evaluated[0]
        same = _same_network(summary, self.recipe, task) and summary["recipe"]["training"]["steps"] == self.steps.get(task)
        if same and self.summary is not None and _quality(self.summary, task) == _quality(summary, task):
            mine = _training_data(self.summary, task)
            same = mine is None or mine["shards"] == _training_data(summary, task)["shards"]
        return task if same else None


def single_task_runs(results: dict[str, list[dict[str, Any]]], task: str, variant: str, quality: str,
                     multi: MultiTaskRun) -> list[dict[str, Any]]:
    """The seeds of the run that trained `variant` on `task` alone, on the `quality` data, with
    `multi`'s network and the steps it gives `task`: its single-task reference."""
    for rows in results.values():
        first = rows[0]
        if multi.comparable(first) == task and _variant(first) == variant and _quality(first, task) == quality:
            return rows
    return []


#: {group name: {task: the seeds (summaries) that score the group on that task}}
Groups = dict[str, dict[str, list[dict[str, Any]]]]


def _task_table(tasks: Sequence[str], groups: Groups, qualities: dict[str, str], episodes: int) -> list[str]:
    """One row per task: each group's normalised score, the first group's expert-normalised score
    and its ratio to the second group's (the multi-task run over its single-task `pdit`) with a
    95% interval over both groups' seeds and episodes, shown where the reference is above the
    random policy."""
    from .evaluation.statistics import ratio_interval

    names = list(groups)
    head = (f"| task | data | behaviour return | {' | '.join(names)} | {names[0]} expert-normalised | "
            f"{names[0]} / {names[1]} |")
    lines = [f"Normalised score per task (the card's references: DQN's human score for Atari, D4RL's expert for "
             f"MuJoCo, the maximum return for BabyAI), mean [95% CI: bootstrap over the {episodes} episodes for "
             "one seed, Student t over seeds]; `behaviour return` is the mean return of the training data, and "
             "expert-normalised is 100 * (R - random) / (behaviour return - random), JAT's convention; the ratio's "
             "95% CI is a hierarchical bootstrap (seeds, then episodes) of both groups:", "",
             head, "|---|---|---|" + "---|" * (len(names) + 2)]
    for task in tasks:
        cells = [_score_cell(rows_of.get(task, []), task)[0] for rows_of in groups.values()]
        source = next((rows_of[task][0] for rows_of in groups.values() if task in rows_of), None)
        behaviour = f"{_behaviour_return(source, task):.4g}" if source else ""
        first = [episode_scores(r, task) for r in groups[names[0]].get(task, [])]  # (normalised, expert) per seed
        expert = f"{sum(float(e.mean()) for _, e in first) / len(first):.1f}" if first else ""
        reference = groups[names[1]].get(task, [])
        ratio = ""
        if first and reference and _above_random(reference, task):
            ratio = "{:.2f} [{:.2f}, {:.2f}]".format(*ratio_interval([n for n, _ in first],
                                                                  [episode_scores(r, task)[0] for r in reference]))
        lines.append(f"| {_short(task)} | {qualities[task]} | {behaviour} | " + " | ".join(cells)
                     + f" | {expert} | {ratio} |")
    return lines


def _domain_table(tasks: Sequence[str], groups: Groups) -> list[str]:
    """Per domain and group (one that has every task of the domain): mean of the task means and
    IQM of the pooled episodes of the normalised score, and the mean expert-normalised score, each
    with a stratified-bootstrap 95% CI; JAT's published expert-normalised scores beside."""
    from .evaluation.statistics import aggregate

    domains = list(dict.fromkeys(t.split("/", 1)[0] for t in tasks))
    lines = ["Per domain: mean of the task means and IQM of the pooled episodes of the normalised score, and the "
             "mean expert-normalised score, each with a stratified-bootstrap 95% CI (a group is shown where it has "
             "every task of the domain):", "",
             "| group | " + " | ".join(f"{d} mean | {d} IQM | {d} expert-normalised" for d in domains) + " |",
             "|---|" + "---|---|---|" * len(domains)]
    for name, rows_of in groups.items():
        cells = []
        for domain in domains:
            members = [t for t in tasks if t.startswith(domain + "/")]
            if not all(t in rows_of for t in members):
                cells += ["", "", ""]
                continue
            pairs = {t: [episode_scores(r, t) for r in rows_of[t]] for t in members}
            normalised = aggregate({t: np.concatenate([p[0] for p in ps]) for t, ps in pairs.items()})
            expert = aggregate({t: np.concatenate([p[1] for p in ps]) for t, ps in pairs.items()})
            cells += [_interval(normalised["mean"], *normalised["mean_ci"]),
                      _interval(normalised["iqm"], *normalised["iqm_ci"]), _interval(expert["mean"], *expert["mean_ci"])]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    jat = [cell for d in domains for cell in ("", "", f"{JAT_EXPERT_NORMALISED[d]:.0f}" if d in JAT_EXPERT_NORMALISED else "")]
    return [*lines, "| JAT (published) | " + " | ".join(jat) + " |"]


def _mujoco_variants_table(results: dict[str, list[dict[str, Any]]], variants: Sequence[str],
                           multi: MultiTaskRun) -> list[str]:
    """The paper's RvS comparison: single-task runs with `multi`'s network and steps per task, per
    MuJoCo task and dataset, one column per variant."""
    rvs: dict[tuple[str, str], dict[str, list[dict[str, Any]]]] = {}
    for rows in results.values():
        task = multi.comparable(rows[0])
        if task is not None and task.startswith("mujoco/") and _variant(rows[0]) in variants:
            rvs.setdefault((task, _quality(rows[0], task)), {})[_variant(rows[0])] = rows
    if not rvs:
        return []
    lines = ["Single-task models on each MuJoCo dataset (D4RL-normalised, as the paper's table):", "",
             "| task | data | " + " | ".join(f"`{v}`" for v in variants) + " |", "|---|---|" + "---|" * len(variants)]
    for (task, quality), by_variant in sorted(rvs.items()):
        lines.append(f"| {_short(task)} | {quality} | "
                     + " | ".join(_score_cell(by_variant.get(v, []), task)[0] for v in variants) + " |")
    return lines


def _run_scores_table(study: Study, results: dict[str, list[dict[str, Any]]]) -> str:
    """One row per run: its normalised score on each task it was evaluated on, and its wall time."""
    tasks = list(study.eval_tasks)
    head = "| run | seeds | " + " | ".join(_short(t) for t in tasks) + " | training |"
    rows = [f"| `{name}` | {len(runs)} | " + " | ".join(
        _score_cell([r for r in runs if t in r["evaluation"]["tasks"]], t)[0] for t in tasks) + f" | {_minutes(runs)} |"
        for name, runs in results.items()]
    return "\n".join([f"Normalised score (the card's references), mean [95% CI: bootstrap over the {study.eval_episodes} "
                      "episodes for one seed, Student t over seeds], and training wall time per run:", "",
                      head, "|---|---|" + "---|" * (len(tasks) + 1), *rows])


def _multi_task_tables(study: Study, results: dict[str, list[dict[str, Any]]], name: str) -> list[str]:
    """One multi-task run against the single-task `pdit` and `dt` runs of its network: scores per
    task, per-domain aggregates beside JAT's, and `pdit` against `dt` on each MuJoCo dataset."""
    from .recipes import dataset_quality, load_recipe

    variants = ("pdit", "dt")
    tasks = list(study.eval_tasks)
    multi = results.get(name, [])
    recipe = multi[0]["recipe"] if multi else load_recipe(study.recipe, [*study.overrides, *study.run(name).overrides])
    qualities = {t: dataset_quality(recipe, t) for t in tasks}
    against = MultiTaskRun(recipe, steps_per_task(recipe), multi[0] if multi else None)
    groups: Groups = {f"`{name}`": {t: multi for t in tasks} if multi else {}}
    for variant in variants:
        groups[f"single-task `{variant}`"] = {t: rows for t in tasks
                                              if (rows := single_task_runs(results, t, variant, qualities[t], against))}
    lines = [*_task_table(tasks, groups, qualities, study.eval_episodes), "", *_domain_table(tasks, groups)]
    if variant_rows := _mujoco_variants_table(results, variants, against):
        lines += ["", *variant_rows]
    return lines


def render_scores_tables(study: Study, results: dict[str, list[dict[str, Any]]]) -> str:
    """Each multi-task run's tables (a heading per run when there are several), then every run's
    training wall time; without a multi-task run, one row of scores per run."""
    if not study.multi_tasks:
        return _run_scores_table(study, results)
    lines: list[str] = []
    for name in study.multi_tasks:
        if len(study.multi_tasks) > 1:
            lines += [f"**`{name}`** against the single-task runs of its network:", ""]
        lines += [*_multi_task_tables(study, results, name), ""]
    lines.append("Training wall time per run: " + ", ".join(f"`{name}` {_minutes(rows)}" for name, rows in results.items()) + ".")
    return "\n".join(lines)


def _block(name: str) -> re.Pattern[str]:
    return re.compile(rf"(<!-- study:{re.escape(name)} -->\n)(?:.*?\n)?(<!-- /study:{re.escape(name)} -->)", re.S)


def render_document(text: str, results_dir: str | Path = "results") -> str:
    """`text` with every `<!-- study:NAME -->...<!-- /study:NAME -->` block rewritten from results."""
    for name in dict.fromkeys(re.findall(r"<!-- study:([^\s>]+) -->", text)):
        study = load_study(name)
        table = render_table(study, load_results(study, results_dir))
        text = _block(name).sub(lambda m, table=table: m.group(1) + table + "\n" + m.group(2), text)
    return text


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="generalist study", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="action", required=True)
    run = sub.add_parser("run", help="train and evaluate every run x seed without a result yet")
    run.add_argument("study", help="a study under tasks/studies/ or a YAML path")
    run.add_argument("--only", nargs="+", help="these runs only")
    run.add_argument("--seeds", nargs="+", type=int, help="these of the runs' seeds only (a second command can take the others)")
    run.add_argument("--runs-dir", default="runs", help="where checkpoints go (runs/<study>/<run>-seed<N>)")
    run.add_argument("--results-dir", default="results", help="where the summaries go (results/<study>/)")
    render = sub.add_parser("render", help="rewrite the study tables of Markdown files from the results")
    render.add_argument("files", nargs="*", help="default: README.md and docs/*.md")
    render.add_argument("--results-dir", default="results")
    render.add_argument("--check", action="store_true", help="exit 1 if a file is not up to date (CI)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    if args.action == "run":
        run_study(load_study(args.study), args.runs_dir, args.results_dir, args.only, args.seeds)
        return 0
    stale = []
    for name in args.files or ["README.md", *map(str, sorted(Path("docs").glob("*.md")))]:
        path = Path(name)
        text = path.read_text(encoding="utf-8")
        rendered = render_document(text, args.results_dir)
        if rendered != text:
            stale.append(name)
            if not args.check:
                atomic_write_text(path, rendered)
    if args.check and stale:
        print(f"out of date with the results: {', '.join(stale)} (run `generalist study render {' '.join(stale)}`)")
        return 1
    return 0
