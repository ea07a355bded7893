"""When a Breakout policy serves: the missed-serve diagnostic (issue 12, docs/generalist.md).

Breakout puts a ball in play only on FIRE, at the start and after each lost life. The scripted
expert presses it on the first step without a ball, which launches one at once: each of its waits
for a ball lasts one step, so its data shows each pre-serve frame once, with FIRE about one step
in 400. The offline check's FIRE recall did not predict which models keep serving in the harness;
this measures the serve in closed loop instead. It replays the harness's episodes (the card's
seeds, its first target return, greedy, through the harness's own episode loop and vector env)
and reads the emulator's RAM before every action: ball y is 0 while no ball is in play
(`BreakoutController`'s RAM table). A *wait* is a run of steps without a ball; it is served when
a ball appears before the episode ends, and an episode that ends inside an unserved wait with
lives left has *stalled* (the harness cut it at the time limit).

`bot` in place of a model measures the scripted expert on the same episodes.

    python scripts/atari_serves.py --task atari/breakout --models bot runs/<study>/<run>/model

Waits, FIRE given no ball, and stalls come from the emulator's state, not from the model's inputs.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..data.scripted_atari import BreakoutController, make_scripted
from ..envs import make_vec_env
from ..policy import ControllerPolicy, Policy
from ..rollout import ModelPolicy
from .diagnostics import breakout_card, diagnostic_main
from .episode_loop import DEFAULT_NUM_ENVS, run_episodes


class _ServeWatcher:
    """A `Policy` around another over a vector env: before each action it reads every
    environment's RAM and logs (ball in play, action) under the seed of the episode playing
    there, so the harness's own episode loop drives the episodes. An environment whose last
    episode has ended goes on stepping until all have; `serve_trace` cuts those steps off."""

    def __init__(self, policy: Policy, env: Any) -> None:
        self.policy = policy
        self.ales = [e.unwrapped.ale for e in env.envs]
        self.playing: list[int | None] = [None] * len(self.ales)
        self.traces: dict[int, list[tuple[bool, int]]] = {}

    def reset(self, envs: np.ndarray, targets: Sequence[float | None], seeds: Sequence[int | None]) -> None:
        self.policy.reset(envs, targets, seeds)
        for i, seed in zip(np.flatnonzero(envs), seeds):
            if seed is None or seed in self.traces:
                raise ValueError(f"the serve watcher keys episodes by seed; got seed {seed!r} twice or none")
            self.playing[i] = seed
            self.traces[seed] = []

    def act(self, observations: Any, rewards: np.ndarray | None) -> np.ndarray:
        actions = self.policy.act(observations, rewards)
        for ale, seed, action in zip(self.ales, self.playing, actions):
            self.traces[seed].append((BreakoutController.ball_in_play(ale), int(action)))
        return actions

    def serve_trace(self, seed: int, length: int) -> tuple[np.ndarray, np.ndarray]:
        """The episode's (ball in play [T], action [T]) over its `length` steps."""
        trace = np.asarray(self.traces[seed][:length], dtype=np.int64).reshape(-1, 2)
        return trace[:, 0].astype(bool), trace[:, 1]


def waits(ball: np.ndarray) -> list[tuple[int, int, bool]]:
    """The runs of steps without a ball: (first step, length, served), served when a step with a
    ball follows the run inside the episode."""
    out, t = [], 0
    while t < len(ball):
        if ball[t]:
            t += 1
            continue
        end = t
        while end < len(ball) and not ball[end]:
            end += 1
        out.append((t, end - t, end < len(ball)))
        t = end
    return out


def _share(numerator: int, denominator: int) -> float | None:
    return numerator / denominator if denominator else None


def measure_serves(model: Any, task: str, episodes: int | None = None, *, max_steps: int | None = None
                   ) -> dict[str, Any]:
    """The serves of a model, or of the scripted expert for `model="bot"`, over the card's first
    `episodes` seeds (all of them by default) at its first target return, each episode cut at
    `max_steps` as in the harness (default: the card's time limit alone).

    Returns `{"task", "episodes", "target", "mean_return", "steps", "no_ball_steps",
    "fire_given_no_ball", "fire_given_ball", "waits", "served", "wait_steps": {"mean", "median",
    "max"} of the served waits, "stalled_episodes", "per_episode": [...]}`; a share is null where
    it has no steps to count.
    """
    card = breakout_card(task, "serves are measured")
    target = card.evaluation.target_returns[0]
    jobs = [(int(seed), target) for seed in list(card.evaluation.seeds)[:episodes]]
    env = make_vec_env(card, min(DEFAULT_NUM_ENVS, len(jobs)), vectorization="sync")
    policy = ControllerPolicy(env.envs, [make_scripted(card.name) for _ in env.envs]) if model == "bot" \
        else ModelPolicy(model, card.name, env.num_envs, None, 0.0)
    watcher = _ServeWatcher(policy, env)
    try:
        records, _ = run_episodes(env, watcher, card, jobs, max_steps)
    finally:
        env.close()
    fire = BreakoutController.FIRE
    per_episode, served_lengths = [], []
    totals = dict.fromkeys(("steps", "no_ball", "fire_no_ball", "fire_ball", "waits", "served"), 0)
    for record in records:
        ball, actions = watcher.serve_trace(record["seed"], record["length"])
        runs = waits(ball)
        stalled = bool(runs) and not runs[-1][2] and not record["terminated"]
        served_lengths += [length for _, length, served in runs if served]
        totals["steps"] += len(ball)
        totals["no_ball"] += int((~ball).sum())
        totals["fire_no_ball"] += int(((~ball) & (actions == fire)).sum())
        totals["fire_ball"] += int((ball & (actions == fire)).sum())
        totals["waits"] += len(runs)
        totals["served"] += sum(served for *_, served in runs)
        per_episode.append({"seed": record["seed"], "return": record["return"], "length": record["length"],
                            "terminated": record["terminated"], "stalled": stalled,
                            "waits": [[start, length] for start, length, _ in runs]})
    lengths = np.asarray(served_lengths, dtype=float)
    return {"task": card.name, "episodes": len(jobs), "target": target,
            "mean_return": float(np.mean([r["return"] for r in records])),
            "steps": totals["steps"], "no_ball_steps": totals["no_ball"],
            "fire_given_no_ball": _share(totals["fire_no_ball"], totals["no_ball"]),
            "fire_given_ball": _share(totals["fire_ball"], totals["steps"] - totals["no_ball"]),
            "waits": totals["waits"], "served": totals["served"],
            "wait_steps": {"mean": float(lengths.mean()), "median": float(np.median(lengths)),
                           "max": int(lengths.max())} if len(lengths) else None,
            "stalled_episodes": sum(e["stalled"] for e in per_episode), "per_episode": per_episode}


def main(argv: list[str] | None = None) -> int:
    return diagnostic_main(__doc__.split("\n\n")[0], measure_serves, argv, bot="the scripted RAM expert",
                           tasks_help="atari/breakout", episodes_help="the card's first N seeds (default: all)")
