"""The one policy interface (generalist.policy): a seeded random policy draws the same actions
in collection and in the evaluation harness as before the interfaces were merged."""
from __future__ import annotations

import numpy as np
import pytest

from generalist.data.policies import EpisodeRecorder, PolicySpec
from generalist.evaluation import RandomPolicy
from generalist.tasks import get_task

# The first four actions of a random policy seeded 0 and 12345, measured on the code before the
# collectors' and the harness's random policies became one class (commit 925ebeb).
PINNED = {
    "babyai/goto-redball": [[5, 4, 3, 1], [4, 1, 5, 2]],
    "mujoco/hopper": [
        [[0.2739233672618866, -0.46042656898498535, -0.9180529713630676],
         [-0.9669447541236877, 0.62654048204422, 0.8255111575126648],
         [0.21327155828475952, 0.4589931070804596, 0.08724997937679291],
         [0.8701448440551758, 0.6317071318626404, -0.9945229887962341]],
        [[-0.5453279614448547, -0.36648333072662354, 0.5947309136390686],
         [0.35250934958457947, -0.21778090298175812, -0.3343721330165863],
         [0.1966175138950348, -0.6265316009521484, 0.3455120921134949],
         [0.8836057186126709, -0.5035085678100586, 0.8977622985839844]],
    ],
}
SEEDS = [0, 12345]


def _pinned(name: str) -> np.ndarray:
    dtype = np.int64 if get_task(name).action_space.kind == "discrete" else np.float32
    return np.asarray(PINNED[name], dtype=dtype)


@pytest.mark.parametrize("name", sorted(PINNED))
def test_random_collection_draws_the_pinned_actions(name):
    episodes = EpisodeRecorder(name, PolicySpec("random"), max_steps=4).run(SEEDS)
    actions = np.stack([np.asarray(e["actions"]) for e in episodes])
    np.testing.assert_array_equal(actions, _pinned(name))
    assert actions.dtype == _pinned(name).dtype


@pytest.mark.parametrize("name", sorted(PINNED))
def test_random_harness_policy_draws_the_pinned_actions(name):
    policy = RandomPolicy(get_task(name), 2)
    policy.reset(np.ones(2, dtype=bool), [None, None], SEEDS)
    actions = np.stack([policy.act({}, None) for _ in range(4)], axis=1)
    np.testing.assert_array_equal(actions, _pinned(name))
    assert actions.dtype == _pinned(name).dtype


def test_collection_and_harness_share_one_random_policy_class():
    from generalist import evaluation, policy
    from generalist.data.policies import _make_policy

    task = get_task("babyai/goto-redball")
    recorder = EpisodeRecorder(task.name, PolicySpec("random"), max_steps=1)
    assert type(recorder.policy) is policy.RandomPolicy is evaluation.RandomPolicy
    assert isinstance(_make_policy(PolicySpec("babyai-bot"), task, recorder.env), policy.ControllerPolicy)


def test_every_policy_implements_the_one_interface():
    from generalist import policy, rollout
    from generalist.integrations.cql import ActorPolicy
    from generalist.integrations.sb3 import SB3StackPolicy

    for cls in (policy.RandomPolicy, policy.ControllerPolicy, rollout.ModelPolicy, SB3StackPolicy, ActorPolicy):
        assert all(callable(getattr(cls, name, None)) for name in ("reset", "act")), cls


class _CountingController:
    """A controller in the collectors' style (`reset(env, seed)`, `__call__(observation)`)."""

    def reset(self, env, seed):
        self.env, self.seed, self.steps = env, seed, 0

    def __call__(self, observation):
        self.steps += 1
        return self.seed + self.steps + int(observation["direction"])


def test_controllers_plug_in_through_the_adapter():
    from generalist.policy import ControllerPolicy, Policy, batch_of_one, unbatch

    envs = ["env-a", "env-b"]
    adapted = ControllerPolicy(envs, [_CountingController(), _CountingController()])
    assert isinstance(adapted, Policy)
    adapted.reset(np.ones(2, dtype=bool), [None, None], [10, 20])
    observations = {"direction": np.asarray([1, 2]), "mission": ["go", "pick"]}
    np.testing.assert_array_equal(adapted.act(observations, None), [12, 23])
    adapted.reset(np.asarray([False, True]), [None], [30])  # only the second restarts
    assert [c.env for c in adapted.controllers] == envs and adapted.controllers[1].seed == 30
    np.testing.assert_array_equal(adapted.act(observations, np.zeros(2)), [13, 33])
    one = {"direction": 3, "mission": "go to the red ball"}
    assert unbatch(batch_of_one(one), 0) == one


def test_a_controller_plays_in_the_harness_over_a_sync_vector_env():
    """The same adapter serves the harness: one controller per sub-environment of a sync vector
    env (the bot reads each sub-environment's level), reset after the harness's seeded resets."""
    from generalist.data.policies import BabyAIBotController
    from generalist.envs import make_vec_env
    from generalist.evaluation import run_episodes
    from generalist.policy import ControllerPolicy

    task = get_task("babyai/goto-redball")
    env = make_vec_env(task, 2, vectorization="sync")
    try:
        policy = ControllerPolicy(env.envs, [BabyAIBotController() for _ in env.envs])
        records, _ = run_episodes(env, policy, task, [(seed, None) for seed in range(5)])
    finally:
        env.close()
    assert [r["seed"] for r in records] == list(range(5)) and all(r["success"] for r in records)
