"""Mission-contrast data (BabyAI): every layout twice, once for its own mission and once for a
mission that names other objects of the same room.

Why: every BabyAI model of this project decides by search. Shown another episode's mission it
succeeds as often, and its teacher-forced accuracy falls by one or two points (docs/babyai.md,
the mission-reliance tool), so the bot's actions are predicted almost as well without the
mission as with it. In bot data each layout comes with one mission, and the view plus the
history of actions already tell most of where the bot goes. Here each layout is recorded twice:
the same first view, two missions, two paths. Only the mission can tell the two first steps
apart, so the loss itself asks for it to be read.

For layout i (reset with `episode_seed(seed, i)`), two rows: the bot's episode for the level's
own mission (its `seed` kept), then the same reset with the level's instruction pointed at other
objects of the room, and the bot's episode for that (`seed` -1: a seed alone does not
regenerate it). The other target is drawn uniformly, from the layout's seed, among the room's
balls, boxes and keys that the level's own description does not match (PutNext: a pair of two of
them, the first to be moved). The new description names type and colour only, so on PickupLoc the
contrast missions have no location words. Layouts where the level's instruction is not one of
these verbs, where the room has no other object, or where the bot cannot plan are skipped as a
pair and counted on the data card.
"""
from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from generalist.data.policies import BabyAIBotController, episode_seed, record_episode, record_from
from generalist.data.schema import Episode
from generalist.envs import make_env
from generalist.errors import InvalidValueError
from generalist.policy import ControllerPolicy
from generalist.tasks import TaskSpec

logger = logging.getLogger(__name__)
LOG_EVERY = 500
#: Object types a contrast mission may name (every one can be gone to, picked up and moved).
TARGET_TYPES = ("ball", "box", "key")
#: Attempted layouts per layout asked for (a pair, an episode) before a collection gives up.
MAX_ATTEMPTS_PER_LAYOUT = 5


@dataclass
class LayoutCounts:
    """What happened to every attempted layout of a collection made layout by layout
    (`rows_by_layout`): `kept` layouts gave rows, the others are `skipped` by reason."""

    attempts: int = 0
    kept: int = 0
    skipped: Counter[str] = field(default_factory=Counter)


@dataclass
class ContrastCounts(LayoutCounts):
    """The contrast collection's counts, for the data card (a kept layout is a pair)."""

    def card(self) -> dict[str, Any]:
        return {"attempts": self.attempts, "pairs": self.kept, "skipped": dict(sorted(self.skipped.items()))}


def _matches(desc: Any, obj: tuple[str, str]) -> bool:
    return desc.type in (None, obj[0]) and desc.color in (None, obj[1])


def other_instructions(env: Any) -> list[Any]:
    """Every instruction of the `env` (a BabyAI level) level's own kind naming other objects of
    its grid as it is now (module docstring; a carried object is not on the grid); empty where
    there is none. A level whose instruction is not GoTo, Pickup or PutNext (GoToSeq's sequences)
    is refused."""
    from minigrid.envs.babyai.core.verifier import GoToInstr, ObjDesc, PickupInstr, PutNextInstr

    level = env.unwrapped
    objects = sorted({(o.type, o.color) for o in level.grid.grid if o is not None and o.type in TARGET_TYPES})
    instruction = level.instrs
    if isinstance(instruction, (GoToInstr, PickupInstr)):
        return [type(instruction)(ObjDesc(*o)) for o in objects if not _matches(instruction.desc, o)]
    if isinstance(instruction, PutNextInstr):
        return [PutNextInstr(ObjDesc(*a), ObjDesc(*b)) for a in objects for b in objects if a != b and not (
            _matches(instruction.desc_move, a) and _matches(instruction.desc_fixed, b))]
    raise InvalidValueError(f"contrast data retargets GoTo, Pickup and PutNext instructions; this level's is "
                            f"{type(instruction).__name__} ({level.mission!r})")


def contrast_instruction(env: Any, rng: np.random.Generator) -> Any | None:
    """One of `other_instructions(env)`, drawn with `rng`; None where there is none."""
    others = other_instructions(env)
    return others[rng.integers(len(others))] if others else None


def retarget(env: Any, instruction: Any) -> None:
    """Give the BabyAI level `env` the new `instruction` (its verifier and mission string too)."""
    level = env.unwrapped
    level.instrs = instruction
    instruction.reset_verifier(level)
    level.mission = instruction.surface(level)


def contrast_pair(env: Any, task: TaskSpec, reset_seed: int) -> tuple[list[Episode], str]:
    """The layout's two rows (own mission, then the contrast mission) and 'recorded', or no rows
    and why the layout was skipped."""
    from minigrid.utils.baby_ai_bot import DisappearedBoxError

    rng = np.random.default_rng(reset_seed)
    bot = ControllerPolicy([env], [BabyAIBotController()])  # the `expert` collection's bot
    try:
        own = record_episode(env, bot, task, reset_seed)
        observation, _ = env.reset(seed=reset_seed)
        instruction = contrast_instruction(env, rng)
        if instruction is None:
            return [], "no other object to name"
        retarget(env, instruction)
        other = record_from(env, bot, task, {**observation, "mission": env.unwrapped.mission}, -1)
    except (AssertionError, DisappearedBoxError) as error:  # the bot's planner gives up on such states
        return [], f"bot could not plan ({type(error).__name__})"
    return [own, other], "recorded"


def rows_by_layout(task: TaskSpec, kind: str, layouts: int, seed: int, counts: LayoutCounts,
                   make: Callable[[Any, int], tuple[list[Episode], str]]) -> Iterator[Episode]:
    """The rows of `layouts` layouts of `task` that `make(env, reset_seed)` accepts (it returns
    the layout's rows and 'recorded', or no rows and why it skipped the layout), trying the reset
    seeds `episode_seed(seed, 0), episode_seed(seed, 1), ...` in order; `counts` is filled as they
    are made. `kind` names the data in messages. BabyAI only (minigrid's bot makes the rows)."""
    if task.domain != "babyai":
        raise InvalidValueError(f"{task.name}: {kind} data needs minigrid's bot; it exists for babyai tasks only")
    if layouts < 1:
        raise InvalidValueError(f"{task.name}: {kind} data needs at least one layout, got {layouts}")
    env = make_env(task)
    while counts.kept < layouts:
        if counts.attempts >= MAX_ATTEMPTS_PER_LAYOUT * layouts:
            raise RuntimeError(f"{task.name}: {counts.attempts} layouts gave {counts.kept} of {layouts} {kind} "
                               f"layouts ({dict(counts.skipped)})")
        rows, outcome = make(env, episode_seed(seed, counts.attempts))
        counts.attempts += 1
        if not rows:
            counts.skipped[outcome] += 1
            continue
        counts.kept += 1
        if counts.kept % LOG_EVERY == 0 or counts.kept == layouts:
            logger.info("%s %s: %d / %d layouts (%d tried)", task.name, kind, counts.kept, layouts, counts.attempts)
        yield from rows


def contrast_episodes(task: TaskSpec, pairs: int, seed: int, counts: ContrastCounts) -> Iterator[Episode]:
    """2 * `pairs` rows of `task` (module docstring); `counts` is filled as they are made."""
    return rows_by_layout(task, "contrast", pairs, seed, counts, lambda env, reset: contrast_pair(env, task, reset))
