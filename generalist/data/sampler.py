"""The mixed window sampler: batches of K-step windows drawn from a weighted mixture of tasks.

Decisions (the paper leaves them open; docs/data.md, "The mixed window sampler"):

- **Windows end at a uniformly drawn timestep.** For a task, a timestep is drawn uniformly over
  all timesteps of all its episodes (so long episodes weigh in proportion to their length) and
  the window is that step with the K - 1 steps before it. Near an episode start fewer exist:
  the window is **left-padded** (zeros, `attention_mask` False). Every timestep is thus equally
  often the last position, the one acted on at inference, and windows never cross episodes.
- **Return-to-go** is the undiscounted sum of the episode's rewards from that step on, raw (the
  model divides by the task's return scale). An episode cut short (truncated, e.g. the last one
  of a replay buffer) counts only the rewards it has.
- **Mixture**: task i is drawn with probability proportional to `weight_i ** (1 / temperature)`:
  temperature 1 keeps the weights, larger flattens towards uniform, smaller sharpens.
- **`mixed=False` (default): single-task micro-batches**, one task per batch drawn from the
  mixture; `mixed=True`: each window's task is drawn independently, so a batch holds several
  sub-batches. Single-task batches trained faster per window here (the model pads every task of
  a mixed batch to the longest observation); docs/data.md has the measurement.
- **Counterfactual windows** (a task's `counterfactual_fractions` f > 0, BabyAI `counterfactual` data):
  each window is, with probability f, shown its episode's other mission at every step, and its
  targets (`labels`) are the bot's actions for that mission from the window's states
  (generalist.data.counterfactual); its action inputs stay the ones taken. Steps without such an
  action take no loss. The other windows' labels are their actions.
- **Determinism**: batch `i` of process `rank` is a pure function of `(seed, i * world_size +
  rank)`. Each Accelerate process gets its own stream, the processes together see exactly the
  batches one process would, resuming at step n costs nothing (`start=n`), and DataLoader
  workers take every `num_workers`-th batch, so the stream is the same for any number of workers.
"""
from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np
import torch

from generalist.data.schema import (
    COUNTERFACTUAL_ACTIONS,
    COUNTERFACTUAL_MISSION,
    EPISODE_OBSERVATION_COLUMNS,
    NO_COUNTERFACTUAL,
    OBSERVATION_COLUMNS,
    first_steps,
)
from generalist.data.storage import EpisodeTable
from generalist.errors import InvalidValueError
from generalist.model_inputs import IGNORE_INDEX, LABELS
from generalist.tasks import TaskSpec, get_task

#: A task's sub-batch of raw windows: numpy arrays `[b, K, ...]` (missions: nested lists of str).
Windows = dict[str, Any]


def returns_to_go(rewards: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Undiscounted return-to-go of every step of consecutive episodes (`offsets`: episode starts
    plus the total). Suffix sums are taken in float64 over the flat array, then split per episode."""
    suffix = np.cumsum(rewards[::-1].astype(np.float64))[::-1]
    after_episode = np.append(suffix, 0.0)[offsets[1:]]  # the suffix sum just past each episode
    return (suffix - np.repeat(after_episode, np.diff(offsets))).astype(np.float32)


def mixture_probabilities(weights: Mapping[str, float], temperature: float = 1.0) -> dict[str, float]:
    """`weight ** (1 / temperature)`, normalised. Weights must be positive and finite."""
    if not weights:
        raise ValueError("a mixture needs at least one task")
    if not (np.isfinite(temperature) and temperature > 0):
        raise ValueError(f"temperature must be a positive number, got {temperature}")
    for task, w in weights.items():
        if not (np.isfinite(w) and w > 0):
            raise ValueError(f"mixture weight of {task!r} must be positive and finite, got {w}")
    scaled = np.asarray(list(weights.values()), np.float64) ** (1.0 / temperature)
    return dict(zip(weights, (scaled / scaled.sum()).tolist()))


def heldout_split(num_episodes: int, fraction: float = 0.1, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(training, held-out) episode indices of a dataset: a seeded random `fraction` of the
    episodes (at least one) is held out. Random rather than the last episodes, because collectors
    write episodes in order (a replay buffer's last episodes are its best)."""
    if not 0 < fraction < 1:
        raise ValueError(f"the held-out fraction must lie in (0, 1), got {fraction}")
    if num_episodes < 2:
        raise ValueError(f"a dataset of {num_episodes} episode(s) cannot be split into training and held-out parts")
    order = np.random.default_rng(seed).permutation(num_episodes)
    k = max(1, round(fraction * num_episodes))
    return np.sort(order[k:]), np.sort(order[:k])


class _TaskWindows:
    """Draws windows from one task's episodes (flat memory-mapped steps, return-to-go precomputed)."""

    def __init__(self, table: EpisodeTable, task: TaskSpec, episodes: np.ndarray | None = None,
                 counterfactual_fraction: float = 0.0) -> None:
        self.task = task
        self.counterfactual_fraction = counterfactual_fraction
        if counterfactual_fraction > 0:
            missing = [c for c in (COUNTERFACTUAL_MISSION, COUNTERFACTUAL_ACTIONS) if c not in table.column_names]
            if missing:
                raise InvalidValueError(
                    f"{task.name}: counterfactual_fraction={counterfactual_fraction} needs the dataset's column "
                    f"{missing[0]!r}, which {table.name!r} lacks (collect it with `generalist collect --task "
                    f"{task.name} --quality counterfactual`)")
            self.other_missions = table.episode_values(COUNTERFACTUAL_MISSION)
            self.counterfactual_actions = table.steps(COUNTERFACTUAL_ACTIONS)
        self.actions = table.steps("actions")
        self.observations = {c: table.steps(c) for c in OBSERVATION_COLUMNS[task.domain]}
        self.episode_observations = {c: table.episode_values(c) for c in EPISODE_OBSERVATION_COLUMNS[task.domain]}
        self.returns_to_go = returns_to_go(table.steps("rewards").to_numpy(), self.actions.offsets)
        self.first_steps = first_steps(table)  # a handover row's timesteps continue the model's steps
        # Observations have one more step per episode than actions: step t of episode e is
        # observation number obs_offsets[e] + t.
        self.obs_offsets = self.actions.offsets + np.arange(len(self.actions.offsets))
        if len(self.actions) == 0:
            raise ValueError(f"dataset {table.name!r} has no steps to sample")
        # The steps windows may end at: every step, or only those of the chosen episodes.
        self.steps = None if episodes is None else np.concatenate(
            [np.arange(self.actions.offsets[e], self.actions.offsets[e + 1]) for e in np.asarray(episodes)])

    def sample(self, rng: np.random.Generator, n: int, context_length: int) -> Windows:
        offsets = self.actions.offsets
        if self.steps is None:
            last = rng.integers(0, len(self.actions), size=n)
        else:
            last = self.steps[rng.integers(0, len(self.steps), size=n)]
        episode = np.searchsorted(offsets, last, side="right") - 1
        t = (last - offsets[episode])[:, None] + np.arange(1 - context_length, 1)  # [n, K] episode steps
        valid = t >= 0
        t = np.where(valid, t, 0)
        action_index = offsets[episode][:, None] + t
        observations: dict[str, Any] = {}
        for name, column in self.observations.items():
            observations[name] = column.take(self.obs_offsets[episode][:, None] + t)
            observations[name][~valid] = 0
        for name, values in self.episode_observations.items():
            observations[name] = [[values[e] if v else "" for v in row] for e, row in zip(episode.tolist(), valid)]
        actions = self.actions.take(action_index)
        actions[~valid] = 0
        rtg = self.returns_to_go[action_index]
        rtg[~valid] = 0.0
        timesteps = np.where(valid, t + self.first_steps[episode][:, None], 0)
        windows = {"observations": observations, "actions": actions, "returns_to_go": rtg,
                   "timesteps": timesteps.astype(np.int64), "attention_mask": valid}
        if self.counterfactual_fraction > 0:
            self._swap_missions(windows, rng.random(n) < self.counterfactual_fraction, episode, action_index)
        return windows

    def _swap_missions(self, windows: Windows, swapped: np.ndarray, episode: np.ndarray,
                       action_index: np.ndarray) -> None:
        """The counterfactual windows (module docstring): the `swapped` rows get their episode's
        other mission and the bot's actions for it as labels; every row gets `labels`."""
        labels = windows["actions"].copy()
        other = self.counterfactual_actions.take(action_index[swapped])
        labels[swapped] = np.where(other == NO_COUNTERFACTUAL, IGNORE_INDEX, other)
        windows[LABELS] = labels
        missions = windows["observations"]["mission"]
        for row in np.flatnonzero(swapped):
            mission = self.other_missions[episode[row]]
            missions[row] = [mission if m else "" for m in missions[row]]


class WindowSampler:
    """Batches of `batch_size` windows of `context_length` steps over a mixture of task datasets.

    Args:
        tables: `{task name: EpisodeTable}` (see `generalist.data.load_episodes`).
        context_length: K, the steps per window.
        batch_size: windows per batch (per process).
        weights: relative task weights (default equal); see `mixture_probabilities`.
        temperature: mixture temperature.
        mixed: draw each window's task independently (several tasks per batch) instead of one
            task per batch.
        seed, rank, world_size: the stream (see the module docstring).
        episodes: optional `{task: episode indices}` to sample from (e.g. the training part of
            `heldout_split`); tasks not named use every episode.
        counterfactual_fractions: optional `{task: f}`: the probability that a window of the task is
            a counterfactual window (module docstring), whose data must then have the counterfactual
            columns; tasks not named have none.
    """

    def __init__(self, tables: Mapping[str, EpisodeTable], context_length: int, batch_size: int, *,
                 weights: Mapping[str, float] | None = None, temperature: float = 1.0, mixed: bool = False,
                 seed: int = 0, rank: int = 0, world_size: int = 1,
                 episodes: Mapping[str, np.ndarray] | None = None,
                 counterfactual_fractions: Mapping[str, float] | None = None) -> None:
        if context_length < 1 or batch_size < 1:
            raise ValueError(f"context_length and batch_size must be positive, got {context_length}, {batch_size}")
        if not 0 <= rank < world_size:
            raise ValueError(f"rank must lie in [0, world_size={world_size}), got {rank}")
        fractions = dict(counterfactual_fractions or {})
        for task, f in fractions.items():
            if task not in tables or not 0 <= f <= 1:
                raise ValueError(f"counterfactual fraction of {task!r}: expected a task of the mixture "
                                 f"{sorted(tables)} and a probability in [0, 1], got {f}")
        weights = dict(weights) if weights is not None else {task: 1.0 for task in tables}
        if set(weights) != set(tables):
            raise ValueError(f"weights name tasks {sorted(weights)} but datasets are given for {sorted(tables)}")
        self.probabilities = mixture_probabilities(weights, temperature)
        self.tasks = list(self.probabilities)
        self._p = np.asarray([self.probabilities[t] for t in self.tasks])
        episodes = episodes or {}
        self._sources = {task: _TaskWindows(tables[task], get_task(task), episodes.get(task), fractions.get(task, 0.0))
                         for task in self.tasks}
        self.context_length, self.batch_size, self.mixed = context_length, batch_size, mixed
        self.seed, self.rank, self.world_size = seed, rank, world_size

    def batch(self, index: int) -> dict[str, Windows]:
        """Batch number `index` of this process's stream: `{task: Windows}` in mixture order."""
        rng = np.random.default_rng([self.seed, index * self.world_size + self.rank])
        if self.mixed:
            counts = rng.multinomial(self.batch_size, self._p)
        else:
            counts = np.zeros(len(self.tasks), np.int64)
            counts[rng.choice(len(self.tasks), p=self._p)] = self.batch_size
        return {task: self._sources[task].sample(rng, int(n), self.context_length)
                for task, n in zip(self.tasks, counts) if n}


class WindowDataset(torch.utils.data.IterableDataset):
    """The sampler's batches `start, start + 1, ...` (up to `stop`, exclusive, or endless without
    it) for `torch.utils.data.DataLoader(dataset, batch_size=None)`.

    Batches are already whole (the sampler batches), so the DataLoader must not batch again.
    With `num_workers=n` worker w yields batches `start + w, start + w + n, ...`, which the
    DataLoader interleaves back into `start, start + 1, ...`. `collate` (e.g. a
    `generalist.data.WindowCollator`) turns raw windows into the model batch inside the workers.
    A stream with a `stop` ends, so its workers exit on their own instead of being torn down
    while they prefetch past the last batch a consumer takes.
    """

    def __init__(self, sampler: WindowSampler, collate: Callable[[dict[str, Windows]], Any] | None = None,
                 start: int = 0, stop: int | None = None) -> None:
        super().__init__()
        if stop is not None and stop < start:
            raise ValueError(f"WindowDataset: stop={stop} is before start={start}; expected stop >= start")
        self.sampler, self.collate, self.start, self.stop = sampler, collate, start, stop

    def __iter__(self) -> Iterator[Any]:
        info = torch.utils.data.get_worker_info()
        worker, workers = (info.id, info.num_workers) if info is not None else (0, 1)
        first = self.start + worker
        indices = itertools.count(first, workers) if self.stop is None else range(first, self.stop, workers)
        for index in indices:
            windows = self.sampler.batch(index)
            yield self.collate(windows) if self.collate is not None else windows
