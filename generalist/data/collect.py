"""Collectors: every dataset the project trains on is made here, seeded, through `collect`.

No public offline RL data can be downloaded here, so the project builds its own the way D4RL
and JAT did. Qualities per domain:

| domain | quality         | source |
|--------|-----------------|--------|
| babyai | `expert`        | minigrid's `BabyAIBot` demonstrations |
| babyai | `contrast`      | every layout twice: the bot for the level's mission and for one naming other objects of the room (`generalist.data.contrast`) |
| babyai | `counterfactual` | the bot's episodes, every step also labelled with the bot's action there for another mission of the layout (`generalist.data.counterfactual`) |
| babyai | `handover`      | a trained model plays, the bot takes over: DAgger-style recovery data (`generalist.data.handover`) |
| mujoco | `medium`        | SAC behaviour policy stopped at about a third of the expert return (D4RL), rolled out |
| mujoco | `medium-replay` | that SAC run's replay buffer up to the stopping point (D4RL) |
| mujoco | `expert`        | the same SAC run trained longer, rolled out |
| atari  | `expert`        | the scripted RAM expert (Pong, Breakout: `generalist.data.scripted_atari`), else a PPO behaviour policy over a 4-frame stack, rolled out epsilon-greedy |
| atari  | `mixed`         | the same expert epsilon-greedy with epsilon 0.25 (in the spirit of DQN-Replay's data) |
| any    | `random`        | uniform random actions (also gives the random reference score) |

Episode i of a collection resets with a seed drawn from `(seed, i)` and seeds its policy's
randomness from the same number, so an episode does not depend on how many worker processes
collected it: `workers` changes the speed, never the data. Behaviour policies are saved under
`<home>/policies/<task>/` (safetensors weights plus a JSON card; no pickles) so data can be
regenerated without retraining.

Sizes: `SIZES` holds what this 2-core machine affords and the published full sizes (D4RL's
medium is 1M transitions); `full=True` (`--full`) switches to the latter.

Behaviour policies and how they act are `generalist.data.policies`; training them is
`generalist.data.behaviour`.
"""
from __future__ import annotations

import argparse
import logging
import math
import multiprocessing
import shlex
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from generalist import checks
from generalist.data.behaviour import train_ppo, train_sac
from generalist.data.contrast import ContrastCounts, contrast_episodes
from generalist.data.counterfactual import CounterfactualCounts, counterfactual_episodes
from generalist.data.handover import DEFAULT_MODEL_STEPS, HandoverCounts, handover_episodes
from generalist.data.policies import (
    EpisodeRecorder,
    PolicySpec,
    episode_seed,
    find_policy,
    policy_files,
    read_policy_card,
)
from generalist.data.schema import Episode
from generalist.data.storage import dataset_dir, save_episodes
from generalist.errors import InvalidValueError
from generalist.tasks import TaskSpec, get_task

logger = logging.getLogger(__name__)

QUALITIES: dict[str, tuple[str, ...]] = {
    "babyai": ("expert", "contrast", "counterfactual", "handover", "random"),
    "mujoco": ("medium", "medium-replay", "expert", "random"),
    "atari": ("expert", "mixed", "random"),
}


@dataclass(frozen=True)
class Size:
    """An amount of data or training: `unit` ('steps' or 'episodes') on this machine and at full size."""

    unit: str
    default: int
    full: int
    full_source: str


#: Collection sizes per (domain, quality). medium-replay has none: it is the whole replay buffer.
SIZES: dict[tuple[str, str], Size] = {
    ("babyai", "expert"): Size("episodes", 1_000, 100_000, "a tenth of the 1M bot demonstrations per level that "
                               "BabyAI's imitation-learning baselines use"),
    ("babyai", "random"): Size("episodes", 1_000, 100_000, "as babyai expert"),
    ("babyai", "handover"): Size("episodes", 1_000, 100_000, "as babyai expert"),
    ("babyai", "contrast"): Size("episodes", 1_000, 100_000, "as babyai expert (rows: two per layout)"),
    ("babyai", "counterfactual"): Size("episodes", 1_000, 100_000, "as babyai expert"),
    ("mujoco", "random"): Size("steps", 10_000, 1_000_000, "D4RL random (1M transitions)"),
    ("mujoco", "medium"): Size("steps", 20_000, 1_000_000, "D4RL medium (1M transitions)"),
    ("mujoco", "expert"): Size("steps", 20_000, 1_000_000, "D4RL expert (1M transitions)"),
    ("atari", "random"): Size("steps", 10_000, 1_000_000, "1M agent steps"),
    ("atari", "expert"): Size("steps", 10_000, 1_000_000, "1M agent steps (DQN-Replay holds 50M per game)"),
    ("atari", "mixed"): Size("steps", 10_000, 1_000_000, "1M agent steps (DQN-Replay holds 50M per game)"),
}

#: Behaviour-policy training in environment steps. SAC: `medium` stops at the target return or
#: after this many steps, `expert` trains this long. PPO: `expert` trains this many agent steps.
TRAINING: dict[tuple[str, str], Size] = {
    ("mujoco", "medium"): Size("steps", 100_000, 1_000_000, "D4RL: SAC until about 1/3 of expert return"),
    ("mujoco", "expert"): Size("steps", 300_000, 1_000_000, "D4RL: SAC trained to completion (1M steps)"),
    ("atari", "expert"): Size("steps", 200_000, 10_000_000, "PPO paper: 40M frames = 10M agent steps"),
}

#: Epsilon-greedy noise of the Atari behaviour policies when none is given, per (source, quality):
#: the scripted expert's data is its own play (its card's return), PPO's expert data keeps the
#: usual evaluation epsilon 0.05, `mixed` is epsilon 0.25 on either.
ATARI_EPSILON: dict[tuple[str, str], float] = {("scripted", "expert"): 0.0, ("ppo", "expert"): 0.05,
                                               ("scripted", "mixed"): 0.25, ("ppo", "mixed"): 0.25}

_WORKER_RECORDER: EpisodeRecorder | None = None
#: Episodes per task sent to a worker: many tiny BabyAI episodes amortise the inter-process
#: transfer, one Atari episode (tens of MB of frames) at a time bounds memory.
_CHUNK_EPISODES = {"babyai": 32, "mujoco": 4, "atari": 1}


def _init_worker(task_name: str, policy: PolicySpec, max_steps: int | None) -> None:
    global _WORKER_RECORDER
    torch.set_num_threads(1)  # workers share the cores; one intra-op thread each
    _WORKER_RECORDER = EpisodeRecorder(task_name, policy, max_steps)


def _run_in_worker(seeds: Sequence[int]) -> list[Episode]:
    assert _WORKER_RECORDER is not None, "worker not initialised"
    return _WORKER_RECORDER.run(seeds)


def generate_episodes(task: str | TaskSpec, policy: PolicySpec, seed: int, *, episodes: int | None = None,
                      steps: int | None = None, workers: int = 1, max_episode_steps: int | None = None,
                      ) -> Iterator[Episode]:
    """Episodes of `policy`, in order, until `episodes` episodes or at least `steps` steps.

    Whole episodes only: a `steps` collection ends with the episode that reaches the count.
    With `workers > 1` episodes are rolled out in that many spawned processes (chunks of seeds,
    results in seed order), so the stream is the same as with one worker. At most `4 * workers`
    chunks are in flight, which bounds the memory held by finished, unsaved episodes.
    """
    if (episodes is None) == (steps is None):
        raise ValueError("give exactly one of episodes= or steps=")
    task = get_task(task)
    chunk = _CHUNK_EPISODES[task.domain]
    if episodes is not None:  # small collections still spread over every worker
        chunk = max(1, min(chunk, math.ceil(episodes / workers)))
    rounds = _chunks(seed, chunk, episodes)
    done_steps = done_episodes = 0
    with _Executor(task.name, policy, max_episode_steps, workers) as run:
        for seed_round in _rounds(rounds, max(1, workers) * 4):
            for result in run(seed_round):
                for episode in result:
                    yield episode
                    done_episodes += 1
                    done_steps += len(episode["actions"])
                    if done_episodes == episodes or steps is not None and done_steps >= steps:
                        return


def _chunks(seed: int, size: int, limit: int | None) -> Iterator[list[int]]:
    index = 0
    while limit is None or index < limit:
        stop = index + size if limit is None else min(index + size, limit)
        yield [episode_seed(seed, i) for i in range(index, stop)]
        index = stop


def _rounds(chunks: Iterator[list[int]], per_round: int) -> Iterator[list[list[int]]]:
    """Group seed chunks so a bounded amount of work is in flight (steps collections are open-ended)."""
    while batch := [c for _, c in zip(range(per_round), chunks)]:
        yield batch


class _Executor:
    """`run(list of seed chunks) -> results in order`, inline for one worker, else in processes."""

    def __init__(self, task_name: str, policy: PolicySpec, max_steps: int | None, workers: int) -> None:
        self.args, self.workers = (task_name, policy, max_steps), workers

    def __enter__(self) -> Callable[[list[list[int]]], Iterable[list[Episode]]]:
        if self.workers <= 1:
            roller = EpisodeRecorder(*self.args)
            self.pool = None
            return lambda chunks: map(roller.run, chunks)
        self.pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_init_worker, initargs=self.args)
        return lambda chunks: self.pool.map(_run_in_worker, chunks)

    def __exit__(self, *exc: Any) -> None:
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)


# ----------------------------------------------------------------------------------------------
# The one entry point.
# ----------------------------------------------------------------------------------------------


def _command(task: TaskSpec, quality: str, options: dict[str, Any]) -> str:
    """The `generalist collect` command line that regenerates this collection."""
    parts = ["generalist", "collect", "--task", task.name, "--quality", quality]
    for key, value in options.items():
        if value is None or value is False:
            continue
        flag = "--" + key.replace("_", "-")
        parts += [flag] if value is True else [flag, str(value)]
    return shlex.join(parts)


def check_quality(task: str | TaskSpec, quality: str) -> TaskSpec:
    """The task's spec, once `quality` is known to be one of its domain's qualities."""
    spec = get_task(task)
    if quality not in QUALITIES[spec.domain]:
        raise InvalidValueError(f"{spec.name}: unknown quality {quality!r}; expected one of {QUALITIES[spec.domain]}")
    return spec


def collect(task: str | TaskSpec, quality: str, *, episodes: int | None = None, steps: int | None = None,
            seed: int = 0, workers: int = 1, full: bool = False, max_episode_steps: int | None = None,
            epsilon: float | None = None, train_steps: int | None = None, medium_target: float | None = None,
            learning_starts: int = 10_000, eval_every: int = 5_000, retrain: bool = False, model: str | None = None,
            handover_steps: int | None = None) -> Path:
    """Collect the `quality` dataset of `task` and save it with its data card; returns its directory.

    Args:
        episodes / steps: the size (at most one; default `SIZES`, or its full size with `full`).
        seed: seeds every episode (see `episode_seed`) and any behaviour-policy training.
        workers: processes recording episodes (the data does not depend on it).
        max_episode_steps: cap on episode length below the card's time limit (tests, short demos).
        epsilon: the Atari expert's epsilon-greedy noise (default `ATARI_EPSILON` of the source
            and quality: 0 for the scripted expert, 0.05 for PPO, 0.25 for `mixed`).
        train_steps: behaviour-policy training budget (default `TRAINING`, or its full size).
        medium_target: SAC return at which the medium policy is taken (default expert / 3).
        learning_starts: SAC's random-action warm-up steps.
        eval_every: SAC's in-training evaluation interval, the granularity at which the medium
            point is found (Hopper's return can double within 5,000 steps).
        retrain: train the behaviour policy even if a saved one exists.
        model / handover_steps: `handover` only: the trained model that plays first, and the
            bound on its steps before the bot takes over (default `DEFAULT_MODEL_STEPS`).
    """
    task = check_quality(task, quality)
    if (quality == "handover") != (model is not None) or (handover_steps is not None and quality != "handover"):
        raise InvalidValueError(f"{task.name}: model= and handover_steps= are for the handover quality, which needs "
                                f"model= (got quality {quality!r}, model {model!r})")
    if episodes is not None and steps is not None:
        raise InvalidValueError("give at most one of episodes= or steps=")
    for value, where in ((episodes, "episodes"), (steps, "steps"), (workers, "workers"),
                         (max_episode_steps, "max_episode_steps"), (handover_steps, "handover_steps")):  # 0 episodes would save an empty folder
        checks.require(value, checks.optional(checks.integer(1)), f"{task.name}: {where}")
    if task.domain == "atari" and quality != "random" and epsilon is None:
        epsilon = ATARI_EPSILON[(_atari_source(task, retrain), quality)]
    command = _command(task, quality, dict(
        episodes=episodes, steps=steps, seed=seed, workers=workers, full=full, max_episode_steps=max_episode_steps,
        epsilon=epsilon if task.domain == "atari" and quality != "random" else None, train_steps=train_steps,
        **(dict(medium_target=medium_target, learning_starts=learning_starts, eval_every=eval_every)
           if task.domain == "mujoco" and quality != "random" else {}), retrain=retrain, model=model,
        handover_steps=handover_steps))
    sac = dict(medium_target=medium_target, learning_starts=learning_starts, eval_every=eval_every, restart=retrain,
               command=command)
    training = TRAINING.get((task.domain, {"medium-replay": "medium", "mixed": "expert"}.get(quality, quality)))
    budget = train_steps or (training and (training.full if full else training.default))

    if quality == "medium-replay":  # the replay buffer is a by-product of training to medium
        if episodes is not None or steps is not None:
            raise ValueError("medium-replay is the SAC replay buffer up to the medium policy: its size is set by "
                             "train_steps (--train-steps) and the medium target, not by episodes/steps")
        train_sac(task, seed, "medium", budget, **sac)
        return dataset_dir(task, quality)
    if quality == "handover":
        if workers != 1 or max_episode_steps is not None:
            raise InvalidValueError(f"{task.name}: handover data is collected in one process over the card's time "
                                    f"limit; workers= and max_episode_steps= do not apply")
        return _collect_handover(task, model, episodes, steps, seed, handover_steps, command, full)
    if quality == "contrast":
        return _collect_contrast(task, episodes, steps, seed, command, full, workers, max_episode_steps)
    if quality == "counterfactual":
        return _collect_counterfactual(task, episodes, steps, seed, command, full, workers, max_episode_steps)
    policy, source = _policy_for(task, quality, seed, budget, epsilon, retrain, sac)
    size = SIZES[(task.domain, quality)]
    if episodes is None and steps is None:
        episodes, steps = (size.full if full else size.default, None) if size.unit == "episodes" else \
            (None, size.full if full else size.default)
    collected = generate_episodes(task, policy, seed, episodes=episodes, steps=steps, workers=workers,
                                  max_episode_steps=max_episode_steps)
    unit, requested = ("episodes", episodes) if episodes is not None else ("steps", steps)
    return save_episodes(task, quality, collected, {
        "source": source, "seed": seed, "command": command, "workers": workers,
        "max_episode_steps": max_episode_steps or task.max_episode_steps,
        "sizes": _sizes_card(unit, requested, size)})


def _collect_handover(task: TaskSpec, model: str, episodes: int | None, steps: int | None, seed: int,
                      handover_steps: int | None, command: str, full: bool) -> Path:
    """The `handover` dataset (generalist.data.handover), counted in rows; one process, since the
    model plays every episode."""
    if steps is not None:
        raise InvalidValueError(f"{task.name}: handover data is sized in episodes (rows), not steps")
    size = SIZES[(task.domain, "handover")]
    episodes = episodes or (size.full if full else size.default)
    model_steps = handover_steps or DEFAULT_MODEL_STEPS
    counts = HandoverCounts()
    rows = list(handover_episodes(task, model, episodes, seed, model_steps, counts))  # small: BabyAI rows
    source = {"kind": "handover", "description": "a trained model plays 0..model_steps steps (uniform), then "
              "minigrid.utils.baby_ai_bot.BabyAIBot, which watched in advising mode, finishes; only the bot's "
              "steps are recorded", "model": str(model), "model_steps": model_steps, **counts.card()}
    return _save_rows(task, "handover", rows, source, seed, command, episodes, size)


def _collect_contrast(task: TaskSpec, episodes: int | None, steps: int | None, seed: int, command: str, full: bool,
                      workers: int, max_episode_steps: int | None) -> Path:
    """The `contrast` dataset (generalist.data.contrast), counted in rows (an even number: two a
    layout); one process over the card's time limit."""
    if steps is not None or workers != 1 or max_episode_steps is not None:
        raise InvalidValueError(f"{task.name}: contrast data is sized in episodes (rows, two a layout) and collected "
                                f"in one process over the card's time limit; steps=, workers= and max_episode_steps= "
                                f"do not apply")
    size = SIZES[(task.domain, "contrast")]
    episodes = episodes or (size.full if full else size.default)
    if episodes % 2:
        raise InvalidValueError(f"{task.name}: contrast data has two rows a layout, so episodes must be even, got "
                                f"{episodes}")
    counts = ContrastCounts()
    rows = list(contrast_episodes(task, episodes // 2, seed, counts))  # small: BabyAI rows
    source = {"kind": "contrast", "description": "minigrid.utils.baby_ai_bot.BabyAIBot on every layout twice: for "
              "the level's mission, then for one naming other objects of the room (generalist.data.contrast)",
              **counts.card()}
    return _save_rows(task, "contrast", rows, source, seed, command, episodes, size)


def _collect_counterfactual(task: TaskSpec, episodes: int | None, steps: int | None, seed: int, command: str,
                            full: bool, workers: int, max_episode_steps: int | None) -> Path:
    """The `counterfactual` dataset (generalist.data.counterfactual); one process over the card's
    time limit."""
    if steps is not None or workers != 1 or max_episode_steps is not None:
        raise InvalidValueError(f"{task.name}: counterfactual data is sized in episodes and collected in one process "
                                f"over the card's time limit; steps=, workers= and max_episode_steps= do not apply")
    size = SIZES[(task.domain, "counterfactual")]
    episodes = episodes or (size.full if full else size.default)
    counts = CounterfactualCounts()
    rows = list(counterfactual_episodes(task, episodes, seed, counts))  # small: BabyAI rows
    source = {"kind": "counterfactual", "description": "minigrid.utils.baby_ai_bot.BabyAIBot for the level's mission; "
              "at every step a copy of it plans once for another mission of the layout drawn at the reset "
              "(generalist.data.counterfactual)", **counts.card()}
    return _save_rows(task, "counterfactual", rows, source, seed, command, episodes, size, counterfactual=True)


def _save_rows(task: TaskSpec, quality: str, rows: list[Episode], source: dict[str, Any], seed: int, command: str,
               episodes: int, size: Size, counterfactual: bool = False) -> Path:
    """Save BabyAI rows that one process made over the card's time limit (handover, contrast,
    counterfactual: then with its columns)."""
    return save_episodes(task, quality, rows, {
        "source": source, "seed": seed, "command": command, "workers": 1, "max_episode_steps": task.max_episode_steps,
        "sizes": _sizes_card("episodes", episodes, size)}, counterfactual=counterfactual)


def _sizes_card(unit: str, requested: int, size: Size) -> dict[str, Any]:
    """The data card's `sizes`: what was collected, the full size, and the caveat when smaller."""
    at_full_size = unit == size.unit and requested >= size.full
    return {"unit": unit, "requested": requested, "full_size": f"{size.full} {size.unit}",
            "full_size_source": size.full_source,
            "caveat": None if at_full_size else f"reduced size for a 2-core CPU machine ({requested} {unit}; "
            f"full size {size.full} {size.unit}, `--full`)"}


def _atari_source(task: TaskSpec, retrain: bool) -> str:
    """Where an Atari expert comes from: 'ppo' when a trained PPO policy is found (your own under
    `<home>/policies/` or a shipped one) or `retrain` asks to train one, else 'scripted' when the
    game has a scripted expert (`generalist.data.scripted_atari`), else 'ppo' (trained first)."""
    from generalist.data.scripted_atari import has_scripted_expert

    if retrain or find_policy(task, "ppo") is not None or not has_scripted_expert(task.name):
        return "ppo"
    return "scripted"


def _policy_for(task: TaskSpec, quality: str, seed: int, budget: int | None, epsilon: float | None, retrain: bool,
                sac: dict[str, Any]) -> tuple[PolicySpec, dict[str, Any]]:
    """The behaviour policy of a quality (training it if needed) and its description for the card;
    `sac` holds `train_sac`'s options (and the command, which PPO's card records too)."""
    if quality == "random":
        return PolicySpec("random"), {"kind": "random", "description": "uniform random actions"}
    if task.domain == "babyai":
        return PolicySpec("babyai-bot"), {"kind": "babyai-bot", "description": "minigrid.utils.baby_ai_bot.BabyAIBot"}
    if task.domain == "atari" and _atari_source(task, retrain) == "scripted":
        from generalist.data.scripted_atari import scripted_card

        return PolicySpec("scripted", epsilon=epsilon or 0.0), {"kind": "scripted", **scripted_card(task.name),
                                                                 "epsilon": epsilon or 0.0}
    name = "ppo" if task.domain == "atari" else f"sac-{quality}"
    weights = None if retrain else find_policy(task, name)
    if weights is None:
        if task.domain == "atari":
            train_ppo(task, seed, budget, command=sac["command"])
        else:
            train_sac(task, seed, quality, budget, **sac)
        weights = policy_files(task, name)[0]
    card = {"kind": name.split("-")[0], **read_policy_card(weights), "path": str(weights)}
    if task.domain == "atari":
        return PolicySpec("ppo", str(weights), epsilon=epsilon, deterministic=True), {**card, "epsilon": epsilon}
    return PolicySpec("sac", str(weights)), card


# ----------------------------------------------------------------------------------------------
# Command line (scripts/collect.py and `generalist collect`).
# ----------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="generalist collect",
                                     description="Collect an offline dataset into $GENERALIST_HOME (see docs/data.md).",
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="qualities: " + "; ".join(f"{d}: {', '.join(q)}" for d, q in QUALITIES.items()))
    parser.add_argument("--task", required=True, nargs="+", help="task name(s), e.g. mujoco/hopper")
    parser.add_argument("--quality", required=True, help="dataset quality (see below)")
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--episodes", type=checks.count(1), help="number of episodes (default: the quality's size)")
    size.add_argument("--steps", type=checks.count(1), help="number of steps, whole episodes (default: the quality's size)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=checks.count(1), default=1, help="processes recording episodes")
    parser.add_argument("--full", action="store_true", help="the published full sizes instead of this machine's")
    parser.add_argument("--max-episode-steps", type=checks.count(1), help="cap episode length below the task's time limit")
    parser.add_argument("--epsilon", type=float, help="epsilon-greedy noise of the Atari expert (default: 0 for "
                        "the scripted expert, 0.05 for PPO, 0.25 for mixed)")
    parser.add_argument("--train-steps", type=int, help="behaviour-policy training budget")
    parser.add_argument("--medium-target", type=float, help="SAC medium return (default: expert reference / 3)")
    parser.add_argument("--learning-starts", type=int, default=10_000, help="SAC random warm-up steps")
    parser.add_argument("--eval-every", type=checks.count(1), default=5_000, help="SAC evaluation interval: the medium point's "
                        "granularity")
    parser.add_argument("--retrain", action="store_true", help="retrain the behaviour policy even if saved")
    parser.add_argument("--model", help="handover: the trained model (directory) that plays before the bot takes over")
    parser.add_argument("--handover-steps", type=checks.count(1), help="handover: the most steps the model plays "
                        f"before the bot takes over (uniform from 0; default {DEFAULT_MODEL_STEPS})")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """`generalist collect ...`: collect one quality for one or more tasks; prints each directory."""
    args = vars(build_parser().parse_args(argv))
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    tasks, quality = args.pop("task"), args.pop("quality")
    for task in tasks:  # every name and quality checked before the first (possibly hours-long) collection
        check_quality(task, quality)
    for task in tasks:
        print(collect(task, quality, **args))
    return 0
