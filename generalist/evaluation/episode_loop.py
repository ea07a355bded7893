"""The episode loop: a batched policy in a vector environment, over seeded episodes.

`run_episodes` drives any `generalist.policy.Policy` (a model through `rollout.ModelPolicy`, the
uniform `RandomPolicy`, or another library's policy, see generalist/integrations/harness.py);
`evaluate_task` is one task's evaluation with the card's protocol, nothing written.
"""
from __future__ import annotations

import dataclasses
import time
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import checks
from ..envs import make_vec_env
from ..modeling_pdit import PDiTForMultiTask
from ..policy import Policy, RandomPolicy
from ..rollout import ModelPolicy
from ..tasks import TaskSpec, get_task
from .statistics import success, summarize

#: Environments an evaluation batches by default (the harness, its CLI and the diagnostics that
#: replay its episodes): the batch changes the speed, never the episodes.
DEFAULT_NUM_ENVS = 16


@dataclasses.dataclass
class Timing:
    """Where an evaluation's time went: environment steps and resets vs policy calls."""

    env_steps: int = 0
    env_seconds: float = 0.0
    policy_seconds: float = 0.0

    @property
    def steps_per_second(self) -> float:
        return self.env_steps / max(self.env_seconds + self.policy_seconds, 1e-9)

    def to_dict(self) -> dict[str, float]:
        return {**dataclasses.asdict(self), "steps_per_second": self.steps_per_second}


def run_episodes(env: Any, policy: Policy, task: TaskSpec, jobs: Sequence[tuple[int, float | None]],
                 max_steps: int | None = None) -> tuple[list[dict[str, Any]], Timing]:
    """Play the episodes `jobs` = [(seed, target)] on a vector env of at most len(jobs) envs.

    Returns one record per job, in job order: seed, target, return, length, success, terminated,
    truncated (an episode cut at `max_steps` counts as truncated), and in a discrete task
    `action_counts`, how often the policy chose each action (a policy stuck on one action shows
    there: Pong's models play NOOP on every step, docs/generalist.md).
    """
    n = env.num_envs
    if n > len(jobs):
        raise ValueError(f"{n} environments for {len(jobs)} episodes: some would never be used")
    queue = deque(enumerate(jobs))
    current: list[tuple[int, tuple[int, float | None]] | None] = [queue.popleft() for _ in range(n)]
    records: list[dict[str, Any]] = [{} for _ in jobs]
    returns, lengths = np.zeros(n), np.zeros(n, dtype=np.int64)
    discrete = task.action_space.kind == "discrete"
    counts = np.zeros((n, task.action_space.n if discrete else 0), dtype=np.int64)
    timing = Timing()

    def start(envs: np.ndarray) -> Any:
        seeds = [job[1][0] if job is not None and envs[i] else None for i, job in enumerate(current)]
        begin = time.perf_counter()
        options = None if envs.all() else {"reset_mask": envs}
        observations, _ = env.reset(seed=seeds, options=options)
        timing.env_seconds += time.perf_counter() - begin
        chosen = [current[i][1] for i in np.flatnonzero(envs)]
        policy.reset(envs, [target for _, target in chosen], [seed for seed, _ in chosen])
        return observations

    observations, rewards = start(np.ones(n, dtype=bool)), None
    while any(job is not None for job in current):
        begin = time.perf_counter()
        actions = policy.act(observations, rewards)
        middle = time.perf_counter()
        observations, rewards, terminated, truncated, _ = env.step(actions)
        timing.policy_seconds += middle - begin
        timing.env_seconds += time.perf_counter() - middle
        active = np.asarray([job is not None for job in current])
        timing.env_steps += int(active.sum())
        returns += np.where(active, rewards, 0.0)
        lengths += active
        if discrete:
            np.add.at(counts, (np.flatnonzero(active), np.asarray(actions)[active]), 1)
        capped = lengths >= max_steps if max_steps is not None else np.zeros(n, dtype=bool)
        ended = active & (terminated | truncated | capped)
        for i in np.flatnonzero(ended):
            index, (seed, target) = current[i]
            records[index] = {"seed": seed, "target": target, "return": float(returns[i]), "length": int(lengths[i]),
                              "success": success(task, returns[i]), "terminated": bool(terminated[i]),
                              "truncated": bool(truncated[i] or (capped[i] and not terminated[i]))}
            if discrete:
                records[index]["action_counts"] = counts[i].tolist()
            current[i] = queue.popleft() if queue else None
            returns[i], lengths[i], counts[i] = 0.0, 0, 0
        restart = ended & np.asarray([job is not None for job in current])
        if restart.any():
            observations = start(restart)
    return records, timing


def evaluate_task(task: str | TaskSpec, model: PDiTForMultiTask | None = None, *, episodes: int | None = None,
                  target_returns: Sequence[float] | None = None, num_envs: int = DEFAULT_NUM_ENVS, vectorization: str | None = None,
                  max_steps: int | None = None, temperature: float = 0.0,
                  use_cache: bool | None = None, precision: str = "fp32", seed_offset: int = 0) -> dict[str, Any]:
    """Evaluate `model` (None: a uniform random policy) on one task; nothing is written.

    `episodes` / `target_returns` default to the task card's; a random policy ignores targets.
    `seed_offset` skips the card's first seeds: episode i uses `seed_base + seed_offset + i`, so a
    choice made on the first episodes can be confirmed on episodes no choice has seen.
    Returns `{"episodes": [records], "summary": {...}, "timing": {...}}`.
    """
    card = get_task(task)
    for value, where in ((episodes, "episodes"), (num_envs, "num_envs"), (max_steps, "max_steps")):
        checks.require(value, checks.optional(checks.integer(1)), f"{card.name}: {where}")
    checks.require(seed_offset, checks.integer(0), f"{card.name}: seed_offset")
    protocol = dataclasses.replace(card.evaluation, episodes=episodes or card.evaluation.episodes,
                                   seed_base=card.evaluation.seed_base + seed_offset)
    targets = list(target_returns or protocol.target_returns) if model is not None else [None]
    jobs = [(seed, target) for target in targets for seed in protocol.seeds]
    n = min(num_envs, len(jobs))
    policy = RandomPolicy(card, n) if model is None else ModelPolicy(model, card.name, n, use_cache, temperature,
                                                                     precision=precision)
    env = make_vec_env(card, n, vectorization=vectorization)
    try:
        records, timing = run_episodes(env, policy, card, jobs, max_steps)
    finally:
        env.close()
    return {"episodes": records, "summary": summarize(card, records), "timing": timing.to_dict()}
