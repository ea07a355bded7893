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


def offline_action_metrics(model: PDiTForMultiTask, task: str, table: Any, episodes: Sequence[int],
                           num_envs: int = 16, use_cache: bool | None = None,
                           precision: str = "fp32", shown_missions: Mapping[int, str] | None = None) -> dict[str, Any]:
    """Action accuracy (discrete) or mean squared error (continuous, averaged over dimensions) of
    the model's greedy action at every step of the dataset episodes `episodes`, teacher-forced
    along the logged actions and rewards, and the same over each episode's first step alone
    (`first_step_...`: a decision with no history to copy from). `table` is a
    `generalist.data.EpisodeTable`.

    Discrete actions also get the copycat check (Wen et al. 2020, "Fighting copycat agents"):
    `action_repeat_rate`, the share of later steps whose logged action repeats the previous one
    (the accuracy of a predictor that copies its last action), and `changed_action_accuracy`, the
    accuracy on the steps where the logged action changes, where copying always fails. High
    accuracy that matches the repeat rate, with a low changed-step accuracy, means the model
    predicts from its action history rather than from what it observes.

    `shown_missions` (BabyAI) replaces the mission the model reads in the episodes it names, all
    else logged as it was: how much the accuracy falls says how much the decisions read the
    mission (`generalist.evaluation.mission_reliance`)."""
    from ..data.schema import EPISODE_OBSERVATION_COLUMNS, OBSERVATION_COLUMNS  # reading data pulls in `datasets`

    card = get_task(task)
    columns = {c: table.steps(c) for c in OBSERVATION_COLUMNS[card.domain]}
    constant = {c: table.episode_values(c) for c in EPISODE_OBSERVATION_COLUMNS[card.domain]}
    if shown_missions:
        if "mission" not in constant:
            raise InvalidValueError(f"{task}: shown_missions replaces BabyAI missions; a {card.domain} task has none")
        constant["mission"] = [shown_missions.get(e, mission) for e, mission in enumerate(constant["mission"])]
    logged, rewards = table.steps("actions"), table.steps("rewards")
    lengths = np.diff(logged.offsets)
    episode_return = {int(e): float(rewards.episode(e).sum(dtype=np.float64)) for e in episodes}
    queue = deque(episode_return)
    n = min(num_envs, len(queue))
    slot = np.asarray([queue.popleft() for _ in range(n)])
    t = np.zeros(n, dtype=np.int64)
    active = np.ones(n, dtype=bool)
    use_cache = model.supports_perception_cache if use_cache is None else use_cache
    state = rollout.initial_state(model, card.name, n, [episode_return[e] for e in slot], use_cache, precision)
    total, first, steps = 0.0, 0.0, 0
    later, repeated, changed_correct = 0, 0, 0.0
    while active.any():
        observations = {c: column.take(column.offsets[slot] + t) for c, column in columns.items()}
        observations.update({c: [values[e] for e in slot] for c, values in constant.items()})
        earned = rewards.take(rewards.offsets[slot] + np.maximum(t - 1, 0))  # ignored where t == 0
        predicted, state = rollout.act(model, card.name, observations, state, earned)
        taken = logged.take(logged.offsets[slot] + t)
        state = rollout.set_last_actions(state, taken)
        if card.action_space.kind == "discrete":
            scores = (predicted == taken).astype(np.float64)
            continuing = active & (t > 0)
            repeats = taken == logged.take(logged.offsets[slot] + np.maximum(t - 1, 0))
            later += int(continuing.sum())
            repeated += int((continuing & repeats).sum())
            changed_correct += float(scores[continuing & ~repeats].sum())
        else:
            scores = ((predicted - taken) ** 2).mean(axis=-1)
        total += float(scores[active].sum())
        first += float(scores[active & (t == 0)].sum())
        steps += int(active.sum())
        t += active
        for i in np.flatnonzero(active & (t == lengths[slot])):
            if queue:
                slot[i], t[i] = queue.popleft(), 0
                state = rollout.reset(state, [i], episode_return[slot[i]])
            else:  # nothing left for this slot: it replays its last step, outside the metric
                active[i], t[i] = False, t[i] - 1
    metric = "action_accuracy" if card.action_space.kind == "discrete" else "action_mse"
    metrics = {"episodes": len(episodes), "steps": steps, metric: total / steps, f"first_step_{metric}": first / len(episodes)}
    if card.action_space.kind == "discrete":
        changed = later - repeated
        metrics["action_repeat_rate"] = repeated / later if later else None
        metrics["changed_action_accuracy"] = changed_correct / changed if changed else None
    return metrics
