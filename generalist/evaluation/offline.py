"""Offline action metrics: the model teacher-forced along held-out dataset episodes."""
from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .. import rollout
from ..errors import InvalidValueError
from ..modeling_pdit import PDiTForMultiTask
from ..tasks import get_task
from .episode_loop import DEFAULT_NUM_ENVS


def offline_action_metrics(model: PDiTForMultiTask, task: str, table: Any, episodes: Sequence[int],
                           num_envs: int = DEFAULT_NUM_ENVS, use_cache: bool | None = None,
                           precision: str = "fp32", shown_missions: Mapping[int, str] | None = None,
                           targets: str | None = None) -> dict[str, Any]:
    """Action accuracy (discrete) or mean squared error (continuous, averaged over dimensions) of
    the model's greedy action at every step of the dataset episodes `episodes`, teacher-forced
    along the logged actions and rewards, and the same over each episode's first step alone
    (`first_step_...`: a decision with no history to copy from). `table` is a
    `generalist.data.EpisodeTable`.

    Discrete actions also get the copycat check (`_copycat_check`; Wen et al. 2020, "Fighting
    Copycat Agents in Behavioral Cloning from Observation Histories"): the accuracies of the two
    shortcuts a model may take, copying its last action and always playing the most common one,
    and its accuracy on the steps where the logged action changes, where copying always fails.
    An accuracy at a shortcut's, with a changed-step accuracy at the majority action's, means the
    model decides from its history or its prior, not from what it observes.

    `shown_missions` (BabyAI) replaces the mission the model reads in the episodes it names, all
    else logged as it was: how much the accuracy falls says how much the decisions read the
    mission (`generalist.evaluation.mission_reliance`). `targets` names a per-step column of
    `table` to score against instead of the logged actions, which still feed the model (BabyAI's
    `counterfactual_actions`, with the other missions shown); its NO_COUNTERFACTUAL steps are not
    scored. The copycat check then compares the target with the previous logged action."""
    from ..data.schema import EPISODE_OBSERVATION_COLUMNS, NO_COUNTERFACTUAL, OBSERVATION_COLUMNS  # pulls in `datasets`

    card = get_task(task)
    columns = {c: table.steps(c) for c in OBSERVATION_COLUMNS[card.domain]}
    constant = {c: table.episode_values(c) for c in EPISODE_OBSERVATION_COLUMNS[card.domain]}
    if shown_missions:
        if "mission" not in constant:
            raise InvalidValueError(f"{task}: shown_missions replaces BabyAI missions; a {card.domain} task has none")
        constant["mission"] = [shown_missions.get(e, mission) for e, mission in enumerate(constant["mission"])]
    logged, rewards = table.steps("actions"), table.steps("rewards")
    target_column = None if targets is None else table.steps(targets)
    lengths = np.diff(logged.offsets)
    episode_return = {int(e): float(rewards.episode(e).sum(dtype=np.float64)) for e in episodes}
    queue = deque(episode_return)
    n = min(num_envs, len(queue))
    slot = np.asarray([queue.popleft() for _ in range(n)])
    t = np.zeros(n, dtype=np.int64)
    active = np.ones(n, dtype=bool)
    use_cache = model.supports_perception_cache if use_cache is None else use_cache
    state = rollout.initial_state(model, card.name, n, [episode_return[e] for e in slot], use_cache, precision)
    # per loop step, over the slots still in the metric: scores, the logged action beside the
    # previous step's, the predicted action, and the step's index in its episode
    scored: list[np.ndarray] = []
    logged_steps: list[np.ndarray] = []
    predicted_steps: list[np.ndarray] = []
    step_index: list[np.ndarray] = []
    while active.any():
        observations = {c: column.take(column.offsets[slot] + t) for c, column in columns.items()}
        observations.update({c: [values[e] for e in slot] for c, values in constant.items()})
        earned = rewards.take(rewards.offsets[slot] + np.maximum(t - 1, 0))  # ignored where t == 0
        predicted, state = rollout.act(model, card.name, observations, state, earned)
        taken = logged.take(logged.offsets[slot] + t)
        state = rollout.set_last_actions(state, taken)
        if target_column is None:
            expected, counted = taken, active
        else:
            expected = target_column.take(logged.offsets[slot] + t)
            counted = active & (expected != NO_COUNTERFACTUAL)
        if card.action_space.kind == "discrete":
            scores = (predicted == expected).astype(np.float64)
            previous = logged.take(logged.offsets[slot] + np.maximum(t - 1, 0))
            logged_steps.append(np.stack([expected, previous], axis=-1)[counted])
            predicted_steps.append(np.asarray(predicted)[counted])
        else:
            scores = ((predicted - expected) ** 2).mean(axis=-1)
        scored.append(scores[counted])
        step_index.append(t[counted].copy())
        t += active
        for i in np.flatnonzero(active & (t == lengths[slot])):
            if queue:
                slot[i], t[i] = queue.popleft(), 0
                state = rollout.reset(state, [i], episode_return[slot[i]])
            else:  # nothing left for this slot: it replays its last step, outside the metric
                active[i], t[i] = False, t[i] - 1
    scores, t = np.concatenate(scored), np.concatenate(step_index)
    metric = "action_accuracy" if card.action_space.kind == "discrete" else "action_mse"
    metrics = {"episodes": len(episodes), "steps": len(scores), metric: float(scores.mean()),
               f"first_step_{metric}": float(scores[t == 0].mean())}
    if card.action_space.kind == "discrete":
        metrics.update(_copycat_check(card.action_space.n, scores, np.concatenate(logged_steps),
                                      np.concatenate(predicted_steps), t))
    return metrics


def _copycat_check(n: int, correct: np.ndarray, logged: np.ndarray, predicted: np.ndarray,
                   t: np.ndarray) -> dict[str, Any]:
    """The copycat check over the evaluated steps of a discrete task (`logged`: [steps, 2], each
    step's logged action and the previous step's): the two predictors a model may collapse to,
    copying the last action (`action_repeat_rate`, its accuracy over the steps with a previous
    step) and always playing the most common logged action (`majority_action_accuracy`), the
    model's accuracy where the logged action changes beside the majority action's there, the
    shares of each action logged and predicted, and each action's recall (the accuracy on the
    steps that log it; None for an action never logged): a rare action, such as Breakout's serve,
    can stay below the argmax where it is due while the accuracy hardly notices."""
    continuing = t > 0
    repeats = logged[:, 0] == logged[:, 1]
    changed = continuing & ~repeats
    logged_share = np.bincount(logged[:, 0], minlength=n) / len(logged)
    majority = int(logged_share.argmax())
    def rate(mask: np.ndarray, values: np.ndarray) -> float | None:
        return float(values[mask].mean()) if mask.any() else None
    return {"action_repeat_rate": rate(continuing, repeats),
            "majority_action_accuracy": float(logged_share[majority]),
            "changed_action_accuracy": rate(changed, correct),
            "changed_majority_action_accuracy": rate(changed, logged[:, 0] == majority),
            "logged_action_share": [round(float(v), 4) for v in logged_share],
            "predicted_action_share": [round(float(v), 4) for v in np.bincount(predicted, minlength=n) / len(predicted)],
            "action_recall": [rate(logged[:, 0] == a, correct) for a in range(n)]}
