"""The rollout engine: the perceiver cache gives the actions a full recomputation gives, over whole
episodes of the real environments, and the return-to-go / timestep / reset bookkeeping is right."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from generalist import rollout
from generalist.configuration_pdit import VARIANT_RECORDS
from generalist.envs import make_env, make_vec_env
from generalist.factory import build_model

from conftest import DOMAIN_TASKS

K = 6  # longer than BabyAI's shortest episodes and than the tiny preset's 4: windows fill and slide
NUM_ENVS = 3


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Tiny models gain nothing from intra-op threads, and on shared cores two threads spin-wait:
    the same rollout took 8.6 s with 2 threads and 0.8 s with 1 under load here."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny(tokenizer, variant: str = "pdit", **overrides):
    return build_model(list(DOMAIN_TASKS), preset="tiny", tokenizer=tokenizer, variant=variant,
                       context_length=K, **overrides).eval()


def play(model, task: str, steps: int, use_caches: tuple[bool, ...], seed: int = 0, precision: str = "fp32"):
    """Drive NUM_ENVS real environments with the first path's actions while every path in
    `use_caches` chooses actions from the same observations; returns their actions per step and
    the number of episodes that ended."""
    env = make_vec_env(task, NUM_ENVS, vectorization="sync")
    observations, _ = env.reset(seed=seed)
    states = [rollout.initial_state(model, task, NUM_ENVS, 1.0, c, precision) for c in use_caches]
    chosen: list[list[np.ndarray]] = [[] for _ in use_caches]
    rewards, ended = None, 0
    for _ in range(steps):
        for path, state in enumerate(states):
            actions, states[path] = rollout.act(model, task, observations, state, rewards)
            chosen[path].append(actions)
        observations, rewards, terminated, truncated, _ = env.step(chosen[0][-1])
        done = terminated | truncated
        ended += int(done.sum())
        if done.any():
            states = [rollout.reset(s, done, 1.0) for s in states]
    env.close()
    return chosen, ended


# Step caps: whole episodes for BabyAI (<= 64 steps) and for Hopper (a tiny untrained model falls
# within a few dozen steps); Atari's episodes are thousands of steps, so a few hundred of them.
STEPS = {"babyai/goto-redball": 70, "mujoco/hopper": 100, "atari/pong": 200}


# Every variant whose record says `cacheable`, on BabyAI; and each cacheable way of perceiving on
# every domain: every layer's integration token (pdit), the last one (vanilla), the flat encoders
# (dt: a linear map, and the Nature CNN on frames); and pdit with the observation shortcut or with
# the mission's FiLM.
CACHEABLE = [name for name, record in VARIANT_RECORDS.items() if record.cacheable]
CASES = [("babyai/goto-redball", v, {}) for v in CACHEABLE] + [
    (t, v, {}) for t in DOMAIN_TASKS for v in ("pdit", "vanilla", "dt")
    if t != "babyai/goto-redball" and not (t == "atari/pong" and v == "vanilla")] + [
    ("babyai/goto-redball", "pdit", {"observation_shortcut": True}),
    ("babyai/goto-redball", "pdit", {"mission_film": True})]


@pytest.mark.parametrize("task,variant,overrides", CASES)
def test_cached_rollout_acts_like_full_recomputation(tokenizer, task, variant, overrides):
    model = tiny(tokenizer, variant, **overrides)
    (cached, uncached), ended = play(model, task, STEPS[task], (True, False))
    if task != "atari/pong":
        assert ended >= NUM_ENVS, "the episodes should have ended (the test is about whole episodes)"
    for a, b in zip(cached, uncached):
        if a.dtype == np.int64:
            np.testing.assert_array_equal(a, b)
        else:
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-5)


@pytest.mark.parametrize("task", DOMAIN_TASKS)
def test_cached_rollout_acts_like_full_recomputation_in_bf16(tokenizer, task):
    """bf16 autocast rounds differently from fp32, but the cache must not change a single action:
    the cached and the recomputed path run the same bf16 maths on the same observation."""
    model = tiny(tokenizer)
    (cached, uncached), _ = play(model, task, STEPS[task], (True, False), precision="bf16")
    (fp32,), _ = play(model, task, STEPS[task], (True,))
    for a, b in zip(cached, uncached):
        np.testing.assert_array_equal(a, b)
    if cached[0].dtype != np.int64:  # continuous actions show the rounding: bf16 was really applied
        assert any(not np.array_equal(a, b) for a, b in zip(cached, fp32))


@pytest.mark.parametrize("variant", ["no_decider", "gato"])
def test_window_variants_roll_out_without_the_cache(tokenizer, variant):
    model = tiny(tokenizer, variant)
    with pytest.raises(ValueError, match="cannot cache"):
        rollout.initial_state(model, "babyai/goto-redball", 1, 1.0, use_cache=True)
    (actions,), _ = play(model, "babyai/goto-redball", 2 * K, (False,))
    assert all(a.shape == (NUM_ENVS,) and ((a >= 0) & (a < 7)).all() for a in actions)


def test_continuous_actions_are_numpy_inside_the_bounds(tokenizer):
    model = tiny(tokenizer)
    (actions,), _ = play(model, "mujoco/hopper", 3, (True,))
    assert all(a.dtype == np.float32 and a.shape == (NUM_ENVS, 3) and np.abs(a).max() <= 1 for a in actions)


def test_returns_to_go_timesteps_and_reset(tokenizer):
    """Return-to-go starts at the target and loses each reward as it arrives; a reset forgets the
    history of its environment only, and the reward passed right after a reset is not subtracted
    (it belongs to the episode that ended)."""
    model = tiny(tokenizer)
    task = "mujoco/hopper"
    env = make_vec_env(task, 2, vectorization="sync")
    observations, _ = env.reset(seed=0)
    state = rollout.initial_state(model, task, 2, [10.0, 20.0])
    _, state = rollout.act(model, task, observations, state, rewards=[5.0, 5.0])  # ignored: first step
    _, state = rollout.act(model, task, observations, state, rewards=[1.0, 2.0])
    _, state = rollout.act(model, task, observations, state, rewards=[0.5, 0.5])
    env.close()
    np.testing.assert_allclose(state.returns_to_go[:, -3:].numpy(), [[10, 9, 8.5], [20, 18, 17.5]])
    assert state.timesteps[:, -3:].tolist() == [[0, 1, 2], [0, 1, 2]]
    assert state.mask.sum(1).tolist() == [3, 3]
    state = rollout.reset(state, [1], 7.0)
    _, state = rollout.act(model, task, observations, state, rewards=[1.0, 100.0])
    assert state.mask.sum(1).tolist() == [4, 1]
    np.testing.assert_allclose(state.returns_to_go[:, -1].numpy(), [7.5, 7.0])
    assert state.timesteps[:, -1].tolist() == [3, 0]


def test_sampling_follows_temperature(tokenizer):
    model = tiny(tokenizer)
    task = "babyai/goto-redball"
    env = make_vec_env(task, 1, vectorization="sync")
    observations, _ = env.reset(seed=0)
    env.close()
    many = {k: (list(v) * 64 if k == "mission" else np.repeat(v, 64, axis=0)) for k, v in observations.items()}
    state = rollout.initial_state(model, task, 64, 1.0)
    greedy, _ = rollout.act(model, task, many, state)
    assert len(set(greedy.tolist())) == 1
    sampled, _ = rollout.act(model, task, many, state, temperature=100.0, generator=torch.Generator().manual_seed(0))
    again, _ = rollout.act(model, task, many, state, temperature=100.0, generator=torch.Generator().manual_seed(0))
    assert len(set(sampled.tolist())) > 1 and (sampled == again).all()
    with pytest.raises(ValueError, match="nothing to sample"):
        env = make_vec_env("mujoco/hopper", 1, vectorization="sync")
        rollout.act(model, "mujoco/hopper", env.reset(seed=0)[0],
                    rollout.initial_state(model, "mujoco/hopper", 1, 1.0), temperature=1.0)


def test_agent_plays_one_environment(tokenizer):
    model = tiny(tokenizer)
    env = make_env("babyai/goto-redball")
    agent = rollout.Agent(model, "babyai/goto-redball")
    observation, _ = env.reset(seed=0)
    agent.reset()
    reward = None
    for _ in range(5):
        action = agent.act(observation, reward)
        assert isinstance(action, int)
        observation, reward, terminated, truncated, _ = env.step(action)
    assert agent.state.steps.item() == 5
    env.close()


def test_act_refuses_a_model_in_training_mode(tokenizer):
    model = tiny(tokenizer).train()
    state = rollout.initial_state(model, "mujoco/hopper", 1, 1.0)
    with pytest.raises(ValueError, match="eval mode"):
        rollout.act(model, "mujoco/hopper", {"state": np.zeros((1, 11), np.float32)}, state)
