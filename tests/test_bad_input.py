"""Bad input is refused with a clear error naming what is wrong (docs/bad_input.md, issue 13).

One test (or a few) per entry of the list in docs/bad_input.md, in the same order.
"""
from __future__ import annotations

import importlib
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from generalist import PDiTConfig, PDiTForMultiTask
from generalist.errors import ChangedRecipeError, InvalidTypeError, InvalidValueError, UnknownNameError, UserError
from generalist.recipes import load_recipe
from generalist.training import train

REPO = Path(__file__).resolve().parents[1]


def tiny_recipe(out: Path, steps: int, **extra: object) -> list[str]:
    values = {"output_dir": str(out), "training.steps": steps, "training.batch_size": 4, "model.preset": "tiny",
              "model.context_length": 4, "logging.every": 1, "logging.tracker": None, "checkpoint.every": 2,
              "evaluation.episodes": 0, "optimizer.warmup_steps": 1, "training.cpu": True,
              "mixture": {"babyai/goto-redball": 1.0}, "datasets.default": "expert", **extra}
    return [f"{k}={json.dumps(v)}" for k, v in values.items()]


# 1. Model config fields ----------------------------------------------------------------------------


@pytest.mark.parametrize("fields, error, message", [
    ({"n_layer": 6}, UnknownNameError, r"n_layer is not a PDiT model field; did you mean 'n_layers'"),
    ({"n_layers": "six"}, InvalidTypeError, r"n_layers must be an integer, got 'six'"),
    ({"n_layers": 0}, InvalidValueError, r"n_layers must be an integer >= 1, got 0"),
    ({"dropout": 1.5}, InvalidValueError, r"dropout must be a finite number in \[0.0, 1.0\)"),
    ({"task_embedding": "yes"}, InvalidTypeError, r"task_embedding must be true or false"),
])
def test_config_refuses_unknown_ill_typed_and_out_of_range_fields(fields, error, message):
    with pytest.raises(error, match=message):
        PDiTConfig(**fields)


def test_config_keeps_pretrained_config_kwargs_and_loads_older_config_files(tmp_path):
    config = PDiTConfig(n_layers=2, return_dict=False, output_hidden_states=True)
    assert config.n_layers == 2 and config.return_dict is False and config.output_hidden_states is True
    config.save_pretrained(tmp_path)
    saved = json.loads((tmp_path / "config.json").read_text())
    # What an older transformers release wrote next to the model's fields.
    saved.update(torch_dtype="float32", transformers_version="4.46.0", use_bfloat16=False, _name_or_path="old",
                 tie_word_embeddings=True)
    (tmp_path / "config.json").write_text(json.dumps(saved))
    loaded = PDiTConfig.from_pretrained(tmp_path)
    assert loaded.n_layers == 2 and loaded.to_dict()["n_layers"] == 2


def test_recipe_model_section_goes_through_the_config_check():
    with pytest.raises(UnknownNameError, match=r"recipe key 'model.n_layer' .*did you mean 'n_layers'"):
        load_recipe("quickstart", ["model.n_layer=6"])
    with pytest.raises(UnknownNameError, match=r"recipe key 'model.presett' .*did you mean 'preset'"):
        load_recipe("quickstart", ["model.presett=tiny"])
    with pytest.raises(InvalidValueError, match=r"recipe key 'model.preset' must be one of"):
        load_recipe("quickstart", ["model.preset=huge"])
    with pytest.raises(InvalidTypeError, match=r"recipe key 'model.n_layers' must be an integer"):
        load_recipe("quickstart", ["model.n_layers=six"])


def test_rl_config_flag_goes_through_the_config_check(capsys):
    from generalist.integrations.trunk import build_trunk_model

    with pytest.raises(UnknownNameError, match=r"n_layer is not a PDiT model field"):
        build_trunk_model("atari/pong", 4, n_layer=3)
    for module in ("ppo", "cql"):
        parser = importlib.import_module(f"generalist.integrations.{module}").build_parser()
        with pytest.raises(SystemExit) as exit_status:
            parser.parse_args(["--task", "atari/pong", "--out", "x", "--config", '{"n_layer": 3}'])
        assert exit_status.value.code == 2
        assert f"generalist {module}: error: argument --config: PDiTConfig.n_layer is not a PDiT model field" \
            in capsys.readouterr().err


# 2. Resuming with a changed recipe -----------------------------------------------------------------


@pytest.fixture
def home(small_data_home, monkeypatch):
    monkeypatch.setenv("GENERALIST_HOME", str(small_data_home))
    return small_data_home


@pytest.mark.slow
def test_resume_with_a_changed_recipe_is_refused_unless_allowed_then_recorded(home, tmp_path):
    out = tmp_path / "run"
    train(load_recipe("quickstart", tiny_recipe(out, 2)))
    saved = (out / "recipe.yaml").read_text()

    changed = tiny_recipe(out, 4, **{"optimizer.lr": 0.5, "training.batch_size": 3})
    with pytest.raises(ChangedRecipeError, match=r"(?s)optimizer.lr: 0.001 -> 0.5.*training.batch_size: 4 -> 3"):
        train(load_recipe("quickstart", changed))
    assert (out / "recipe.yaml").read_text() == saved and not (out / "checkpoints" / "step-00000004").exists()

    with pytest.raises(ChangedRecipeError, match=r"another model.preset.*new output directory"):
        train(load_recipe("quickstart", tiny_recipe(out, 4, **{"model.preset": "small"})), allow_recipe_change=True)

    train(load_recipe("quickstart", changed), allow_recipe_change=True)
    assert yaml.safe_load((out / "recipe.yaml").read_text())["optimizer"]["lr"] == 0.5
    record = json.loads((out / "recipe_changes.jsonl").read_text().splitlines()[-1])
    assert record["step"] == 2 and record["changes"]["optimizer.lr"] == {"saved": 0.001, "new": 0.5}
    rows = {row["step"]: row for row in map(json.loads, (out / "metrics.jsonl").read_text().splitlines())}
    # The new lr applies, on the new schedule (warm-up 1, cosine over 4 steps: factor 0.325 at step 3).
    assert rows[3]["lr"] == pytest.approx(0.5 * (0.1 + 0.45 * (1 + math.cos(math.pi * 2 / 3))))


# 7. Recipe types and task keys ---------------------------------------------------------------------


@pytest.mark.parametrize("override, error, message", [
    ("training.steps=5.5", InvalidTypeError, r"recipe key 'training.steps' must be an integer, got 5.5"),
    ("training.cpu=maybe", InvalidTypeError, r"recipe key 'training.cpu' must be true or false, got 'maybe'"),
    ("training.steps=0", InvalidValueError, r"recipe key 'training.steps' must be an integer >= 1"),
    ("heldout_fraction=1.5", InvalidValueError, r"recipe key 'heldout_fraction' must be a finite number in"),
    ("loss_weights.mujoco/walker2d=2", UnknownNameError, r"'loss_weights.mujoco/walker2d' names a task that is not"),
    ("datasets.atari/breakuot=expert", UnknownNameError, r"'datasets.atari/breakuot' names a task that is not"),
])
def test_recipe_values_are_checked_before_anything_is_written(override, error, message, tmp_path):
    out = tmp_path / "run"
    with pytest.raises(error, match=message):
        train(load_recipe("quickstart", [f"output_dir={out}", override]))
    assert not out.exists()


def test_train_checks_a_recipe_it_is_handed_as_a_dict(tmp_path):
    recipe = load_recipe("quickstart", [f"output_dir={tmp_path / 'run'}"])
    recipe["training"]["steps"] = 5.5
    with pytest.raises(InvalidTypeError, match="training.steps"):
        train(recipe)
    assert not (tmp_path / "run").exists()
