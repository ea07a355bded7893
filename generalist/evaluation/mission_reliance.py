"""Whether a BabyAI model's decisions read the mission.

docs/babyai.md found that no model picks up the mission's object first more often than chance.
This asks why. Along the bot's held-out episodes (the recipes' held-out split, which no run trained
on), the model predicts every bot action teacher-forced, once reading each episode's own mission
and once reading another held-out episode's mission, the view, returns and logged actions
unchanged. A model that decides from the mission loses accuracy wherever the mission changes the
bot's choice. A model that decides from the view and from the actions already taken (imitation's
"copycat" shortcut: the bot's first moves give its target away) loses little. The first step of
an episode has no history to copy, so its accuracy is reported apart.

Where the level's data is `counterfactual` (generalist.data.counterfactual), the sharpest
offline measure is added: each held-out episode is shown its other mission, and the model is
scored against the bot's actions for that mission from the same states, teacher-forced along the
actions taken for the episode's own. There the history points at the wrong object, so a model
that continues its history scores the share of steps where both missions agree
(`counterfactual_agreement`), and one that reads the mission scores up to its own-mission accuracy.

The same question online: the harness's episodes (the card's seeds, its first target return,
greedy, through the harness's own episode loop), once with each episode's mission and once with
the mission of another of the card's episodes shown to the model, while the level still scores its
own. A model that reads the mission fails where it is shown the wrong one; a model whose successes
are search (visit objects until the level ends the episode) succeeds as often either way.

    python scripts/babyai_mission_reliance.py --task babyai/pickup-loc --models pretrained/babyai-pdit-small
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..envs import make_vec_env
from ..errors import InvalidValueError
from ..policy import Policy
from ..rollout import ModelPolicy
from .diagnostics import babyai_card, babyai_episodes, diagnostic_main
from .episode_loop import run_episodes
from .offline import offline_action_metrics

_MEASURED = "mission reliance is measured"


def other_missions(missions: Sequence[str], episodes: Sequence[int]) -> dict[int, str]:
    """For each episode of `episodes`, the mission of the next one in that order (cyclically)
    whose text differs from its own, so every episode is shown a mission that is not its own and
    the shown missions keep the level's mix of mission kinds."""
    texts = [missions[e] for e in episodes]
    if len(set(texts)) < 2:
        raise InvalidValueError(f"these {len(texts)} episodes all have the mission {texts[0]!r}: "
                                "there is no other mission to show (GoToRedBall has one mission)")
    shown = {}
    for i, episode in enumerate(episodes):
        j = next(k % len(texts) for k in range(i + 1, i + len(texts)) if texts[k % len(texts)] != texts[i])
        shown[int(episode)] = texts[j]
    return shown


class _ShownMissions:
    """A `Policy` around another that reads, in each episode, the mission `shown[seed]` in place
    of the one the environment gives (which still decides success)."""

    def __init__(self, policy: Policy, shown: Mapping[int, str], num_envs: int) -> None:
        self.policy, self.shown = policy, shown
        self.current = np.full(num_envs, "", dtype=object)

    def reset(self, envs: np.ndarray, targets: Sequence[float | None], seeds: Sequence[int | None]) -> None:
        self.policy.reset(envs, targets, seeds)
        self.current[np.flatnonzero(envs)] = [self.shown[seed] for seed in seeds]

    def act(self, observations: Any, rewards: np.ndarray | None) -> np.ndarray:
        return self.policy.act({**observations, "mission": self.current.copy()}, rewards)


def success_with_other_missions(model: Any, task: str, episodes: int | None = None,
                                num_envs: int = 8) -> dict[str, Any]:
    """Success rate over the card's first `episodes` seeds (all by default) at its first target
    return, with each episode's own mission and with `other_missions` over those seeds:
    `{"episodes", "own_mission": rate, "other_mission": rate}`."""
    card, jobs = babyai_episodes(task, _MEASURED, episodes)
    seeds = [seed for seed, _ in jobs]
    env = make_vec_env(card, min(num_envs, len(seeds)), vectorization="sync")
    try:
        missions = [str(env.envs[0].reset(seed=seed)[0]["mission"]) for seed in seeds]
        shown = {seeds[i]: text for i, text in other_missions(missions, range(len(seeds))).items()}
        rates = {}
        for name, wrapper in (("own_mission", None), ("other_mission", shown)):
            policy = ModelPolicy(model, card.name, env.num_envs, None, 0.0)
            if wrapper is not None:
                policy = _ShownMissions(policy, wrapper, env.num_envs)
            records, _ = run_episodes(env, policy, card, jobs)
            rates[name] = sum(r["success"] for r in records) / len(records)
    finally:
        env.close()
    return {"episodes": len(seeds), "target": jobs[0][1], **rates}


def offline_reliance(model: Any, task: str, episodes: int | None = None, quality: str = "expert",
                     heldout_fraction: float = 0.1) -> dict[str, Any]:
    """Teacher-forced action accuracy on the first `episodes` held-out episodes (all by default)
    of the level's `quality` dataset, with their own missions and with `other_missions`:
    `{"own_mission": {...}, "other_mission": {...}, "drop": own - other, "first_step_drop"}`,
    plus `"counterfactual"` and `"counterfactual_agreement"` where the data has the counterfactual
    columns (module docstring)."""
    from ..data import heldout_split, load_episodes  # reading data pulls in `datasets`
    from ..data.schema import COUNTERFACTUAL_ACTIONS, COUNTERFACTUAL_MISSION, NO_COUNTERFACTUAL, has_counterfactual

    card = babyai_card(task, _MEASURED)
    table = load_episodes(card.name, quality)
    _, heldout = heldout_split(table.num_episodes, heldout_fraction)
    chosen = [int(e) for e in heldout[:episodes]]
    own = offline_action_metrics(model, card.name, table, chosen)
    other = offline_action_metrics(model, card.name, table, chosen,
                                   shown_missions=other_missions(table.episode_values("mission"), chosen))
    result = {"quality": quality, "episodes": len(chosen), "steps": own["steps"],
              "own_mission": own, "other_mission": other,
              "drop": own["action_accuracy"] - other["action_accuracy"],
              "first_step_drop": own["first_step_action_accuracy"] - other["first_step_action_accuracy"]}
    if has_counterfactual(table):
        missions = table.episode_values(COUNTERFACTUAL_MISSION)
        result["counterfactual"] = offline_action_metrics(model, card.name, table, chosen,
                                                          shown_missions={e: missions[e] for e in chosen},
                                                          targets=COUNTERFACTUAL_ACTIONS)
        labels, logged = table.steps(COUNTERFACTUAL_ACTIONS), table.steps("actions")
        pairs = [(labels.episode(e), logged.episode(e)) for e in chosen]
        agree = np.concatenate([(c == a)[c != NO_COUNTERFACTUAL] for c, a in pairs])
        result["counterfactual_agreement"] = float(agree.mean())
    return result


def mission_reliance(model: Any, task: str, episodes: int | None = None, quality: str = "expert") -> dict[str, Any]:
    """Both measures on one level: `{"task", "offline": offline_reliance(...), "online":
    success_with_other_missions(...)}`, each over its first `episodes` (held-out episodes of the
    `quality` data, card seeds)."""
    card = babyai_card(task, _MEASURED)
    return {"task": card.name, "offline": offline_reliance(model, card.name, episodes, quality),
            "online": success_with_other_missions(model, card.name, episodes)}


def main(argv: list[str] | None = None) -> int:
    return diagnostic_main(__doc__.split("\n\n")[0], mission_reliance, argv, data_quality=True,
                           tasks_help="a BabyAI level with more than one mission (repeatable)",
                           episodes_help="the first N held-out episodes and card seeds (default: all)")
