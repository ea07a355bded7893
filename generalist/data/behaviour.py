"""Training the behaviour policies the datasets are collected with (stable-baselines3).

MuJoCo: one resumable SAC run per task, checkpointed, whose policy is saved when it reaches the
medium target (about a third of the expert return, as D4RL did) and again at the end (expert),
with its replay buffer kept for `medium-replay`. Atari: PPO over a 4-frame stack. Every saved
policy gets a card with its seeded evaluation, rolled out by the collections' own code
(`generalist.data.policies`).
"""
from __future__ import annotations

import json
import logging
import math
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from generalist.data.policies import (
    FRAME_STACK,
    SAC_KWARGS,
    SAC_NET_ARCH,
    EpisodeRecorder,
    PolicySpec,
    episode_seed,
    save_policy,
)
from generalist.data.schema import Episode, make_episode
from generalist.data.storage import policy_dir, save_episodes
from generalist.envs import make_env
from generalist.errors import InvalidValueError
from generalist.io import atomic_write_text
from generalist.tasks import TaskSpec, get_task

logger = logging.getLogger(__name__)

#: SAC checkpoints (policy, optimisers, replay buffer) every this many environment steps.
CHECKPOINT_EVERY = 10_000
#: Seeded episodes behind a behaviour policy card's return.
CARD_EVAL_EPISODES = 10
#: PPO on Atari: the RL Zoo's hyper-parameters for AtariWrapper envs, with a 4-frame stack.
PPO_KWARGS: dict[str, Any] = dict(n_steps=128, n_epochs=4, batch_size=256, learning_rate=2.5e-4, clip_range=0.1,
                                  ent_coef=0.01, vf_coef=0.5)
PPO_ENVS = 8


class _SingleKey(gym.ObservationWrapper):
    """The raw dict's one array as the observation (SB3's policies take arrays, not dicts);
    `channel_first` adds a leading channel axis to a frame for SB3's CNN."""

    def __init__(self, env: gym.Env, key: str, channel_first: bool = False) -> None:
        super().__init__(env)
        self.key, self.channel_first = key, channel_first
        space = env.observation_space[key]
        self.observation_space = (spaces.Box(0, 255, (1, *space.shape), np.uint8) if channel_first else space)

    def observation(self, observation: dict[str, Any]) -> np.ndarray:
        value = observation[self.key]
        return value[None] if self.channel_first else value


def _replay_episodes(buffer: Any, policy: Any, task: TaskSpec) -> list[Episode]:
    """Cut an SB3 replay buffer (one env, not wrapped around) into episodes, in insertion order.

    The buffer holds SAC's actions scaled to [-1, 1]; they are mapped back to the environment's
    bounds with the policy's own `unscale_action`, which is exactly what the environment was sent.
    The last, unfinished episode is kept and marked truncated.
    """
    n = buffer.size()
    obs, next_obs = buffer.observations[:n, 0], buffer.next_observations[:n, 0]
    actions = policy.unscale_action(buffer.actions[:n, 0])
    rewards, dones, timeouts = buffer.rewards[:n, 0], buffer.dones[:n, 0] > 0, buffer.timeouts[:n, 0] > 0
    ends = list(np.flatnonzero(dones))
    if not ends or ends[-1] != n - 1:
        ends.append(n - 1)
    episodes, start = [], 0
    for end in ends:
        states = [{"state": s} for s in obs[start:end + 1]] + [{"state": next_obs[end]}]
        terminated = bool(dones[end] and not timeouts[end])
        episodes.append(make_episode(task, states, actions[start:end + 1], rewards[start:end + 1],
                                     terminated, not terminated, -1))
        start = end + 1
    return episodes


def _evaluate(model: Any, env: gym.Env, episodes: int) -> float:
    from stable_baselines3.common.evaluation import evaluate_policy

    mean, _ = evaluate_policy(model, env, n_eval_episodes=episodes, deterministic=True)
    return float(mean)


def seeded_evaluation(task: str | TaskSpec, spec: PolicySpec, episodes: int = CARD_EVAL_EPISODES) -> dict[str, Any]:
    """A saved policy's return over `episodes` episodes seeded like the evaluation harness
    (`seed_base + i` of the task card), rolled out by the same code as the collections.

    This is the number a policy card reports: reproducible from the card alone, unlike the quick
    in-training evaluations that only decide when to stop. The rollouts seed torch per episode;
    the caller's torch random state is restored, so evaluating inside a training run leaves the
    run's random stream alone.
    """
    task = get_task(task)
    seeds = [task.evaluation.seed_base + i for i in range(episodes)]
    with torch.random.fork_rng():
        returns = [float(np.sum(e["rewards"])) for e in EpisodeRecorder(task.name, spec, None).run(seeds)]
    return {"episodes": episodes, "seeds": f"{seeds[0]}..{seeds[-1]}", "deterministic": spec.deterministic,
            "mean": float(np.mean(returns)), "std": float(np.std(returns)), "min": min(returns),
            "max": max(returns), "returns": [round(r, 1) for r in returns]}


def _sac_policy_card_eval(task: TaskSpec, weights: Path) -> dict[str, Any]:
    """Both evaluations of a saved SAC actor: deterministic (its score) and stochastic (what the
    rollouts of a collection do, so a collection's returns are comparable to the card)."""
    return {"eval": seeded_evaluation(task, PolicySpec("sac", str(weights), deterministic=True)),
            "eval_stochastic": seeded_evaluation(task, PolicySpec("sac", str(weights)))}


def sac_env(task: str | TaskSpec, seed: int) -> gym.Env:
    """The environment SAC trains and is evaluated on: the task's own (the harness's pipeline),
    its state array as the observation, episodes recorded by SB3's Monitor."""
    from stable_baselines3.common.monitor import Monitor

    return Monitor(_SingleKey(make_env(task, seed=seed), "state"))


def new_sac(env: gym.Env, seed: int, learning_starts: int, algorithm: type | None = None, **overrides: Any) -> Any:
    """A SAC learner on `env` with the project's settings (`SAC_NET_ARCH`, `SAC_KWARGS`, which
    `overrides` replace): SB3's SAC, or `algorithm`, another class with its API (sbx's SAC)."""
    if algorithm is None:
        from stable_baselines3 import SAC as algorithm
    return algorithm("MlpPolicy", env, learning_starts=learning_starts, seed=seed, verbose=0,
                     policy_kwargs={"net_arch": SAC_NET_ARCH}, **{**SAC_KWARGS, **overrides})


class _SACRun:
    """One resumable SAC training run of a task, checkpointed under `<home>/policies/<task>/sac-run/`.

    A checkpoint is a folder `step-<N>-<time>/` holding the policy, target critics, the three optimisers,
    the entropy coefficient and the torch / numpy random states (`training.pt`, loaded with
    `weights_only=True`: no pickle), the filled part of the replay buffer (`replay.npz`) and the
    run's bookkeeping (`state.json`: steps, evaluation history, medium card, wall time). It is
    written to `<folder>.tmp/`, renamed, and only then named by the `LATEST` file (itself replaced
    atomically), so a kill at any point leaves the previous checkpoint usable.

    What a resume cannot restore is the environment's state: the episode in progress at the
    checkpoint ends there (its last stored transition is marked as a time-out, i.e. truncated,
    which SAC bootstraps through) and the environment restarts from a reset seeded by the step.
    """

    def __init__(self, task: TaskSpec, seed: int, buffer_size: int, learning_starts: int, eval_every: int,
                 eval_episodes: int) -> None:
        self.task, self.seed, self.learning_starts = task, seed, learning_starts
        self.eval_every, self.eval_episodes = eval_every, eval_episodes
        self.directory = policy_dir(task) / "sac-run"
        env = sac_env(task, seed)
        self.eval_env = sac_env(task, seed + 1_000_003)
        self.model = new_sac(env, seed, learning_starts, buffer_size=max(buffer_size, 1))
        self.history: list[tuple[int, float]] = []
        self.medium: dict[str, Any] = {}
        self.resumed_at: list[int] = []
        self.wall_before, self.started = 0.0, time.monotonic()
        self.saved_as: tuple[int, bool] | None = None  # (steps, medium saved) of the last checkpoint

    @property
    def steps(self) -> int:
        return int(self.model.num_timesteps)

    def wall_seconds(self) -> float:
        return self.wall_before + time.monotonic() - self.started

    # -------------------------------------------------------------------------- checkpoints

    def checkpoint(self) -> None:
        """Write the run's state atomically (see the class docstring), unless it is already saved."""
        if self.saved_as == (self.steps, bool(self.medium)):
            return
        final = self.directory / f"step-{self.steps}-{time.time_ns()}"  # unique: LATEST never names a removed one
        tmp = final.with_name(final.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        model = self.model
        torch.save({"policy": model.policy.state_dict(), "actor_optimizer": model.actor.optimizer.state_dict(),
                    "critic_optimizer": model.critic.optimizer.state_dict(),
                    "ent_coef_optimizer": model.ent_coef_optimizer.state_dict(),
                    "log_ent_coef": model.log_ent_coef.detach().clone(), "torch_rng": torch.get_rng_state()},
                   tmp / "training.pt")
        _save_buffer(model.replay_buffer, tmp / "replay.npz")
        _, keys, position, has_gauss, gauss = np.random.get_state()
        np.save(tmp / "numpy_rng.npy", keys)
        state = {"task": self.task.name, "seed": self.seed, "learning_starts": self.learning_starts,
                 "num_timesteps": self.steps, "n_updates": int(model._n_updates), "episode_num": int(model._episode_num),
                 "history": self.history, "medium": self.medium, "resumed_at": self.resumed_at,
                 "wall_seconds": self.wall_seconds(), "numpy_rng": [int(position), int(has_gauss), float(gauss)]}
        (tmp / "state.json").write_text(json.dumps(state, indent=1) + "\n", encoding="utf-8")
        tmp.rename(final)
        atomic_write_text(self.directory / "LATEST", final.name)
        for old in self.directory.glob("step-*"):
            if old != final:
                shutil.rmtree(old, ignore_errors=True)
        self.saved_as = (self.steps, bool(self.medium))
        logger.info("%s SAC checkpoint at step %d (%s)", self.task.name, self.steps, final)

    def latest(self) -> Path | None:
        """The folder `LATEST` names, or None when there is no finished checkpoint."""
        pointer = self.directory / "LATEST"
        return self.directory / pointer.read_text(encoding="utf-8").strip() if pointer.is_file() else None

    def resume(self) -> bool:
        """Load the latest checkpoint into this run if there is one; returns whether it did."""
        folder = self.latest()
        if folder is None:
            return False
        state = json.loads((folder / "state.json").read_text(encoding="utf-8"))
        expected = {"task": self.task.name, "seed": self.seed, "learning_starts": self.learning_starts}
        for key, value in expected.items():
            if state[key] != value:
                raise InvalidValueError(f"{self.directory} holds a SAC run with {key}={state[key]!r}, not {value!r}: rerun "
                                 "with the same options to continue it, or with --retrain to discard it")
        model = self.model
        saved = torch.load(folder / "training.pt", weights_only=True)
        model.policy.load_state_dict(saved["policy"])
        model.actor.optimizer.load_state_dict(saved["actor_optimizer"])
        model.critic.optimizer.load_state_dict(saved["critic_optimizer"])
        model.ent_coef_optimizer.load_state_dict(saved["ent_coef_optimizer"])
        with torch.no_grad():
            model.log_ent_coef.copy_(saved["log_ent_coef"])
        _load_buffer(model.replay_buffer, folder / "replay.npz")
        model.num_timesteps, model._n_updates = state["num_timesteps"], state["n_updates"]
        model._episode_num = state["episode_num"]
        self.history = [tuple(h) for h in state["history"]]
        self.medium, self.wall_before = state["medium"], state["wall_seconds"]
        self.resumed_at = state["resumed_at"] + [self.steps]
        self.saved_as = (self.steps, bool(self.medium))
        torch.set_rng_state(saved["torch_rng"])
        np.random.set_state(("MT19937", np.load(folder / "numpy_rng.npy"), *state["numpy_rng"]))
        model.env.seed(episode_seed(self.seed, self.steps))  # a fresh episode, not the first one again
        logger.info("%s SAC resumed at step %d from %s", self.task.name, self.steps, folder)
        return True

    # -------------------------------------------------------------------------- cards

    def card(self, **extra: Any) -> dict[str, Any]:
        """The policy card: algorithm, every hyper-parameter, steps, wall time, the run's history."""
        return {"algorithm": f"SAC (stable-baselines3 {_sb3_version()})", "policy": "MlpPolicy",
                "net_arch": SAC_NET_ARCH, **{k: v for k, v in SAC_KWARGS.items()}, "buffer_size": self.model.buffer_size,
                "seed": self.seed, "learning_starts": self.learning_starts, "eval_every": self.eval_every,
                "train_steps": self.steps,
                "train_wall_seconds": round(self.wall_seconds(), 1), "resumed_at": list(self.resumed_at),
                "in_training_eval_episodes": self.eval_episodes, "eval_history": [list(h) for h in self.history], **extra}

    def save_policy(self, name: str, command: str, **extra: Any) -> dict[str, Any]:
        """Save the current actor as `name` with its card, evaluated on seeded episodes."""
        card = self.card(command=command, **extra)
        weights = save_policy(self.model, self.task, name, card)
        card.update(_sac_policy_card_eval(self.task, weights))
        save_policy(self.model, self.task, name, card)
        return card


def _sb3_version() -> str:
    import stable_baselines3

    return stable_baselines3.__version__


_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def _save_buffer(buffer: Any, path: Path) -> None:
    """The filled part of an SB3 replay buffer, in insertion order (unrolled if it wrapped)."""
    n = buffer.size()
    order = np.arange(n) if not buffer.full else (np.arange(n) + buffer.pos) % buffer.buffer_size
    np.savez(path, **{name: getattr(buffer, name)[order] for name in _BUFFER_ARRAYS})


def _load_buffer(buffer: Any, path: Path) -> None:
    """Fill `buffer` (possibly larger than the saved one: an expert run continuing a medium run)
    from `_save_buffer`'s file. The last transition becomes a time-out: its episode ends here."""
    with np.load(path) as saved:
        arrays = {name: saved[name] for name in _BUFFER_ARRAYS}
    n = len(arrays["rewards"])
    keep = min(n, buffer.buffer_size)
    for name, values in arrays.items():
        getattr(buffer, name)[:keep] = values[n - keep:]
    buffer.pos, buffer.full = keep % buffer.buffer_size, keep == buffer.buffer_size
    if keep and not buffer.dones[keep - 1].all():
        buffer.dones[keep - 1], buffer.timeouts[keep - 1] = 1.0, 1.0


def train_sac(task: str | TaskSpec, seed: int, stage: str, steps: int, *, medium_target: float | None = None,
              learning_starts: int = 10_000, eval_every: int = 5_000, eval_episodes: int = 5,
              checkpoint_every: int = CHECKPOINT_EVERY, restart: bool = False, command: str = "") -> dict[str, Any]:
    """Train SAC on `task` the D4RL way and save its policies; returns the medium policy's card.

    At every evaluation (mean deterministic return over `eval_episodes`) the first time the
    return reaches `medium_target` (default: a third of the card's expert reference) the policy is
    saved as `sac-medium` and the replay buffer so far becomes the `medium-replay` dataset. With
    `stage="medium"` training stops there or after `steps` steps, whichever comes first (if the
    target was not reached, the final policy is the medium one and both cards say so). With
    `stage="expert"` it continues to `steps` steps and saves `sac-expert`.

    Resumable: every `checkpoint_every` steps, at the medium point and at the end the run is
    checkpointed (`_SACRun`), and a later call continues the latest checkpoint unless `restart`.
    So rerunning an interrupted command continues it, and `expert` continues the `medium` run.

    Runs torch with one intra-op thread (restored afterwards): SAC's 256-wide MLP gains nothing
    from more, and on a shared 2-core machine extra threads spin and ran it several times slower.
    """
    task = get_task(task)
    target = medium_target if medium_target is not None else task.references.expert / 3.0
    run = _SACRun(task, seed, steps, learning_starts, eval_every, eval_episodes)
    if restart:
        shutil.rmtree(run.directory, ignore_errors=True)
    elif run.resume() and stage == "medium" and run.medium:
        return run.medium

    def save_medium(reached: bool) -> None:
        run.medium = run.save_policy("sac-medium", command, medium_target=target, target_reached=reached,
                                     in_training_eval_return=run.history[-1][1] if run.history else None)
        replay = _replay_episodes(run.model.replay_buffer, run.model.policy, task)
        save_episodes(task, "medium-replay", replay, {
            "source": {"kind": "sac replay buffer", **run.medium}, "seed": seed, "command": command,
            "sizes": {"unit": "steps", "requested": run.steps, "full_size": "the buffer up to medium",
                      "full_size_source": "D4RL medium-replay (0.2M to 0.4M transitions on the v2 locomotion tasks)",
                      "caveat": None if reached else f"SAC stopped after {run.steps} steps without reaching "
                      f"the medium target {target:.1f}: the buffer of a shorter run than D4RL's"}})
        run.checkpoint()

    def evaluate() -> None:
        run.history.append((run.steps, _evaluate(run.model, run.eval_env, eval_episodes)))
        logger.info("%s SAC step %d: eval return %.1f (%.0f s)", task.name, *run.history[-1], run.wall_seconds())
        if not run.medium and run.history[-1][1] >= target:
            save_medium(True)

    # learn() in chunks: between two calls the step count, the buffer and the gradient updates
    # agree (inside a callback the step's transition is not stored yet), so that is where the run
    # is evaluated and checkpointed. SB3 continues the episode in progress across the calls.
    chunk = math.gcd(eval_every, checkpoint_every)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        while run.steps < steps and not (stage == "medium" and run.medium):
            run.model.learn(min(chunk - run.steps % chunk, steps - run.steps), reset_num_timesteps=False)
            if run.steps % eval_every == 0:
                evaluate()
            if run.steps % checkpoint_every == 0:
                run.checkpoint()
        if not run.medium:
            logger.warning("%s: SAC reached no eval return of %.1f in %d steps; the final policy is saved as the "
                           "medium policy", task.name, target, run.steps)
            save_medium(False)
        if stage == "expert":
            run.save_policy("sac-expert", command)
        run.checkpoint()
    finally:
        torch.set_num_threads(threads)
    return run.medium


def train_ppo(task: str | TaskSpec, seed: int, steps: int, *, command: str = "") -> Path:
    """Train PPO (CnnPolicy over a 4-frame stack of the task's preprocessed frames) and save it.

    Rewards are clipped to their sign for training only (the usual Atari PPO set-up); the data
    collected afterwards keeps the environment's rewards.
    """
    from stable_baselines3 import PPO
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

    task = get_task(task)

    def make(i: int) -> Callable[[], gym.Env]:  # Monitor before the clipping records the true returns
        return lambda: gym.wrappers.TransformReward(Monitor(_SingleKey(make_env(task, seed=seed + i), "frame", True)),
                                                    np.sign)

    env = VecFrameStack(DummyVecEnv([make(i) for i in range(PPO_ENVS)]), FRAME_STACK, channels_order="first")
    model = PPO("CnnPolicy", env, seed=seed, verbose=0, **PPO_KWARGS)
    model.learn(steps)
    episodes = [info["r"] for info in model.ep_info_buffer]
    return save_policy(model, task, "ppo", {
        "algorithm": "PPO", "policy": "CnnPolicy", "frame_stack": FRAME_STACK, "n_envs": PPO_ENVS, **PPO_KWARGS,
        "seed": seed, "train_steps": model.num_timesteps, "command": command,
        "train_return_last_episodes": float(np.mean(episodes)) if episodes else None})
