"""The command line the per-model diagnostics share (`pickups`, `mission_reliance`): a measure
run for every model on every task, one JSON row each, printed as it comes and written to a file."""
from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from ..errors import InvalidValueError
from ..tasks import TaskSpec, get_task

#: A diagnostic: (model, task, episodes or None for its default) -> one JSON-able row.
Measure = Callable[..., dict[str, Any]]  # (model, task, episodes, **options) -> a row


def babyai_card(task: str, measure: str) -> TaskSpec:
    """The task's card; a task of another domain is refused, naming the `measure` ("pickups are
    counted", ...)."""
    card = get_task(task)
    if card.domain != "babyai":
        raise InvalidValueError(f"{task}: {measure} on BabyAI levels only, not {card.domain!r}")
    return card


def breakout_card(task: str, measure: str) -> TaskSpec:
    """Breakout's card; another task is refused, naming the `measure` ("serves are measured",
    ...): only Breakout has a RAM table that says where the ball is."""
    card = get_task(task)
    if card.name != "atari/breakout":
        raise InvalidValueError(f"{task}: {measure} on atari/breakout only (the task whose RAM table says "
                                "where the ball is), not here")
    return card


def babyai_episodes(task: str, measure: str, episodes: int | None) -> tuple[TaskSpec, list[tuple[int, float]]]:
    """The level's card and the harness jobs a diagnostic replays: the card's first `episodes`
    seeds (all by default) at its first target return."""
    card = babyai_card(task, measure)
    target = card.evaluation.target_returns[0]
    return card, [(int(seed), target) for seed in list(card.evaluation.seeds)[:episodes]]


def named_models(paths: Sequence[Path], bot: bool = False) -> Iterator[tuple[str, Any]]:
    """Each model directory (save_pretrained format) loaded for evaluation, with its name: a
    run's final model (`<run>/model`) is named after its run. With `bot`, the path `bot` stands
    for the task's scripted behaviour policy and is yielded as the string "bot"."""
    from transformers import AutoModel

    for path in paths:
        if bot and str(path) == "bot":
            yield "bot", "bot"
            continue
        yield (path.parent.name if path.name == "model" else path.name), AutoModel.from_pretrained(path).eval()


def tasks_with_heads(name: str, model: Any, tasks: Sequence[str]) -> list[str]:
    """The `tasks` the model has a head for, each by its card's name (the bot plays every task):
    a single-task model among the `--models` is measured on its own task only, and one with none
    of them is refused, naming what it has."""
    names = [get_task(task).name for task in tasks]
    if isinstance(model, str):
        return names
    kept = [task for task in names if task in model.config.task_names]
    if not kept:
        raise InvalidValueError(f"model {name!r} has no head for any of {names}; its tasks are "
                                f"{list(model.config.task_names)}")
    for task in sorted(set(names) - set(kept)):
        print(f"{name}: no head for {task}, skipped", file=sys.stderr, flush=True)
    return kept


def diagnostic_main(description: str, measure: Measure, argv: Sequence[str] | None, *, tasks_help: str,
                    episodes_help: str, bot: str | None = None, data_quality: bool = False) -> int:
    """Parse `--task` (repeatable), `--models`, `--episodes` and `--out`, then run `measure` on
    every (model, task) pair in that order. `bot`, where given, names the scripted behaviour
    policy that `--models bot` stands for (the measure receives the string "bot"). With
    `data_quality`, `--quality` names the dataset the measure reads (its `quality=`)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--task", action="append", required=True, help=tasks_help)
    parser.add_argument("--models", nargs="+", required=True, help="model directories (save_pretrained format)"
                        + (f", or bot for {bot}" if bot else ""))
    parser.add_argument("--episodes", type=int, default=None, help=episodes_help)
    parser.add_argument("--out", type=Path, default=None, help="write the rows to this JSON file")
    if data_quality:
        parser.add_argument("--quality", default="expert", help="the dataset quality whose held-out episodes are read")
    args = parser.parse_args(argv)
    options = {"quality": args.quality} if data_quality else {}
    rows = []
    for name, model in named_models(list(map(Path, args.models)), bot=bot is not None):
        for task in tasks_with_heads(name, model, args.task):
            row = {"model": name, **measure(model, task, args.episodes, **options)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    return 0
