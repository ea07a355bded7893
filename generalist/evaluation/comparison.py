"""Compare evaluations: a model's score as a fraction of a reference's, per task, with an interval.

The generalist issue's first goal is a ratio: the multi-task model at 90% or more of its
single-task reference on every task. A ratio of two 20-episode means moves by more than that
margin between evaluations (docs/generalist.md), so the question needs the interval, and the
reference is a recipe, not one checkpoint: its training seeds differ by as much as the episodes.

`generalist compare` reads directories written by `generalist evaluate --out` (one per
checkpoint) or study results (`results/<study>/<run>-seed<N>.json`, which keep the headline
target's returns: a committed reference needs no checkpoint). `--model` holds one checkpoint, or
several seeds of one recipe, and every one of them must hold a task for it to be compared.
`--reference` holds the references' runs: a task's reference is every source that holds it, so
the seeds of one single-task run per task can be passed at once. Per task it reports both means,
the ratio and a 95% interval from a hierarchical bootstrap (seeds, then each seed's episodes:
`statistics.ratio_interval`), and a verdict against `--threshold`: at least (the interval lies
above it), below (under it) or undecided. A reference whose interval reaches the random policy's
score (0) gets no ratio, as in the study tables. Only the card's headline (first) target is used,
and every evaluation must share it and the settings that change the episodes (step cut,
temperature, precision): anything else is refused, naming the task and the sources.

Evaluations of one checkpoint (the same weights digest) on one side are one run, not several
seeds: their episodes are pooled, so the cards' first 100 seeds and the next 100
(`generalist evaluate --seed-offset 100`) make one 200-episode run. Counted as two seeds they
would add a spread between "seeds" that is only episode noise, and the same episodes passed twice
would count twice; evaluations of one checkpoint whose episodes overlap are refused.

`--paired` is for two recipes trained on the same seeds (study results, which record the seed):
where the seed sets much of both scores (it sets the data order), drawing the seeds
independently for the two sides puts that shared spread into the ratio's interval; drawing each
seed for both at once cancels it. Both sides must hold the same seeds, one run each.

    generalist compare --model evaluation/generalist \
      --reference results/generalist/pdit-goto-redball-3000-steps-seed*.json results/generalist/pdit-entries17-hopper-3000-steps-seed*.json
"""
from __future__ import annotations

import argparse
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidValueError, MissingFileError
from ..io import atomic_write_text
from .harness import Settings, finished_records
from .reports import headline_scores, json_text
from .statistics import ratio_interval, recipe_interval

#: Settings that change what an episode is; evaluations that differ in them are not comparable.
EPISODE_SETTINGS = ("max_steps", "temperature", "precision")
DEFAULT_THRESHOLD = 0.9


@dataclass(frozen=True)
class TaskEvaluation:
    """One checkpoint's evaluation of one task: the headline target, the per-episode normalised
    scores under it, the settings that decide what an episode is, and (for harness output) the
    checkpoint's weights digest and the first card seed played (`seed_offset`); for a study
    result, the run's training seed (what `--paired` pairs by)."""
    target: float | None
    scores: np.ndarray
    settings: dict[str, Any]
    weights: str | None = None
    seed_offset: int = 0
    training_seed: int | None = None

    @property
    def card_seeds(self) -> range:
        """The indices of the card's episode seeds this evaluation played."""
        return range(self.seed_offset, self.seed_offset + self.scores.size)


def _from_harness_dir(root: Path) -> dict[str, TaskEvaluation]:
    records = finished_records(root)
    if not records:
        raise MissingFileError(f"{root}: no finished task records (tasks/<domain>/<task>.json); expected a directory "
                               "written by `generalist evaluate --out` or a study result (results/<study>/*.json)")
    return {task: TaskEvaluation(r["summary"]["target"], headline_scores(r), {k: r["settings"].get(k) for k in EPISODE_SETTINGS},
                                 weights=r["settings"].get("weights"), seed_offset=r["settings"].get("seed_offset", 0))
            for task, r in records.items()}


def _from_study_result(path: Path) -> dict[str, TaskEvaluation]:
    """A study's result file keeps the headline target's returns; studies evaluate with the
    harness's default settings (`Settings()`)."""
    result = json.loads(path.read_text(encoding="utf-8"))
    tasks = result.get("evaluation", {}).get("tasks") if isinstance(result, dict) else None
    if not isinstance(tasks, dict) or not all("returns" in t for t in tasks.values()):
        raise InvalidValueError(f"{path}: not a study result (expected evaluation.tasks.<task>.returns, as "
                                "results/<study>/<run>-seed<N>.json hold)")
    from ..studies import episode_scores

    defaults = Settings().to_dict()
    return {task: TaskEvaluation(t["target"], episode_scores(result, task)[0], {k: defaults[k] for k in EPISODE_SETTINGS},
                                 training_seed=result.get("seed"))
            for task, t in tasks.items()}


def load_evaluations(source: str | Path) -> dict[str, TaskEvaluation]:
    """{task: evaluation} of the finished tasks of one `generalist evaluate --out` directory or
    one study result file."""
    path = Path(source)
    if path.is_file():
        return _from_study_result(path)
    if not path.is_dir():
        raise MissingFileError(f"{path}: no such evaluation directory or study result")
    return _from_harness_dir(path)


def _check_comparable(task: str, evaluations: Mapping[str, TaskEvaluation]) -> None:
    """Refuse a task whose evaluations used another headline target or episode settings."""
    checks = [("headline target", lambda e: e.target)] + [
        (key, lambda e, key=key: e.settings[key]) for key in EPISODE_SETTINGS]
    for what, value_of in checks:
        values = {source: value_of(evaluation) for source, evaluation in evaluations.items()}
        if len(set(map(repr, values.values()))) > 1:
            shown = ", ".join(f"{v!r} in {d}" for d, v in values.items())
            raise InvalidValueError(f"{task}: the evaluations differ in {what} ({shown}); expected one "
                                    "protocol for the model and its reference")


def _runs(task: str, evaluations: Mapping[str, TaskEvaluation]) -> list[np.ndarray]:
    """One side's runs of a task: the evaluations of one checkpoint (weights digest) pooled in
    card-seed order, every other source a run of its own. Overlapping episodes of one checkpoint
    are refused: they would be counted twice."""
    groups: dict[str, list[tuple[str, TaskEvaluation]]] = {}
    for source, evaluation in evaluations.items():
        groups.setdefault(evaluation.weights or f"source {source}", []).append((source, evaluation))
    runs = []
    for members in groups.values():
        members.sort(key=lambda member: member[1].seed_offset)
        for (before, earlier), (after, later) in zip(members, members[1:]):
            if later.seed_offset < earlier.card_seeds.stop:
                raise InvalidValueError(
                    f"{task}: {before} and {after} evaluated one checkpoint (weights {str(earlier.weights)[:8]}) on "
                    f"overlapping card seeds ({earlier.card_seeds.start}-{earlier.card_seeds.stop - 1} and "
                    f"{later.card_seeds.start}-{later.card_seeds.stop - 1}); expected each episode once "
                    "(`generalist evaluate --seed-offset` plays later seeds)")
        runs.append(np.concatenate([evaluation.scores for _, evaluation in members]))
    return runs


def _paired_runs(task: str, side: str, evaluations: Mapping[str, TaskEvaluation]) -> dict[int, np.ndarray]:
    """{training seed: run} of one side of a paired comparison: every source a study result with
    its seed recorded, one source per seed."""
    runs: dict[int, tuple[str, np.ndarray]] = {}
    for source, evaluation in evaluations.items():
        seed = evaluation.training_seed
        if seed is None:
            raise InvalidValueError(f"{task}: {source} records no training seed; a paired comparison needs study "
                                    "results (results/<study>/<run>-seed<N>.json), which record it")
        if seed in runs:
            raise InvalidValueError(f"{task}: the {side} has two runs of training seed {seed} ({runs[seed][0]} and "
                                    f"{source}); expected one run per seed on each side")
        runs[seed] = (source, evaluation.scores)
    return {seed: scores for seed, (_, scores) in runs.items()}


def _paired(task: str, mine: Mapping[str, TaskEvaluation],
            against: Mapping[str, TaskEvaluation]) -> tuple[list[int], list[np.ndarray], list[np.ndarray]]:
    """The seeds both sides trained on and each side's runs in that order; seeds on one side only
    are refused, not dropped (the pairing would silently choose the runs)."""
    model, reference = _paired_runs(task, "model", mine), _paired_runs(task, "reference", against)
    if set(model) != set(reference):
        raise InvalidValueError(
            f"{task}: a paired comparison needs the same training seeds on both sides; the model has "
            f"{sorted(set(model) - set(reference)) or 'none'} that the reference lacks and the reference "
            f"{sorted(set(reference) - set(model)) or 'none'} that the model lacks")
    seeds = sorted(model)
    return seeds, [model[s] for s in seeds], [reference[s] for s in seeds]


def _verdict(low: float, high: float, threshold: float) -> str:
    if low >= threshold:
        return "at least"
    if high < threshold:
        return "below"
    return "undecided"


def compare(model_sources: Sequence[str | Path], reference_sources: Sequence[str | Path], tasks: Sequence[str] | None = None,
            threshold: float = DEFAULT_THRESHOLD, paired: bool = False) -> dict[str, Any]:
    """Per task: the model's and the reference's mean normalised score with 95% intervals, their
    ratio with its interval (where the reference is above random) and the verdict at `threshold`.

    Every model source must hold the task; a task's reference is every reference source that holds
    it (single-task references are one run per task: pass them all at once). `paired`: both sides
    are study results of the same training seeds, and the ratio's bootstrap draws each seed for
    both at once (`statistics.ratio_interval`); each row then also counts the seeds on which the
    model's mean is the higher."""
    models = {str(d): load_evaluations(d) for d in model_sources}
    references = {str(d): load_evaluations(d) for d in reference_sources}
    def referenced(task: str) -> dict[str, TaskEvaluation]:
        return {d: found[task] for d, found in references.items() if task in found}
    for task in tasks or []:
        missing = [d for d, found in models.items() if task not in found]
        if missing:
            raise MissingFileError(f"{task}: no finished evaluation in {', '.join(missing)}")
        if not referenced(task):
            raise MissingFileError(f"{task}: no reference source holds it")
    first = next(iter(models.values()))
    chosen = list(tasks) if tasks else [t for t in first if all(t in f for f in models.values()) and referenced(t)]
    if not chosen:
        raise InvalidValueError("no task is finished in every model source and in a reference source")
    rows = {}
    for task in chosen:
        mine, against = {d: found[task] for d, found in models.items()}, referenced(task)
        _check_comparable(task, {**mine, **against})
        if paired:
            seeds, model, reference = _paired(task, mine, against)
        else:
            model, reference = _runs(task, mine), _runs(task, against)
        row: dict[str, Any] = {"target": first[task].target, "reference_sources": list(against)}
        for side, runs in (("model", model), ("reference", reference)):
            mean, low, high = recipe_interval(runs)
            row[side] = {"mean": mean, "ci": [low, high], "runs": len(runs), "episodes": [int(r.size) for r in runs],
                         "run_means": [float(r.mean()) for r in runs]}
        if row["reference"]["ci"][0] > 0:
            ratio, low, high = ratio_interval(model, reference, paired=paired)
            row.update(ratio=ratio, ratio_ci=[low, high], verdict=_verdict(low, high, threshold))
        else:
            row.update(ratio=None, ratio_ci=None, verdict="reference at random level")
        if paired:
            ahead = sum(m > r for m, r in zip(row["model"]["run_means"], row["reference"]["run_means"]))
            row["paired"] = {"seeds": seeds, "model_ahead": ahead}
        rows[task] = row
    return {"threshold": threshold, "paired": paired, "model": list(models), "reference": list(references), "tasks": rows}


def _cell(side: Mapping[str, Any]) -> str:
    low, high = side["ci"]
    episodes = side["episodes"]
    per_run = f"{episodes[0]}" if len(set(episodes)) == 1 else f"{min(episodes)}-{max(episodes)}"
    count = f"{per_run} episodes" if len(episodes) == 1 else f"{len(episodes)} runs x {per_run} episodes"
    return f"{side['mean']:.1f} [{low:.1f}, {high:.1f}] ({count})"


def markdown_table(comparison: Mapping[str, Any]) -> str:
    """The comparison as a Markdown table, one row per task."""
    threshold, paired = comparison["threshold"], comparison.get("paired", False)
    seeds = "seeds drawn once for both sides (paired by training seed)" if paired else "seeds"
    lines = [f"Normalised score, mean [95% CI], and model / reference [95% CI: hierarchical bootstrap over {seeds} "
             f"and episodes]; verdict against {threshold:g}:", "",
             "| task | target | model | reference | model / reference | verdict |", "|---|---|---|---|---|---|"]
    for task, row in comparison["tasks"].items():
        ratio = "" if row["ratio"] is None else f"{row['ratio']:.2f} [{row['ratio_ci'][0]:.2f}, {row['ratio_ci'][1]:.2f}]"
        target = "" if row["target"] is None else f"{row['target']:g}"  # a random policy has no target
        verdict = row["verdict"]
        if "paired" in row:
            verdict += f" (model ahead on {row['paired']['model_ahead']} of {len(row['paired']['seeds'])} seeds)"
        lines.append(f"| {task} | {target} | {_cell(row['model'])} | {_cell(row['reference'])} | {ratio} | {verdict} |")
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="generalist compare", description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", nargs="+", required=True,
                        help="evaluation directories (`generalist evaluate --out`) or study results of the model: one checkpoint "
                             "(its evaluations on disjoint seeds pool into one run), or the seeds of one recipe")
    parser.add_argument("--reference", nargs="+", required=True, help="evaluation directories or study results of the reference's seeds")
    parser.add_argument("--task", "--tasks", dest="tasks", nargs="+", help="default: every task finished in all of them")
    parser.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD,
                        help="the fraction of the reference to decide on (default: %(default)s)")
    parser.add_argument("--paired", action="store_true",
                        help="pair the model's and the reference's runs by training seed (study results of the same "
                             "seeds): the bootstrap draws each seed for both sides at once, so a score the seed sets for "
                             "both leaves the ratio's interval")
    parser.add_argument("--out", help="also write the comparison as JSON here")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """`generalist compare`: print the table (and write the JSON)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.threshold > 0:
        parser.error(f"argument --threshold: must be a fraction above 0, got {args.threshold}")
    comparison = compare(args.model, args.reference, args.tasks, args.threshold, paired=args.paired)
    print(markdown_table(comparison), end="")
    if args.out:
        atomic_write_text(Path(args.out), json_text(comparison))
    return 0
