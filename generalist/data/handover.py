"""Handover data (BabyAI): a trained model plays, then minigrid's bot takes over and finishes.

Why: bot demonstrations only hold the states the bot reaches, so a model that slips once (picks
up the wrong object, turns the wrong way) is somewhere its data never was, and nothing taught it
to recover: docs/generalist.md measures `pdit-pickup-loc` at 3,000 steps ending 86 episodes in
100 holding a wrong object, because PickupLoc's bot never drops anything. DAgger (Ross et al.,
2011) fixes this by labelling the learner's own states with the expert's actions. Here the
labelling is a handover, so every recorded action is one that was actually taken:

1. reset with the episode's seed and draw the takeover step k uniformly from 0..`model_steps`;
2. the model plays k steps while the bot watches in its advising mode
   (`BabyAIBot.replan(action_taken)`): it replans after each of the model's actions and plans to
   undo its slips (a wrong object picked up is dropped back, a door opened is closed);
3. from step k the bot acts until the episode ends, and only these steps are recorded: the row
   starts at the state the model left. With k = 0 the row is a whole bot episode from its reset
   (its `seed` is kept); a row cut at k > 0 has `seed` -1, as the schema marks episodes that
   a seed alone cannot regenerate. Its `first_step` is k, so its timesteps in training continue
   from the model's k steps, as the harness's do. (Handover data written before that column
   existed reads as starting at 0: docs/data.md.)

Episodes the model ends itself before step k have no bot action to learn and are not recorded;
episodes where the bot cannot plan (it raises on a box the model opened) are not recorded
either. Both are counted, by reason, on the data card. The collection is seeded: episode i
resets and draws k from `episode_seed(seed, i)`, and the model acts greedily.
"""
from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from generalist.data.policies import episode_seed
from generalist.data.schema import Episode, make_episode
from generalist.envs import make_env
from generalist.errors import InvalidValueError
from generalist.tasks import TaskSpec

logger = logging.getLogger(__name__)
#: Rows between two progress lines in the log (a long level takes minutes per few hundred rows).
LOG_EVERY = 250
#: Default bound on the model's steps before the bot takes over (PickupLoc's bot finishes in
#: about 8 steps, GoToSeq's in about 90: 16 covers the first mistakes of the short levels).
DEFAULT_MODEL_STEPS = 16
#: Attempts per requested row before the collection gives up (a model that ends nearly every
#: episode itself before the takeover leaves little to hand over).
MAX_ATTEMPTS_PER_ROW = 20


@dataclass
class HandoverCounts:
    """What happened to every attempted episode, for the data card."""

    attempts: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    takeover_steps: list[int] = field(default_factory=list)  # one per recorded row

    @property
    def recorded(self) -> int:
        return len(self.takeover_steps)

    def card(self) -> dict[str, Any]:
        steps = np.asarray(self.takeover_steps or [0])
        return {"attempts": self.attempts, "recorded": self.recorded, "whole_bot_episodes": self.takeover_steps.count(0),
                "skipped": dict(sorted(self.skipped.items())), "mean_takeover_step": round(float(steps.mean()), 3)}


def takeover_step(seed: int, model_steps: int) -> int:
    """The episode's takeover step, uniform over 0..model_steps, drawn from its seed alone."""
    return int(np.random.default_rng(seed).integers(0, model_steps + 1))


def handover_episode(env: Any, agent: Any, task: TaskSpec, seed: int, takeover: int) -> tuple[Episode | None, str]:
    """One handover attempt (module docstring) in `env` reset with `seed`: `agent` (a
    `generalist.rollout.Agent` of the task, or anything with its `reset()` and `act(observation,
    reward)`) plays `takeover` steps, then the bot. Returns the recorded row and 'recorded', or
    None and why the attempt was skipped."""
    from minigrid.utils.baby_ai_bot import BabyAIBot, DisappearedBoxError

    observation, _ = env.reset(seed=seed)
    agent.reset()
    bot = BabyAIBot(env)
    taken, reward = None, None
    try:
        for _ in range(takeover):
            bot.replan(taken)  # the bot follows the model's play, planning to undo its slips
            taken = agent.act(observation, reward)
            observation, reward, terminated, truncated, _ = env.step(taken)
            if terminated or truncated:
                return None, "model ended the episode before the takeover"
        observations, actions, rewards = [observation], [], []
        terminated = truncated = False
        while not (terminated or truncated):
            taken = int(bot.replan(taken))
            observation, reward, terminated, truncated, _ = env.step(taken)
            observations.append(observation)
            actions.append(taken)
            rewards.append(float(reward))
    except (AssertionError, DisappearedBoxError) as error:  # the bot's planner gives up on such states
        return None, f"bot could not plan ({type(error).__name__})"
    row_seed = seed if takeover == 0 else -1
    return make_episode(task, observations, actions, rewards, terminated, truncated and not terminated, row_seed,
                        first_step=takeover), "recorded"


def handover_episodes(task: TaskSpec, model_dir: str | Path, episodes: int, seed: int, model_steps: int,
                      counts: HandoverCounts) -> Iterator[Episode]:
    """`episodes` handover rows of `task`, played by the model in `model_dir` (which must have a
    head for the task) and the bot; `counts` is filled as they are made."""
    from generalist.factory import load_model
    from generalist.rollout import Agent

    if task.domain != "babyai":
        raise InvalidValueError(f"{task.name}: handover data needs minigrid's bot; it exists for babyai tasks only")
    model = load_model(model_dir, device="cpu")
    if task.name not in model.config.task_names:
        raise InvalidValueError(f"{task.name}: the handover model {str(model_dir)!r} has no head for it; its tasks "
                                f"are {list(model.config.task_names)}")
    env, agent = make_env(task), Agent(model, task.name)
    while counts.recorded < episodes:
        if counts.attempts >= MAX_ATTEMPTS_PER_ROW * episodes:
            raise RuntimeError(f"{task.name}: {counts.attempts} handover attempts gave {counts.recorded} of "
                               f"{episodes} rows ({dict(counts.skipped)}); lower --handover-steps")
        reset_seed = episode_seed(seed, counts.attempts)
        takeover = takeover_step(reset_seed, model_steps)
        episode, outcome = handover_episode(env, agent, task, reset_seed, takeover)
        counts.attempts += 1
        if episode is None:
            counts.skipped[outcome] += 1
            continue
        counts.takeover_steps.append(takeover)
        if counts.recorded % LOG_EVERY == 0 or counts.recorded == episodes:
            logger.info("%s handover: %d / %d rows (%d attempts)", task.name, counts.recorded, episodes, counts.attempts)
        yield episode
