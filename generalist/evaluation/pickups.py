"""What a policy picks up on a BabyAI level: where its failures come from.

The harness says how often a model succeeds; on the levels that need a pickup (PickupLoc,
PutNextLocal) this says why it fails. It replays the harness's episodes (the task card's seeds, the
first target return, greedy) one environment at a time and classifies every `pickup` action by
what the agent held and what was in front of it (the mission's object, another object, nothing),
and every episode by how it ended (success, or a failure while holding something or not) and by
what its first pickup took.

`bot` in place of a model counts minigrid's BabyAIBot on the same episodes, the behaviour the
models imitate (it too picks up objects that block its way). docs/babyai.md uses the counts to
tell an agent that cannot tell objects apart (wrong pickups) from one that cannot find them.

    python scripts/babyai_pickups.py --task babyai/pickup-loc --models bot pretrained/babyai-pdit-small

The counts come from the environment's own state (`carrying`, the cell in front, the mission's
matching objects), not from the model's inputs.
"""
from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from minigrid.core.actions import Actions
from minigrid.envs.babyai.core.verifier import PickupInstr, PutNextInstr

from ..data.policies import BabyAIBotController
from ..envs import make_vec_env
from ..errors import InvalidValueError
from ..policy import ControllerPolicy
from ..rollout import ModelPolicy
from ..tasks import get_task


def _pickup_target(task: str, instruction: Any) -> Any:
    """The object description a pickup should match: the mission's object (PickupLoc) or the
    object to move (PutNextLocal)."""
    if isinstance(instruction, PickupInstr):
        return instruction.desc
    if isinstance(instruction, PutNextInstr):
        return instruction.desc_move
    raise InvalidValueError(f"{task}: the mission is a {type(instruction).__name__}, which picks nothing up; "
                            "expected a level whose missions are PickupInstr or PutNextInstr")


def count_pickups(model: Any, task: str, episodes: int | None = None) -> dict[str, Any]:
    """Count a model's pickups, or minigrid's BabyAIBot's for `model="bot"`, over the card's first
    `episodes` seeds (all of them by default) at its first target return: `{"episodes",
    "successes", "ends": {end: n}, "first_pickups": {front: n}, "pickups": {"held/front": n}}`;
    an episode without a pickup counts as "no pickup" among the first."""
    card = get_task(task)
    if card.domain != "babyai":
        raise InvalidValueError(f"{task}: pickups are counted on BabyAI levels only, not {card.domain!r}")
    seeds = list(card.evaluation.seeds)[:episodes]
    target = card.evaluation.target_returns[0]
    env = make_vec_env(card, 1, vectorization="sync")
    policy = ControllerPolicy(env.envs, [BabyAIBotController()]) if model == "bot" \
        else ModelPolicy(model, card.name, 1, None, 0.0)
    ends, firsts, pickups = Counter(), Counter(), Counter()
    try:
        for seed in seeds:
            observations, _ = env.reset(seed=[seed])
            policy.reset(np.ones(1, dtype=bool), [target], [seed])
            inner, rewards, held, first = env.envs[0].unwrapped, None, "free", "no pickup"
            wanted = _pickup_target(card.name, inner.instrs)
            while True:
                action = policy.act(observations, rewards)
                held = "holding" if inner.carrying is not None else "free"
                if int(action[0]) == Actions.pickup:
                    front = inner.grid.get(*inner.front_pos)
                    kind = ("mission object" if front in wanted.obj_set else "other object") \
                        if front is not None and front.can_pickup() else "nothing to pick up"
                    pickups[f"{held}/{kind}"] += 1
                    first = kind if first == "no pickup" else first
                observations, rewards, terminated, truncated, _ = env.step(action)
                if terminated[0] or truncated[0]:
                    break
            ends["success" if rewards[0] > 0 else f"failure, {held}"] += 1
            firsts[first] += 1
    finally:
        env.close()
    return {"task": card.name, "episodes": len(seeds), "target": target, "successes": ends["success"],
            "ends": dict(sorted(ends.items())), "first_pickups": dict(sorted(firsts.items())),
            "pickups": dict(sorted(pickups.items(), key=lambda kv: -kv[1]))}


def main(argv: list[str] | None = None) -> int:
    from transformers import AutoModel

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", action="append", required=True, help="a BabyAI level with pickups (repeatable)")
    parser.add_argument("--models", nargs="+", required=True,
                        help="model directories (save_pretrained format), or bot for minigrid's BabyAIBot")
    parser.add_argument("--episodes", type=int, default=None, help="the card's first N seeds (default: all)")
    parser.add_argument("--out", type=Path, default=None, help="write the counts to this JSON file")
    args = parser.parse_args(argv)
    rows = []
    for path in map(Path, args.models):
        model = "bot" if str(path) == "bot" else AutoModel.from_pretrained(path).eval()
        name = path.parent.name if path.name == "model" else path.name  # a run's final model: the run's name
        for task in args.task:
            row = {"model": name, **count_pickups(model, task, args.episodes)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    return 0
