"""Shared fixtures: real observations from the real environments, and model batches built from them."""
from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
import torch

from generalist.envs import make_env
from generalist.tasks import get_task
from generalist.tokenization import UnifiedTokenizer, trim_unused_words

# One intra-op thread: the suite's small ops are dominated by thread hand-offs, and with other
# processes on the 2 cores (env workers, a second rank) two threads run several times slower.
torch.set_num_threads(1)

#: One task per domain: a mixed batch over these exercises every modality.
DOMAIN_TASKS = ("babyai/goto-redball", "mujoco/hopper", "atari/pong")


@functools.cache
def real_trajectory(task_name: str, steps: int, seed: int = 0) -> dict[str, np.ndarray | list]:
    """`steps` consecutive raw observations, random actions and rewards from the real environment
    (episodes restart on termination, so the observations are all genuine)."""
    task = get_task(task_name)
    env = make_env(task, seed=seed)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    observations, actions, rewards = [], [], []
    for _ in range(steps):
        observations.append(obs)
        action = env.action_space.sample()
        obs, reward, terminated, truncated, _ = env.step(action)
        actions.append(action)
        rewards.append(reward)
        if terminated or truncated:
            obs, _ = env.reset()
    env.close()
    stacked = {key: np.stack([o[key] for o in observations]) if key != "mission" else [o[key] for o in observations]
               for key in observations[0]}
    return {"observations": stacked, "actions": np.asarray(actions), "rewards": np.asarray(rewards, dtype=np.float32)}


def make_tokenizer(tasks=DOMAIN_TASKS, **settings) -> UnifiedTokenizer:
    """A tokenizer for `tasks` (with `settings` over the spec's) with MuJoCo statistics fitted on real states."""
    tokenizer = UnifiedTokenizer.from_spec(list(tasks), **settings)
    for name in tasks:
        if get_task(name).modality == "state":
            tokenizer.fit_normalization(name, real_trajectory(name, 64)["observations"]["state"])
    return tokenizer


def task_batch(tokenizer: UnifiedTokenizer, task_name: str, b: int = 2, K: int = 4, pad_first: int = 1,
               trim: bool = True) -> dict:
    """A sub-batch of `b` windows of `K` real timesteps; the first window is left-padded by
    `pad_first` timesteps (as at an episode start). Unused mission slots are dropped, as the
    collator does, unless `trim=False`."""
    trajectory = real_trajectory(task_name, b * K)
    obs = trajectory["observations"]
    reshaped = {k: (np.asarray(v, dtype=object).reshape(b, K).tolist() if k == "mission"
                    else np.asarray(v).reshape((b, K) + np.asarray(v).shape[1:])) for k, v in obs.items()}
    # torch.tensor copies: a test that edits its batch must not edit the cached trajectory.
    actions = torch.tensor(trajectory["actions"]).reshape((b, K) + trajectory["actions"].shape[1:])
    if actions.is_floating_point():
        actions = actions.float()
    mask = torch.ones(b, K, dtype=torch.bool)
    mask[0, :pad_first] = False
    rewards = torch.tensor(trajectory["rewards"]).reshape(b, K)
    return {
        "observations": (trim_unused_words if trim else dict)(tokenizer.tokenize(task_name, reshaped)),
        "actions": actions.long() if not actions.is_floating_point() else actions,
        "returns_to_go": rewards.flip(-1).cumsum(-1).flip(-1) + 1.0,
        "timesteps": torch.arange(K).repeat(b, 1),
        "attention_mask": mask,
    }


def mixed_batch(tokenizer: UnifiedTokenizer, tasks=DOMAIN_TASKS, b: int = 2, K: int = 4) -> dict:
    return {name: task_batch(tokenizer, name, b, K) for name in tasks}


@pytest.fixture(scope="session")
def tokenizer() -> UnifiedTokenizer:
    return make_tokenizer()


@pytest.fixture(autouse=True)
def _seed() -> None:
    torch.manual_seed(0)


class LinearStatePolicy:
    """A `generalist.policy.Controller`: a fixed, seeded linear map of the state squashed by tanh: a behaviour a model can learn
    (random actions cannot be predicted from anything, so their loss has nothing to fall to)."""

    def __init__(self, state_dim: int, action_dim: int, seed: int = 0) -> None:
        self.weights = np.random.default_rng(seed).normal(size=(action_dim, state_dim)) / np.sqrt(state_dim)

    def reset(self, env, seed: int) -> None:
        pass

    def __call__(self, observation: dict) -> np.ndarray:
        return np.tanh(self.weights @ observation["state"]).astype(np.float32)


def save_scripted_hopper(episodes: int, max_steps: int) -> None:
    """Real Hopper episodes of `LinearStatePolicy`, saved as the `scripted` dataset."""
    from generalist.data import save_episodes
    from generalist.data.policies import record_episode
    from generalist.policy import ControllerPolicy

    task = get_task("mujoco/hopper")
    env = make_env(task)
    policy = ControllerPolicy([env], [LinearStatePolicy(task.state_dim, task.action_space.dim)])
    save_episodes(task, "scripted", (record_episode(env, policy, task, seed=i, max_steps=max_steps) for i in range(episodes)),
                  {"source_policy": "tests.conftest.LinearStatePolicy", "seed": 0})
    env.close()


@pytest.fixture(scope="session")
def small_data_home(tmp_path_factory) -> Path:
    """A GENERALIST_HOME holding small real datasets of one task per domain: BabyAI bot
    demonstrations, short random-policy MuJoCo and Atari episodes and scripted-policy Hopper
    episodes (collected once per session)."""
    import os

    from generalist.data.collect import collect

    home = tmp_path_factory.mktemp("generalist_home")
    previous = os.environ.get("GENERALIST_HOME")
    os.environ["GENERALIST_HOME"] = str(home)
    try:
        collect("babyai/goto-redball", "expert", episodes=24, seed=0)
        collect("mujoco/hopper", "random", episodes=6, seed=0, max_episode_steps=40)
        collect("atari/pong", "random", episodes=2, seed=0, max_episode_steps=40)
        save_scripted_hopper(episodes=6, max_steps=40)
    finally:
        if previous is None:
            del os.environ["GENERALIST_HOME"]
        else:
            os.environ["GENERALIST_HOME"] = previous
    return home


@pytest.fixture
def data_home(tmp_path, monkeypatch) -> Path:
    """An empty GENERALIST_HOME for this test (its own tmp_path): collections start from nothing."""
    monkeypatch.setenv("GENERALIST_HOME", str(tmp_path))
    return tmp_path


@pytest.fixture
def home(small_data_home, monkeypatch) -> Path:
    """`small_data_home` as this test's GENERALIST_HOME."""
    monkeypatch.setenv("GENERALIST_HOME", str(small_data_home))
    return small_data_home
