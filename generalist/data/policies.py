"""Behaviour policies as they act while episodes are recorded, and their weights on disk.

A `PolicySpec` (picklable: kind, weights, epsilon) is rebuilt into an acting policy inside each
worker; `record_episode` plays one seeded episode with it. Every acting policy is a
`generalist.policy.Policy` over a batch of one environment: the random one is the harness's own
`RandomPolicy`; the others (minigrid's bot, the SB3 behaviour policies) are `Controller`s,
written for one environment, behind `ControllerPolicy` (generalist/policy.py says how to add
one). Trained policies live as safetensors weights plus a JSON card (no pickles) under
`<home>/policies/<task>/`, or shipped in `pretrained/behaviour/`; `find_policy` picks the user's own first. Training them is
`generalist.data.behaviour`; collecting datasets with them is `generalist.data.collect`.
"""
from __future__ import annotations

import collections
import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from generalist._specs import spec_dir
from generalist.data.schema import Episode, make_episode
from generalist.data.storage import policy_dir
from generalist.envs import make_env, observation_space_for
from generalist.io import atomic_write_text
from generalist.policy import ControllerPolicy, Policy, RandomPolicy, batch_of_one
from generalist.tasks import TaskSpec, get_task

#: SAC hyper-parameters (SB3 defaults made explicit, so a saved policy can be rebuilt exactly).
SAC_NET_ARCH = [256, 256]
SAC_KWARGS: dict[str, Any] = dict(learning_rate=3e-4, batch_size=256, tau=0.005, gamma=0.99, train_freq=1,
                                  gradient_steps=1, ent_coef="auto")
#: Frames a PPO behaviour policy sees at once (SB3's VecFrameStack); the dataset stores each once.
FRAME_STACK = 4


def episode_seed(seed: int, index: int) -> int:
    """The reset seed of episode `index` of a collection seeded `seed` (independent streams)."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


@dataclass(frozen=True)
class PolicySpec:
    """A behaviour policy: `kind` in {'random', 'babyai-bot', 'sac', 'ppo', 'scripted'}, its saved
    weights for the trained ones, and the epsilon of epsilon-greedy noise (Atari)."""

    kind: str
    path: str | None = None
    epsilon: float = 0.0
    deterministic: bool = False


class BabyAIBotController:
    """A `Controller`: minigrid's BabyAIBot. It plans from the true level state, so it is
    rebuilt every episode."""

    def reset(self, env: gym.Env, seed: int) -> None:
        from minigrid.utils.baby_ai_bot import BabyAIBot

        self.bot = BabyAIBot(env)

    def __call__(self, observation: dict[str, Any]) -> int:
        return int(self.bot.replan())


class _SACController:
    """A `Controller`: a saved SAC actor over the state vector; actions sampled (D4RL rolled out
    the stochastic policy), with torch's generator seeded per episode."""

    def __init__(self, spec: PolicySpec, task: TaskSpec, env: gym.Env) -> None:
        self.policy = load_policy(spec, task, env.action_space)
        self.deterministic = spec.deterministic

    def reset(self, env: gym.Env, seed: int) -> None:
        torch.manual_seed(seed)

    def __call__(self, observation: dict[str, Any]) -> np.ndarray:
        action, _ = self.policy.predict(observation["state"], deterministic=self.deterministic)
        return action


class _PPOFrameController:
    """A `Controller`: a saved PPO policy fed the last 4 frames (zeros before the first, as SB3's
    VecFrameStack), acting greedily except with probability epsilon, when it acts uniformly at
    random. The stack is the policy's input only: the dataset stores each frame once."""

    def __init__(self, spec: PolicySpec, task: TaskSpec, env: gym.Env) -> None:
        self.policy = load_policy(spec, task, env.action_space)
        self.epsilon, self.n = spec.epsilon, env.action_space.n
        self.deterministic = spec.deterministic

    def reset(self, env: gym.Env, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        torch.manual_seed(seed)
        shape = tuple(self.policy.observation_space.shape[1:])
        self.frames = collections.deque([np.zeros(shape, np.uint8)] * FRAME_STACK, maxlen=FRAME_STACK)

    def __call__(self, observation: dict[str, Any]) -> int:
        self.frames.append(observation["frame"])
        if self.rng.random() < self.epsilon:
            return int(self.rng.integers(self.n))
        action, _ = self.policy.predict(np.stack(self.frames), deterministic=self.deterministic)
        return int(action)


def _make_policy(spec: PolicySpec, task: TaskSpec, env: gym.Env) -> Policy:
    """The acting policy of `spec` over the one environment `env` (a controller is wrapped)."""
    if spec.kind == "random":
        return RandomPolicy(task, 1)
    if spec.kind == "babyai-bot":
        return ControllerPolicy([env], [BabyAIBotController()])
    if spec.kind == "sac":
        return ControllerPolicy([env], [_SACController(spec, task, env)])
    if spec.kind == "ppo":
        return ControllerPolicy([env], [_PPOFrameController(spec, task, env)])
    if spec.kind == "scripted":
        from .scripted_atari import make_scripted

        return ControllerPolicy([env], [make_scripted(task.name, spec.epsilon)])
    raise ValueError(f"unknown policy kind {spec.kind!r}")


def record_episode(env: gym.Env, policy: Policy, task: TaskSpec, seed: int, max_steps: int | None = None) -> Episode:
    """One episode of `policy` (a `Policy` over one environment: `ControllerPolicy([env], [c])`
    for a controller `c`) in `env` reset with `seed`; `max_steps` caps it (then truncated).

    A step that both terminates and hits the time limit counts as terminated (no bootstrapping
    past a true end), as D4RL's terminals take precedence over its timeouts.
    """
    observation, _ = env.reset(seed=seed)
    return record_from(env, policy, task, observation, seed, max_steps)


def record_from(env: gym.Env, policy: Policy, task: TaskSpec, observation: dict[str, Any], seed: int,
                max_steps: int | None = None) -> Episode:
    """`record_episode` from an environment already reset (and perhaps changed since: the
    contrast data gives a reset BabyAI level another mission), whose first observation is
    `observation`; `seed` is the row's seed column."""
    policy.reset(np.ones(1, dtype=bool), [None], [seed])
    observations, actions, rewards = [observation], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        action = policy.act(batch_of_one(observation), np.asarray(rewards[-1:]) if rewards else None)[0]
        observation, reward, terminated, truncated, _ = env.step(action)
        observations.append(observation)
        actions.append(action)
        rewards.append(reward)
        truncated = truncated or (max_steps is not None and len(actions) >= max_steps)
    return make_episode(task, observations, actions, rewards, terminated, truncated and not terminated, seed)


class EpisodeRecorder:
    """An environment and a policy kept for many episodes (one per worker process)."""

    def __init__(self, task_name: str, policy: PolicySpec, max_steps: int | None) -> None:
        self.task = get_task(task_name)
        self.env = make_env(self.task)
        self.policy = _make_policy(policy, self.task, self.env)
        self.max_steps = max_steps

    def run(self, seeds: Sequence[int]) -> list[Episode]:
        return [record_episode(self.env, self.policy, self.task, s, self.max_steps) for s in seeds]


def _policy_observation_space(task: TaskSpec) -> spaces.Box:
    raw = observation_space_for(task)
    if task.domain == "atari":
        return spaces.Box(0, 255, (FRAME_STACK, *raw["frame"].shape), np.uint8)
    return raw["state"]


def policy_files(task: TaskSpec, name: str) -> tuple[Path, Path]:
    """Where behaviour policy `name` of `task` is trained to: its weights and its JSON card."""
    directory = policy_dir(task)
    return directory / f"{name}.safetensors", directory / f"{name}.json"


def save_policy(model: Any, task: TaskSpec, name: str, card: dict[str, Any]) -> Path:
    """Write an SB3 model's policy weights (safetensors) and its card (JSON); returns the weights path."""
    from safetensors.torch import save_model

    weights, meta = policy_files(task, name)
    weights.parent.mkdir(parents=True, exist_ok=True)
    tmp = weights.with_suffix(".tmp")
    save_model(model.policy, str(tmp))  # save_model handles PPO's shared feature extractor
    tmp.replace(weights)
    meta.write_text(json.dumps({"task": task.name, "name": name, **card}, indent=2) + "\n", encoding="utf-8")
    return weights


def load_policy(spec: PolicySpec, task: TaskSpec, action_space: spaces.Space) -> Any:
    """Rebuild a saved SB3 policy from its safetensors weights (no pickle is ever loaded)."""
    from safetensors.torch import load_model

    constant = lambda _: 0.0  # noqa: E731 - no optimiser is stepped at rollout time
    if spec.kind == "sac":
        from stable_baselines3.sac.policies import SACPolicy

        policy = SACPolicy(_policy_observation_space(task), action_space, constant, net_arch=SAC_NET_ARCH)
    else:
        from stable_baselines3.common.policies import ActorCriticCnnPolicy

        policy = ActorCriticCnnPolicy(_policy_observation_space(task), action_space, constant)
    load_model(policy, spec.path)
    return policy.eval()


def policy_card(task: TaskSpec, name: str) -> dict[str, Any]:
    """The JSON card of the behaviour policy `name` that `find_policy` picks."""
    weights = find_policy(task, name)
    if weights is None:
        raise FileNotFoundError(f"{task.name}: no behaviour policy {name!r} in {policy_dir(task)} or shipped")
    return read_policy_card(weights)


def read_policy_card(weights: Path) -> dict[str, Any]:
    """The JSON card beside a behaviour policy's weights."""
    return json.loads(weights.with_suffix(".json").read_text(encoding="utf-8"))


def shipped_policy_dir(task: str | TaskSpec) -> Path | None:
    """`pretrained/behaviour/<task name with dashes>/` of the checkout or the installed package
    (`$GENERALIST_PRETRAINED` overrides the `pretrained/` folder), or None if there is none.

    The project commits the behaviour policies it trained (a few MB) so that nobody pays their
    training again: a collection on a fresh clone only rolls them out.
    """
    override = os.environ.get("GENERALIST_PRETRAINED")
    try:
        root = Path(override) if override else spec_dir("pretrained")
    except FileNotFoundError:
        return None
    return root / "behaviour" / get_task(task).name.replace("/", "-")


def find_policy(task: str | TaskSpec, name: str) -> Path | None:
    """The weights of behaviour policy `name`: the one trained under `<home>/policies/` (the
    user's own, or a retrained one) first, else the shipped one, else None."""
    task = get_task(task)
    shipped = shipped_policy_dir(task)
    for weights in (policy_files(task, name)[0], shipped and shipped / f"{name}.safetensors"):
        if weights and weights.is_file() and weights.with_suffix(".json").is_file():
            return weights
    return None


def ship_policy(task: str | TaskSpec, name: str, retrain_command: str) -> Path:
    """Copy behaviour policy `name` from `<home>/policies/` into the shipped folder
    (`shipped_policy_dir`) with its JSON card and a Markdown card rendered from it; returns the folder.

    `retrain_command` is what regenerates the policy from nothing, written on the card.
    """
    task = get_task(task)
    weights, meta = policy_files(task, name)
    target = shipped_policy_dir(task)
    if target is None:
        raise FileNotFoundError("no pretrained/ folder beside the package; set GENERALIST_PRETRAINED")
    target.mkdir(parents=True, exist_ok=True)
    card = {**read_policy_card(weights), "retrain_command": retrain_command}
    shutil.copyfile(weights, target / weights.name)
    atomic_write_text(target / meta.name, json.dumps(card, indent=2) + "\n")
    atomic_write_text(target / f"{name}.md", _policy_markdown(card))
    return target


def _policy_markdown(card: dict[str, Any]) -> str:
    """A human-readable policy card: what it is, how it was trained, how well it does."""
    lines = [f"# {card['task']}: {card['name']}", "", f"- algorithm: {card['algorithm']}, `{card['policy']}`"]
    hyper = {k: card[k] for k in ("net_arch", *SAC_KWARGS, "buffer_size", "learning_starts", "seed") if k in card}
    lines.append("- hyper-parameters: " + ", ".join(f"{k}={v}" for k, v in hyper.items()))
    lines.append(f"- environment steps: {card['train_steps']:,}; training wall time {card['train_wall_seconds'] / 60:.1f} "
                 "min (one thread of a shared 2-core Xeon)" + (f"; resumed at steps {card['resumed_at']}"
                                                                if card.get("resumed_at") else ""))
    if "medium_target" in card:
        lines.append(f"- medium target (in-training return over {card['in_training_eval_episodes']} episodes): "
                     f"{card['medium_target']:.1f}, reached: {card['target_reached']}")
    for key, label in (("eval", "deterministic actions"), ("eval_stochastic", "sampled actions (as collected)")):
        if key in card:
            e = card[key]
            lines.append(f"- evaluation, {label}: {e['mean']:.1f} +- {e['std']:.1f} (min {e['min']:.1f}, max "
                         f"{e['max']:.1f}; normalised {get_task(card['task']).normalized_score(e['mean']):.1f}) over "
                         f"{e['episodes']} episodes seeded {e['seeds']}")
    lines += [f"- trained by: `{card['command']}`", f"- retrain from nothing: `{card['retrain_command']}`", ""]
    return "\n".join(lines)
