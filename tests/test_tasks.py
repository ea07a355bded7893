"""Task cards, the TaskSpec registry, action validation, normalised scores and mixtures."""
from __future__ import annotations

import json
import math
import re
import shutil

import numpy as np
import pytest
import torch
import yaml

import generalist.tasks as tasks_module
from generalist._specs import spec_dir
from generalist.tasks import ActionSpec, TaskSpec, get_task, list_tasks, load_mixture

EXPECTED = {
    "atari": ["atari/breakout", "atari/mspacman", "atari/pong", "atari/spaceinvaders"],
    "mujoco": ["mujoco/halfcheetah", "mujoco/hopper", "mujoco/walker2d"],
    "babyai": [
        "babyai/goto-local", "babyai/goto-obj", "babyai/goto-redball",
        "babyai/goto-seq", "babyai/pickup-loc", "babyai/putnext-local",
    ],
}


def test_every_card_loads_and_validates():
    assert list_tasks() == sorted(sum(EXPECTED.values(), []))
    for domain, names in EXPECTED.items():
        assert list_tasks(domain) == names
    for name in list_tasks():
        task = get_task(name)
        assert task.name == name and task.return_scale > 0 and task.max_timestep > 0
        assert task.evaluation.seeds == [task.evaluation.seed_base + i for i in range(task.evaluation.episodes)]


def test_action_spaces_and_references_of_the_cards():
    n = {"atari/pong": 6, "atari/breakout": 4, "atari/mspacman": 9, "atari/spaceinvaders": 6}
    for name, count in n.items():
        assert get_task(name).action_space == ActionSpec("discrete", n=count)
    for name in EXPECTED["babyai"]:
        assert get_task(name).action_space.n == 7
        references = get_task(name).references  # random: measured through the harness (JAT)
        assert references.expert == 1.0 and 0.0 < references.random < 0.2 and "harness" in references.source
    hopper = get_task("mujoco/hopper")
    assert hopper.action_space == ActionSpec("continuous", dim=3, low=(-1.0,) * 3, high=(1.0,) * 3)
    assert hopper.state_dim == 11 and len(hopper.observation["entries"]) == 11
    assert (hopper.references.random, hopper.references.expert) == (-20.272305, 3234.3)  # D4RL v2
    assert hopper.references.measured_random == 13.3  # v5, measured here
    breakout, pong = get_task("atari/breakout").references, get_task("atari/pong").references
    assert (breakout.random, breakout.human, pong.random, pong.human) == (1.7, 30.5, -20.7, 14.6)
    assert "dqn_zoo" in pong.source


def test_round_trip_through_json():
    for name in list_tasks():
        task = get_task(name)
        assert TaskSpec.from_dict(json.loads(json.dumps(task.to_dict()))) == task
        assert hash(task) == hash(name)


def test_unknown_task_lists_the_known_ones():
    with pytest.raises(KeyError, match="unknown task 'mujoco/ant'.*mujoco/hopper"):
        get_task("mujoco/ant")
    assert get_task(get_task("atari/pong")) is get_task("atari/pong")


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda c: c.pop("return_scale"), "return_scale"),
        (lambda c: c["action_space"].pop("n"), "action_space.n"),
        (lambda c: c["evaluation"].pop("target_returns"), "evaluation.target_returns"),
        (lambda c: c["references"].pop("human"), "references.human"),
        (lambda c: c.update(modality="state"), "modality"),
        (lambda c: c.update(retrun_scale=3), "retrun_scale"),
        (lambda c: c["observation"].update(frame_shape=[64, 64]), "observation.frame_shape"),
    ],
)
def test_bad_card_names_the_field(edit, field):
    card = get_task("atari/pong").to_dict()
    edit(card)
    with pytest.raises(ValueError, match=r"pong\.yaml.*" + re.escape(field)):
        TaskSpec.from_dict(card, source="pong.yaml")


def test_registry_rejects_a_card_with_a_missing_field(tmp_path, monkeypatch):
    root = tmp_path / "tasks"
    shutil.copytree(spec_dir("tasks"), root)
    card = root / "mujoco" / "hopper.yaml"
    data = yaml.safe_load(card.read_text())
    del data["max_timestep"]
    card.write_text(yaml.safe_dump(data))
    monkeypatch.setattr(tasks_module, "spec_dir", lambda name: root)
    tasks_module._registry.cache_clear()
    try:
        with pytest.raises(ValueError, match=r"hopper\.yaml: field 'max_timestep' is missing"):
            list_tasks()
    finally:
        tasks_module._registry.cache_clear()


def test_normalized_score_on_hand_numbers():
    hopper, pong, babyai = get_task("mujoco/hopper"), get_task("atari/pong"), get_task("babyai/goto-local")
    assert hopper.normalized_score(3234.3) == pytest.approx(100.0)
    assert hopper.normalized_score((3234.3 - 20.272305) / 2) == pytest.approx(50.0)
    assert pong.normalized_score(14.6) == pytest.approx(100.0)  # human, not expert, for Atari
    assert pong.normalized_score(-20.7) == pytest.approx(0.0)
    assert pong.normalized_score(-3.05) == pytest.approx(50.0)
    random = babyai.references.random  # GoToLocal's measured random return, 0.1376
    np.testing.assert_allclose(babyai.normalized_score(np.array([random, (1 + random) / 2, 1.0])), [0.0, 50.0, 100.0])
    assert babyai.normalized_score(0.0) < 0  # a policy that never succeeds is below random


def test_discrete_action_validation():
    spec = get_task("atari/pong").action_space
    spec.validate(np.array([0, 5, 3]), "atari/pong")
    spec.validate(torch.tensor([[1, 2]]), "atari/pong")
    with pytest.raises(ValueError, match=r"atari/pong: field 'actions'.*\[0, 6\).*\[0, 6\]"):
        spec.validate(np.array([0, 6]), "atari/pong")
    with pytest.raises(ValueError, match=r"atari/pong: field 'actions'.*integers.*float"):
        spec.validate(np.array([0.0, 1.0]), "atari/pong")


def test_continuous_action_validation_never_clips():
    spec = get_task("mujoco/hopper").action_space
    spec.validate(np.zeros((4, 3), np.float32), "mujoco/hopper")
    too_big = np.array([[0.0, 1.5, 0.0]], np.float32)
    with pytest.raises(ValueError, match=r"mujoco/hopper: field 'actions'.*\[-1.0, -1.0, -1.0\].*index \(0, 1\)"):
        spec.validate(too_big, "mujoco/hopper")
    assert too_big[0, 1] == 1.5
    with pytest.raises(ValueError, match=r"field 'actions'.*finite"):
        spec.validate(np.array([0.0, math.nan, 0.0]), "mujoco/hopper")
    with pytest.raises(ValueError, match=r"field 'actions'.*\[\.\.\., 3\]"):
        spec.validate(np.zeros((2, 4)), "mujoco/hopper")


def test_mixtures():
    paper = load_mixture("babyai-paper")
    assert paper == {t: 0.25 for t in ["babyai/goto-redball", "babyai/goto-local", "babyai/pickup-loc", "babyai/putnext-local"]}
    assert list(load_mixture("one-per-domain")) == ["babyai/goto-redball", "mujoco/hopper", "atari/pong"]
    everything = load_mixture("all")
    assert sorted(everything) == list_tasks() and sum(everything.values()) == pytest.approx(1.0)
    with pytest.raises(KeyError, match="unknown mixture 'nope'.*babyai-paper"):
        load_mixture("nope")


@pytest.mark.parametrize(
    "tasks, message",
    [({"mujoco/ant": 1.0}, "'tasks.mujoco/ant' is not a known task"), ({"atari/pong": -1.0}, "positive finite weight")],
)
def test_bad_mixture_file(tmp_path, tasks, message):
    path = tmp_path / "mix.yaml"
    path.write_text(yaml.safe_dump({"name": "mix", "tasks": tasks}))
    with pytest.raises(ValueError, match=message):
        load_mixture(path)
