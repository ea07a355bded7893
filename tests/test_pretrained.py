"""The released checkpoints load from a fresh clone and play at the level their cards report."""
from __future__ import annotations

import json

import pytest
from transformers import AutoModel

import generalist  # noqa: F401  (registers the Auto classes)
from generalist._specs import spec_dir
from generalist.evaluation import evaluate_task
from generalist.tasks import get_task

BABYAI = spec_dir("pretrained") / "babyai-pdit-small"


def test_the_babyai_release_loads_through_automodel_with_its_tokenizer() -> None:
    model = AutoModel.from_pretrained(BABYAI)
    assert model.config.variant == "pdit" and model.tokenizer is not None
    assert model.config.task_names == ["babyai/goto-redball", "babyai/goto-local", "babyai/pickup-loc",
                                       "babyai/putnext-local"]
    assert "| babyai/goto-redball | 100 | 0.68 |" in (BABYAI / "README.md").read_text(encoding="utf-8")


@pytest.mark.slow
def test_the_babyai_release_plays_goto_redball_as_its_card_says() -> None:
    """The card's first 20 GoToRedBall episodes (card seeds, greedy): a broken rollout, tokenizer
    or loader drops this to the random policy's level (success 0.17 on this level)."""
    model = AutoModel.from_pretrained(BABYAI).eval()
    summary = evaluate_task("babyai/goto-redball", model, episodes=20, num_envs=4)["summary"]
    assert summary["success_rate"] >= 0.6, summary


SHORTCUT = spec_dir("pretrained") / "babyai-pdit-shortcut-small"


def test_the_shortcut_babyai_release_loads_with_its_shortcut_and_plays_as_its_card_says() -> None:
    """The best `pdit` BabyAI run on PutNextLocal, with the observation shortcut (beyond the paper): its config
    keeps the switch, and its card's first 20 GoToRedBall episodes stay far above the random
    policy's success (0.17 on this level); the card itself has 0.93 over 100."""
    model = AutoModel.from_pretrained(SHORTCUT).eval()
    assert model.config.variant == "pdit" and model.config.observation_shortcut
    assert model.observation_shortcut is not None
    assert "| babyai/goto-redball | 100 | 0.753 |" in (SHORTCUT / "README.md").read_text(encoding="utf-8")
    summary = evaluate_task("babyai/goto-redball", model, episodes=20, num_envs=4)["summary"]
    assert summary["success_rate"] >= 0.6, summary


GENERALIST = spec_dir("pretrained") / "generalist-small"
GENERALIST_TASKS = ["babyai/goto-redball", "babyai/goto-local", "babyai/pickup-loc", "babyai/putnext-local",
                    "babyai/goto-obj", "babyai/goto-seq", "mujoco/hopper", "mujoco/halfcheetah", "mujoco/walker2d",
                    "atari/pong", "atari/breakout"]


GENERALIST_START = spec_dir("pretrained") / "generalist-small-33000-steps"


@pytest.mark.parametrize("release, card_episodes", [(GENERALIST, {"babyai": 100, "mujoco": 100, "atari": 10}),
                                                    (GENERALIST_START, {"babyai": 20, "mujoco": 20, "atari": 20})])
def test_the_generalist_releases_load_with_every_task_and_their_statistics(release, card_episodes) -> None:
    model = AutoModel.from_pretrained(release)
    assert model.config.task_names == GENERALIST_TASKS
    for task in ("mujoco/hopper", "mujoco/halfcheetah", "mujoco/walker2d"):  # the statistics travel with it
        mean, std = model.tokenizer.get_normalization(task)
        assert mean.shape == std.shape == (get_task(task).state_dim,) and bool((std > 0).all())
    assert (release / "model.safetensors").stat().st_size < 50 * 2 ** 20
    card = (release / "README.md").read_text(encoding="utf-8")
    assert all(f"| {task} | {card_episodes[get_task(task).domain]} |" in card for task in GENERALIST_TASKS)


def test_the_release_is_the_merge_its_record_names() -> None:
    """merge.json names the committed start by the digest of its weights, and the same network."""
    from generalist.evaluation import weights_digest

    record = json.loads((GENERALIST / "merge.json").read_text(encoding="utf-8"))
    start = record["sources"][0]
    assert start["model"] == "pretrained/generalist-small-33000-steps" and start["weight"] == 0.5
    assert start["model.safetensors sha256"] == weights_digest(GENERALIST_START)
    assert weights_digest(GENERALIST) != weights_digest(GENERALIST_START)
    assert AutoModel.from_pretrained(GENERALIST).tokenizer.to_dict() == AutoModel.from_pretrained(GENERALIST_START).tokenizer.to_dict()


@pytest.mark.slow
def test_the_generalist_release_plays_hopper_as_its_card_says() -> None:
    """The card's first 4 Hopper episodes (card seeds, first target, greedy): a broken state
    normalisation or head drops the return to the random policy's level (13.3 on this card)."""
    model = AutoModel.from_pretrained(GENERALIST).eval()
    summary = evaluate_task("mujoco/hopper", model, episodes=4, num_envs=4)["summary"]
    assert summary["mean_return"] >= 300, summary


def test_pickup_counts_replay_the_harness_episodes_and_classify_every_pickup() -> None:
    """`generalist.evaluation.pickups` plays the harness's episodes: the same successes as
    `evaluate_task` on the same seeds; every pickup the release makes is classified, and the
    mission's object is picked up in every successful PickupLoc episode."""
    from generalist.evaluation.pickups import count_pickups

    model = AutoModel.from_pretrained(BABYAI).eval()
    counts = count_pickups(model, "babyai/pickup-loc", episodes=8)
    harness = evaluate_task("babyai/pickup-loc", model, episodes=8, num_envs=1)["episodes"]
    assert counts["episodes"] == sum(counts["ends"].values()) == 8
    assert counts["successes"] == counts["ends"].get("success", 0) == sum(r["success"] for r in harness)
    assert set(counts["ends"]) <= {"success", "failure, free", "failure, holding"}
    kinds = {"mission object", "other object", "nothing to pick up"}
    assert sum(counts["first_pickups"].values()) == 8 and set(counts["first_pickups"]) <= kinds | {"no pickup"}
    assert all(held in ("free", "holding") and kind in kinds
               for held, kind in (key.split("/") for key in counts["pickups"]))
    assert counts["pickups"].get("free/mission object", 0) >= counts["successes"] > 0


def test_pickup_counts_of_the_bot_solve_every_episode_and_take_the_mission_object() -> None:
    from generalist.evaluation.pickups import count_pickups

    counts = count_pickups("bot", "babyai/putnext-local", episodes=4)
    assert counts["ends"] == {"success": 4} and counts["pickups"].get("free/mission object", 0) >= 4


@pytest.mark.parametrize("task", ["babyai/goto-local", "mujoco/hopper"])
def test_pickup_counts_refuse_a_task_without_pickups(task) -> None:
    from generalist.evaluation.pickups import count_pickups

    with pytest.raises(ValueError, match=task):
        count_pickups(AutoModel.from_pretrained(BABYAI).eval(), task, episodes=1)
