"""Counterfactual-mission data (generalist.data.counterfactual) in the real BabyAI levels with
minigrid's bot, and the sampler's counterfactual windows over it."""
from __future__ import annotations

import numpy as np
import pytest
from minigrid.utils.baby_ai_bot import BabyAIBot

from generalist.data import WindowCollator, WindowSampler, contrast, load_card, load_episodes, save_episodes
from generalist.data import collect as collectors
from generalist.data.schema import (
    COUNTERFACTUAL_ACTIONS,
    COUNTERFACTUAL_MISSION,
    NO_COUNTERFACTUAL,
    DatasetValidationError,
)
from generalist.envs import make_env
from generalist.errors import InvalidValueError
from generalist.model_inputs import IGNORE_INDEX

from conftest import make_tokenizer

TASK = "babyai/goto-local"


@pytest.fixture
def counterfactual(data_home):
    collectors.collect(TASK, "counterfactual", episodes=4, seed=1)
    return load_episodes(TASK, "counterfactual")


def _first_action_for(reset_seed: int, mission: str) -> int:
    """A fresh bot's first action on the layout reset with `reset_seed` and told `mission` (one of
    `contrast.other_instructions`): the contrast data's way of retargeting, no copies involved."""
    env = make_env(TASK)
    env.reset(seed=reset_seed)
    for instruction in contrast.other_instructions(env):
        contrast.retarget(env, instruction)
        if env.unwrapped.mission == mission:
            return int(BabyAIBot(env).replan())
        env.reset(seed=reset_seed)
    raise AssertionError(f"{mission!r} is not another mission of layout {reset_seed}")


def test_counterfactual_rows_are_the_bots_episodes_labelled_for_another_mission(counterfactual, data_home):
    """Each row is the `expert` collection's episode for its seed, action for action; its other
    mission names another object of the room; every step has a label, the first one the action a
    fresh bot told that mission takes from the reset (the copy's plan is the bot's own)."""
    collectors.collect(TASK, "expert", episodes=4, seed=1)
    expert = load_episodes(TASK, "expert")
    card = load_card(TASK, "counterfactual")["source"]
    assert card["recorded"] == 4 and card["attempts"] == 4 + sum(card["skipped"].values())
    assert card["steps"] == sum(len(counterfactual.episode(i)["actions"]) for i in range(4))
    assert 0 < card["differing_steps"] <= card["labelled_steps"] <= card["steps"]
    for i in range(4):
        row, bot = counterfactual.episode(i), expert.episode(i)
        assert row["seed"] == bot["seed"] and row["mission"] == bot["mission"]
        np.testing.assert_array_equal(row["actions"], bot["actions"])
        labels = row[COUNTERFACTUAL_ACTIONS]
        assert labels.shape == row["actions"].shape and labels.min() >= NO_COUNTERFACTUAL
        assert row[COUNTERFACTUAL_MISSION] != row["mission"]
        assert labels[0] == _first_action_for(int(row["seed"]), row[COUNTERFACTUAL_MISSION])


def test_counterfactual_collection_refuses_what_it_cannot_make(data_home):
    with pytest.raises(InvalidValueError, match="sized in episodes"):
        collectors.collect(TASK, "counterfactual", steps=100)
    with pytest.raises(InvalidValueError, match="retargets GoTo, Pickup and PutNext instructions; this level's is"):
        collectors.collect("babyai/goto-seq", "counterfactual", episodes=2)
    with pytest.raises(InvalidValueError, match="unknown quality 'counterfactual'"):
        collectors.collect("mujoco/hopper", "counterfactual", episodes=2)


def test_a_bad_counterfactual_action_fails_validation_naming_the_field(counterfactual, data_home):
    rows = [counterfactual.episode(i) for i in range(2)]
    rows[1][COUNTERFACTUAL_ACTIONS] = rows[1][COUNTERFACTUAL_ACTIONS].copy()
    rows[1][COUNTERFACTUAL_ACTIONS][0] = 7
    with pytest.raises(DatasetValidationError, match="episode 1, field 'counterfactual_actions': 7 at step 0"):
        save_episodes(TASK, "counterfactual", rows, {}, counterfactual=True)


def test_counterfactual_windows_show_the_other_mission_and_its_actions(counterfactual):
    """With fraction 1 every window is counterfactual: every real step shows the episode's other
    mission and is labelled with the bot's action for it, the action inputs stay the ones taken;
    with fraction 0 the windows are the plain ones (no labels, the same draws)."""
    tables = {TASK: counterfactual}
    swapped = WindowSampler(tables, 4, 16, counterfactual_fractions={TASK: 1.0}, seed=2).batch(0)[TASK]
    plain = WindowSampler(tables, 4, 16, seed=2).batch(0)[TASK]
    assert "labels" not in plain
    np.testing.assert_array_equal(swapped["actions"], plain["actions"])
    others = {counterfactual.episode(i)["mission"]: counterfactual.episode(i) for i in range(4)}
    valid = plain["attention_mask"]
    for row in range(16):
        episode = others[next(m for m in plain["observations"]["mission"][row] if m)]
        t = plain["timesteps"][row][valid[row]]
        assert all(m == episode[COUNTERFACTUAL_MISSION] for m, v in zip(swapped["observations"]["mission"][row], valid[row]) if v)
        expected = episode[COUNTERFACTUAL_ACTIONS][t]
        np.testing.assert_array_equal(swapped["labels"][row][valid[row]],
                                      np.where(expected == NO_COUNTERFACTUAL, IGNORE_INDEX, expected))
    batch = WindowCollator(make_tokenizer([TASK]))({TASK: swapped})[TASK]
    assert batch["labels"].dtype.is_floating_point is False and batch["labels"].shape == (16, 4)


def test_counterfactual_fraction_needs_the_counterfactual_columns(data_home):
    collectors.collect(TASK, "expert", episodes=2, seed=0)
    with pytest.raises(InvalidValueError, match="counterfactual_fraction=0.5 needs the dataset's column "
                                                "'counterfactual_mission'.*--quality counterfactual"):
        WindowSampler({TASK: load_episodes(TASK, "expert")}, 4, 8, counterfactual_fractions={TASK: 0.5})
    with pytest.raises(ValueError, match="counterfactual fraction of 'babyai/goto-obj'"):
        WindowSampler({TASK: load_episodes(TASK, "expert")}, 4, 8, counterfactual_fractions={"babyai/goto-obj": 0.5})


def test_offline_reliance_scores_the_counterfactual_actions_with_the_other_missions(data_home):
    """On counterfactual data the reliance measure adds the counterfactual accuracy: the other
    missions shown, the bot's actions for them scored, the logged actions fed. Scored against
    the logged actions instead (targets='actions') it is the other-mission accuracy exactly, and
    the agreement is the share of held-out steps where both missions' actions agree."""
    from generalist.data import heldout_split
    from generalist.evaluation.mission_reliance import main, offline_reliance
    from generalist.evaluation.offline import offline_action_metrics
    from generalist.factory import build_model

    collectors.collect(TASK, "counterfactual", episodes=20, seed=0)
    table = load_episodes(TASK, "counterfactual")
    model = build_model([TASK], preset="tiny", tokenizer=make_tokenizer([TASK]), context_length=4).eval()
    result = offline_reliance(model, TASK, quality="counterfactual")
    chosen = [int(e) for e in heldout_split(20, 0.1)[1]]
    counterfactual = result["counterfactual"]
    assert counterfactual["steps"] == result["steps"] and 0 <= counterfactual["action_accuracy"] <= 1
    labels = np.concatenate([table.episode(e)[COUNTERFACTUAL_ACTIONS] for e in chosen])
    logged = np.concatenate([table.episode(e)["actions"] for e in chosen])
    assert result["counterfactual_agreement"] == pytest.approx(float((labels == logged).mean()))
    shown = {e: table.episode(e)[COUNTERFACTUAL_MISSION] for e in chosen}
    as_logged = offline_action_metrics(model, TASK, table, chosen, shown_missions=shown, targets="actions")
    assert as_logged == offline_action_metrics(model, TASK, table, chosen, shown_missions=shown)
    collectors.collect(TASK, "expert", episodes=20, seed=0)
    assert "counterfactual" not in offline_reliance(model, TASK)  # the expert data has no such columns
    model.save_pretrained(data_home / "run" / "model")
    assert main(["--task", TASK, "--models", str(data_home / "run" / "model"), "--episodes", "2",
                 "--quality", "counterfactual"]) == 0


def test_train_takes_counterfactual_windows_from_the_recipe(counterfactual, data_home):
    """`generalist train` with `counterfactual_fractions` trains on the counterfactual windows
    (a finite loss, the fraction in the saved recipe); on data without the columns it stops with
    the command that collects them, before any step."""
    import json

    import yaml

    from generalist.recipes import load_recipe
    from generalist.training import train

    def recipe(out, quality):
        values = {"output_dir": str(out), "training.steps": 2, "training.batch_size": 4, "model.preset": "tiny",
                  "model.context_length": 4, "logging.every": 1, "logging.tracker": None, "checkpoint.every": 2,
                  "evaluation.episodes": 0, "optimizer.warmup_steps": 1, "training.cpu": True, "heldout_fraction": 0.0,
                  "mixture": {TASK: 1.0}, "datasets.default": quality, "counterfactual_fractions": {TASK: 1.0}}
        return load_recipe("babyai-putnext-probe", [f"{k}={json.dumps(v)}" for k, v in values.items()])

    out = data_home / "run"
    train(recipe(out, "counterfactual"))
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [row["step"] for row in rows if "loss" in row] == [1, 2]
    assert all(np.isfinite(row["loss"]) for row in rows if "loss" in row)
    assert yaml.safe_load((out / "recipe.yaml").read_text())["counterfactual_fractions"] == {TASK: 1.0}
    collectors.collect(TASK, "expert", episodes=4, seed=1)
    with pytest.raises(InvalidValueError, match="needs the dataset's column 'counterfactual_mission'"):
        train(recipe(data_home / "plain", "expert"))
