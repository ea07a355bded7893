"""Counterfactual-mission data (BabyAI): the bot's episodes, each step also labelled with what the
bot would do there for another mission of the layout.

Why: the project's BabyAI models do not read the mission (docs/babyai.md, the mission-reliance
tool). In bot data the history of actions predicts the next action as well as the mission does:
the bot's first steps already head for the mission's object, so from the second step on a model
can continue the path it sees instead of reading the words (imitation's "copycat" shortcut),
and more steps, more data, FiLM and contrast pairs left that unchanged. Here every step of an
ordinary bot episode (for the level's mission) also records, for one other mission of the same
layout drawn at reset, the action the bot chooses *from that step's state and history* when told
that mission instead: the bot's oracle use in BabyAI's DAgger baselines. A sampler window whose
mission is swapped for the other one and whose labels are these actions (`WindowSampler`'s
`counterfactual_fractions`) has a history that points at the wrong object, so only the mission
tells the right action.

How: before the bot acts, the level and the bot (its map of seen cells and its plan) are copied;
the copy's instruction is replaced by the other one (`contrast.retarget`), its plan is rebuilt
from it (minigrid's `BabyAIBot.stack` and `_process_instr`, the steps its constructor takes) and
the copy plans once. Where it cannot (the other mission's object is carried at that step, or its
planner gives up) the step's counterfactual action is `NO_COUNTERFACTUAL` and no loss is taken on
it. The other mission is drawn uniformly from `contrast.other_instructions` at the reset, with a
generator seeded by the reset seed; layouts with no other object, or where the bot cannot plan
the level's own mission, are skipped and counted on the data card.
"""
from __future__ import annotations

import copy
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from generalist.data.contrast import LayoutCounts, other_instructions, retarget, rows_by_layout
from generalist.data.policies import record_episode
from generalist.data.schema import COUNTERFACTUAL_ACTIONS, COUNTERFACTUAL_MISSION, NO_COUNTERFACTUAL, Episode
from generalist.policy import ControllerPolicy
from generalist.tasks import TaskSpec


class NoOtherMission(Exception):
    """The layout has no other object to name."""


@dataclass
class CounterfactualCounts(LayoutCounts):
    """What happened to every attempted layout, and how many steps have a label, for the data card."""

    steps: int = 0
    labelled_steps: int = 0
    differing_steps: int = 0  # labelled steps where the other mission's action is not the bot's own

    def card(self) -> dict[str, Any]:
        return {"attempts": self.attempts, "recorded": self.kept, "steps": self.steps,
                "labelled_steps": self.labelled_steps, "differing_steps": self.differing_steps,
                "skipped": dict(sorted(self.skipped.items()))}


class CounterfactualBotController:
    """A `Controller`: minigrid's BabyAIBot acting for the level's mission, which also records,
    at every step, the action a copy of it takes there for the other mission (module docstring)."""

    def reset(self, env: gym.Env, seed: int) -> None:
        from minigrid.utils.baby_ai_bot import BabyAIBot

        self.env, self.bot = env, BabyAIBot(env)
        others = other_instructions(env)
        if not others:
            raise NoOtherMission
        self.other = others[np.random.default_rng(seed).integers(len(others))]
        named = copy.deepcopy(self.other)
        named.reset_verifier(env.unwrapped)  # binds the copy only; the level keeps its own instruction
        self.other_mission = named.surface(env.unwrapped)
        self.counterfactual_actions: list[int] = []

    def __call__(self, observation: dict[str, Any]) -> int:
        env_copy, bot_copy = copy.deepcopy((self.env, self.bot))  # one copy: the bot's link to its level kept
        action = int(self.bot.replan())
        self.counterfactual_actions.append(self._plan_for_other(env_copy, bot_copy))
        return action

    def _plan_for_other(self, env: gym.Env, bot: Any) -> int:
        from minigrid.utils.baby_ai_bot import DisappearedBoxError

        instruction = copy.deepcopy(self.other)
        retarget(env, instruction)
        bot.stack = []
        try:
            bot._process_instr(instruction)
            return int(bot.replan())
        except (AssertionError, DisappearedBoxError):  # the object is carried, or the planner gives up
            return NO_COUNTERFACTUAL


def counterfactual_episode(env: gym.Env, task: TaskSpec, reset_seed: int,
                           counts: CounterfactualCounts) -> tuple[list[Episode], str]:
    """The bot's episode of the layout `reset_seed` with its counterfactual columns and
    'recorded', or no rows and why the layout was skipped."""
    from minigrid.utils.baby_ai_bot import DisappearedBoxError

    controller = CounterfactualBotController()
    try:
        episode = record_episode(env, ControllerPolicy([env], [controller]), task, reset_seed)
    except NoOtherMission:
        return [], "no other object to name"
    except (AssertionError, DisappearedBoxError) as error:  # the bot's planner gives up on such states
        return [], f"bot could not plan ({type(error).__name__})"
    labels = np.asarray(controller.counterfactual_actions, np.int64)
    episode[COUNTERFACTUAL_MISSION] = controller.other_mission
    episode[COUNTERFACTUAL_ACTIONS] = labels
    labelled = labels != NO_COUNTERFACTUAL
    counts.steps += len(labels)
    counts.labelled_steps += int(labelled.sum())
    counts.differing_steps += int((labelled & (labels != episode["actions"])).sum())
    return [episode], "recorded"


def counterfactual_episodes(task: TaskSpec, episodes: int, seed: int, counts: CounterfactualCounts) -> Iterator[Episode]:
    """`episodes` rows of `task` with counterfactual columns (module docstring); `counts` is
    filled as they are made."""
    return rows_by_layout(task, "counterfactual", episodes, seed, counts,
                          lambda env, reset: counterfactual_episode(env, task, reset, counts))
