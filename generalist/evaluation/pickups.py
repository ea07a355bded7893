"""What a policy picks up on a BabyAI level: where its failures come from.

The harness says how often a model succeeds; on the levels that need a pickup (PickupLoc,
PutNextLocal) this says why it fails. It replays the harness's episodes (the task card's seeds, the
first target return, greedy) through the harness's own episode loop on one environment, and
classifies every `pickup` action by what the agent held and what was in front of it (the
mission's object, another object, nothing), and every episode by how it ended (success, or a failure while holding something or not) and by
what its first pickup took.

`bot` in place of a model counts minigrid's BabyAIBot on the same episodes, the behaviour the
models imitate (it too picks up objects that block its way). docs/babyai.md uses the counts to
tell an agent that cannot tell objects apart (wrong pickups) from one that cannot find them.

    python scripts/babyai_pickups.py --task babyai/pickup-loc --models bot pretrained/babyai-pdit-small

The counts come from the environment's own state (`carrying`, the cell in front, the mission's
matching objects), not from the model's inputs.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np
from minigrid.core.actions import Actions
from minigrid.envs.babyai.core.verifier import PickupInstr, PutNextInstr

from ..data.policies import BabyAIBotController
from ..envs import make_vec_env
from ..errors import InvalidValueError
from ..policy import ControllerPolicy, Policy
from ..rollout import ModelPolicy
from .diagnostics import babyai_episodes, diagnostic_main
from .episode_loop import run_episodes


def _pickup_target(task: str, instruction: Any) -> Any:
    """The object description a pickup should match: the mission's object (PickupLoc) or the
    object to move (PutNextLocal)."""
    if isinstance(instruction, PickupInstr):
        return instruction.desc
    if isinstance(instruction, PutNextInstr):
        return instruction.desc_move
    raise InvalidValueError(f"{task}: the mission is a {type(instruction).__name__}, which picks nothing up; "
                            "expected a level whose missions are PickupInstr or PutNextInstr")


class _PickupWatcher:
    """A `Policy` around another over one environment: before each action it reads that
    environment's state and counts what a pickup takes, so the harness's own episode loop
    (`run_episodes`) drives the episodes and the counts describe exactly those."""

    def __init__(self, task: str, policy: Policy, env: Any) -> None:
        self.task, self.policy, self.level = task, policy, env.envs[0].unwrapped
        self.held: list[str] = []  # per episode, at its last action: "free" or "holding"
        self.firsts: list[str] = []  # per episode: what its first pickup took
        self.pickups: Counter[str] = Counter()

    def reset(self, envs: np.ndarray, targets: Sequence[float | None], seeds: Sequence[int | None]) -> None:
        self.policy.reset(envs, targets, seeds)
        self.wanted = _pickup_target(self.task, self.level.instrs)
        self.held.append("free")
        self.firsts.append("no pickup")

    def act(self, observations: Any, rewards: np.ndarray | None) -> np.ndarray:
        action = self.policy.act(observations, rewards)
        level = self.level
        self.held[-1] = "holding" if level.carrying is not None else "free"
        if int(action[0]) == Actions.pickup:
            front = level.grid.get(*level.front_pos)
            kind = ("mission object" if front in self.wanted.obj_set else "other object") \
                if front is not None and front.can_pickup() else "nothing to pick up"
            self.pickups[f"{self.held[-1]}/{kind}"] += 1
            if self.firsts[-1] == "no pickup":
                self.firsts[-1] = kind
        return action


def count_pickups(model: Any, task: str, episodes: int | None = None) -> dict[str, Any]:
    """Count a model's pickups, or minigrid's BabyAIBot's for `model="bot"`, over the card's first
    `episodes` seeds (all of them by default) at its first target return: `{"episodes",
    "successes", "ends": {end: n}, "first_pickups": {front: n}, "pickups": {"held/front": n}}`;
    an episode without a pickup counts as "no pickup" among the first."""
    card, jobs = babyai_episodes(task, "pickups are counted", episodes)
    env = make_vec_env(card, 1, vectorization="sync")
    policy = ControllerPolicy(env.envs, [BabyAIBotController()]) if model == "bot" \
        else ModelPolicy(model, card.name, 1, None, 0.0)
    watcher = _PickupWatcher(card.name, policy, env)
    try:
        records, _ = run_episodes(env, watcher, card, jobs)
    finally:
        env.close()
    ends = Counter("success" if r["success"] else f"failure, {held}" for r, held in zip(records, watcher.held))
    return {"task": card.name, "episodes": len(jobs), "target": jobs[0][1], "successes": ends["success"],
            "ends": dict(sorted(ends.items())), "first_pickups": dict(sorted(Counter(watcher.firsts).items())),
            "pickups": dict(sorted(watcher.pickups.items(), key=lambda kv: -kv[1]))}


def main(argv: list[str] | None = None) -> int:
    return diagnostic_main(__doc__.split("\n\n")[0], count_pickups, argv, bot="minigrid's BabyAIBot",
                           tasks_help="a BabyAI level with pickups (repeatable)",
                           episodes_help="the card's first N seeds (default: all)")
