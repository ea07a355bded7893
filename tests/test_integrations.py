"""The PDiT trunk inside PPO (stable-baselines3) and CQL (TorchRL), on real environments and data."""
from __future__ import annotations

import importlib.metadata

import gymnasium as gym
import numpy as np
import pytest
import torch

from generalist import rollout
from generalist.integrations.sb3 import PDiTExtractor, gym_task, save_pdit_policy
from generalist.modeling_pdit import PDiTForMultiTask
from generalist.tasks import get_task

from conftest import real_trajectory


def _pong_stacks(b: int = 2) -> torch.Tensor:
    """`b` stacks of 4 consecutive real Pong frames, as SB3 hands them to the extractor (float)."""
    frames = real_trajectory("atari/pong", 4 * b)["observations"]["frame"]
    return torch.as_tensor(frames.reshape(b, 4, 84, 84)).float()


def test_extractor_shape_and_causal_stack() -> None:
    space = gym.spaces.Box(0, 255, (4, 84, 84), np.uint8)
    extractor = PDiTExtractor(space, "atari/pong", preset="tiny", patch_size=42).eval()
    obs = _pong_stacks()
    width = extractor.model.config.head_width
    assert extractor.features_dim == width
    assert extractor(obs).shape == (2, width)
    per_step = extractor.timestep_features(obs)
    assert per_step.shape == (2, 4, width)
    torch.testing.assert_close(extractor(obs), per_step[:, -1])
    for k in (1, 3):  # change frame k: the features of frames < k must not move, frame k's must
        changed = obs.clone()
        changed[:, k] = torch.flip(changed[:, k], dims=[-1])
        after = extractor.timestep_features(changed)
        torch.testing.assert_close(after[:, :k], per_step[:, :k])
        assert not torch.allclose(after[:, k], per_step[:, k])


def test_vector_extractor_per_entry_tokens() -> None:
    task = gym_task("CartPole-v1")
    stats = {"mean": [0.0, 0.0, 0.0, 0.0], "std": [1.0, 0.5, 0.1, 0.5]}
    extractor = PDiTExtractor(gym.spaces.Box(-np.inf, np.inf, (8,), np.float32), task, normalization=stats).eval()
    token_spec = extractor.model.task_table[0].token_spec
    assert (token_spec["n_tokens"], token_spec["token_dim"]) == (4, 1)  # one token per entry
    obs = torch.randn(3, 8)
    per_step = extractor.timestep_features(obs)
    assert per_step.shape == (3, 2, extractor.features_dim)
    later = obs.clone()
    later[:, 4:] += 1.0  # the newer of the two stacked states
    torch.testing.assert_close(extractor.timestep_features(later)[:, 0], per_step[:, 0])


@pytest.mark.slow
def test_ppo_on_pong_trains_saves_and_serves_through_the_harness(tmp_path) -> None:
    from generalist.integrations.ppo import PPOSettings, train

    settings = PPOSettings(task="atari/pong", extractor="pdit", steps=256, n_envs=2, n_steps=64, batch_size=64,
                           n_epochs=1, patch_size=42)
    algorithm, record = train(settings)
    assert record["env_steps"] == 256
    model = PDiTForMultiTask.from_pretrained(save_pdit_policy(algorithm, tmp_path / "model")).eval()
    assert (model.config.layout, model.config.context_length) == ("obs", 4)

    # The harness's rollout (left-padded window, perceiver cache) against SB3 on its zero-filled
    # stacks, from the first frame of an episode on: the same distribution, the same greedy action.
    policy = algorithm.policy.eval()
    frames = real_trajectory("atari/pong", 6)["observations"]["frame"]
    state = rollout.initial_state(model, "atari/pong", 1, 0.0)
    stack = np.zeros((4, 84, 84), np.uint8)
    for frame in frames:
        stack = np.concatenate([stack[1:], frame[None]])
        served_action, state = rollout.act(model, "atari/pong", {"frame": frame[None]}, state)
        observations = model.tokenizer.tokenize("atari/pong", {"frame": torch.as_tensor(stack[None])})
        with torch.no_grad():
            sb3 = policy.get_distribution(policy.obs_to_tensor(stack[None])[0]).distribution.logits
            served = model.predict_from_perception(
                "atari/pong", model.perceive("atari/pong", observations), actions=torch.zeros(1, 4, dtype=torch.long),
                returns_to_go=torch.zeros(1, 4), timesteps=torch.zeros(1, 4, dtype=torch.long),
                attention_mask=state.mask)[:, -1]
        torch.testing.assert_close(torch.log_softmax(served, -1), sb3, atol=1e-5, rtol=1e-4)
        assert int(served_action[0]) == int(sb3.argmax())


@pytest.mark.slow
def test_cql_on_collected_hopper_data_trains_saves_and_serves(tmp_path, monkeypatch) -> None:
    pytest.importorskip("torchrl")  # the `rl` extra
    from generalist.data.collect import collect
    from generalist.integrations.cql import (
        CQLSettings,
        load_transitions,
        normalized_observations,
        save_pdit_actor,
        train,
    )

    monkeypatch.setenv("GENERALIST_HOME", str(tmp_path / "home"))
    collect("mujoco/hopper", "random", episodes=3, seed=0, max_episode_steps=25)
    data, tokenizer = load_transitions("mujoco/hopper", "random")
    done = data["next", "done"].squeeze(-1)
    assert int(done.sum()) == 3 and bool(done[-1])
    within = ~done[:-1]  # inside an episode the next observation is the following step's observation
    torch.testing.assert_close(data["next", "observation"][:-1][within], data["observation"][1:][within])

    for actor in ("mlp", "pdit"):
        agent, record = train(CQLSettings(quality="random", actor=actor, steps=3, batch_size=16), data, tokenizer,
                              log_every=1)
        assert len(record["losses"]) == 3
        assert all(np.isfinite(v) for row in record["losses"] for v in row.values())

    model = PDiTForMultiTask.from_pretrained(save_pdit_actor(agent, tmp_path / "cql")).eval()
    states = real_trajectory("mujoco/hopper", 3)["observations"]["state"]
    served, _ = rollout.act(model, "mujoco/hopper", {"state": states}, rollout.initial_state(model, "mujoco/hopper", 3, 0.0))
    agent.actor_net.eval()
    expected = agent.act(normalized_observations(tokenizer, get_task("mujoco/hopper"), states))
    np.testing.assert_allclose(served, expected.numpy(), atol=1e-5)


def test_torchrl_leaves_gymnasium_and_ale_alone() -> None:
    pytest.importorskip("torchrl")
    import ale_py
    import torchrl  # noqa: F401 - importing it must not disturb gymnasium's registry

    major, minor = (int(x) for x in importlib.metadata.version("gymnasium").split(".")[:2])
    assert (major, minor) >= (1, 2)
    gym.register_envs(ale_py)
    assert "ALE/Pong-v5" in gym.registry


def test_sac_benchmark_trains_the_real_sac_and_names_a_missing_implementation() -> None:
    import importlib.util

    from generalist.benchmarks import sac

    result = sac.run("mujoco/hopper", steps=20, warmup=40, train_freqs=[1, 4], repeats=1)
    measured = {(r["what"], r["network"]) for r in result["rows"]}
    assert all(r["value"] > 0 and len(r["runs"]) == 1 for r in result["rows"])
    assert ("SAC mujoco/hopper, 4 update(s) every 4 step(s)", "stable-baselines3") in measured
    installed = importlib.util.find_spec("sbx") is not None
    assert ("sbx" in result["missing"]) != installed
    assert ("not installed" in sac.markdown(result)) != installed
