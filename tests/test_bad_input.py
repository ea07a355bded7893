"""Bad input is refused with a clear error naming what is wrong (docs/bad_input.md, issue 13).

One test (or a few) per numbered entry of the list in docs/bad_input.md; each section is headed
by its number.
"""
from __future__ import annotations

import errno
import importlib
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from generalist import PDiTConfig, PDiTForMultiTask
from generalist.errors import ChangedRecipeError, InvalidTypeError, InvalidValueError, UnknownNameError, UserError
from generalist.recipes import load_recipe
from generalist.tasks import list_tasks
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
    ("counterfactual_fractions.mujoco/walker2d=0.5", UnknownNameError,
     r"'counterfactual_fractions.mujoco/walker2d' names a task that is not"),
    ("counterfactual_fractions.babyai/goto-redball=1.5", InvalidValueError,
     r"recipe key 'counterfactual_fractions'.*a finite number in \[0.0, 1.0\]"),
    ("datasets.atari/breakuot=expert", UnknownNameError, r"'datasets.atari/breakuot' names a task that is not"),
    ("tokenizer.patchsize=6", UnknownNameError, r"'tokenizer.patchsize' is unknown; did you mean 'patch_size'"),
    ("tokenizer.patch_size=7", InvalidValueError, r"'tokenizer.patch_size' must be one of \[6, 12, 42\], got 7"),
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


# 3. A missing local checkpoint is not a hub look-up ------------------------------------------------


def test_missing_local_model_is_a_file_not_found_error_without_network(tmp_path, monkeypatch):
    from generalist import factory

    def no_network(*args, **kwargs):
        raise AssertionError("from_pretrained must not be reached for a missing local path")

    monkeypatch.setattr(PDiTForMultiTask, "from_pretrained", no_network)
    for missing in (tmp_path / "nope", "runs/nope", "nope"):
        with pytest.raises(FileNotFoundError, match=r"no checkpoint directory .*nope.*hf://owner/name"):
            factory.load_model(missing)
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="has no config.json"):
        factory.load_model(tmp_path / "empty")
    assert factory.model_location("hf://someone/pdit") == "someone/pdit"


# 6 and 8. Counts at argument parsing, every task name first ----------------------------------------


@pytest.mark.parametrize("module, argv", [
    ("generalist.data.collect", ["--task", "babyai/goto-redball", "--quality", "expert", "--episodes", "0"]),
    ("generalist.data.collect", ["--task", "babyai/goto-redball", "--quality", "expert", "--episodes", "-3"]),
    ("generalist.data.collect", ["--task", "babyai/goto-redball", "--quality", "expert", "--steps", "0"]),
    ("generalist.evaluation.cli", ["--policy", "random", "--task", "babyai/goto-redball", "--episodes", "0"]),
    ("generalist.evaluation.cli", ["--policy", "random", "--task", "babyai/goto-redball", "--num-envs", "0"]),
])
def test_counts_below_one_are_refused_at_argument_parsing(module, argv, capsys):
    with pytest.raises(SystemExit) as exit_status:
        importlib.import_module(module).build_parser().parse_args(argv)
    assert exit_status.value.code == 2
    assert f"argument {argv[-2]}: must be an integer >= 1, got {argv[-1]}" in capsys.readouterr().err


def test_collect_library_call_refuses_zero_episodes_before_writing(tmp_path, monkeypatch):
    from generalist.data.collect import collect

    monkeypatch.setenv("GENERALIST_HOME", str(tmp_path))
    with pytest.raises(InvalidValueError, match="babyai/goto-redball: episodes must be an integer >= 1, got 0"):
        collect("babyai/goto-redball", "expert", episodes=0)
    assert not any(tmp_path.iterdir())


def test_evaluate_checks_every_task_name_before_the_first_episode(tmp_path, monkeypatch):
    from generalist import evaluation
    from generalist.evaluation import harness

    monkeypatch.setattr(harness, "evaluate_task", lambda *a, **k: pytest.fail("no task may run"))
    with pytest.raises(UnknownNameError, match=r"unknown task\(s\) 'babyai/typo'"):
        evaluation.run_evaluation(["babyai/goto-redball", "mujoco/hopper", "babyai/typo"], tmp_path / "out",
                                  evaluation.Settings(policy="random"))
    assert not (tmp_path / "out").exists()


# 10. One line and status 2 for a user error; a traceback for a bug or with --debug -----------------


def _cli(*argv: str, **env: str) -> subprocess.CompletedProcess:
    import os

    environment = {k: v for k, v in os.environ.items() if k != "GENERALIST_DEBUG"}
    return subprocess.run([sys.executable, "-m", "generalist.cli", *argv], capture_output=True, text=True, cwd=REPO,
                          env={**environment, **env}, timeout=120)


def test_cli_prints_a_user_error_as_one_line_with_status_2():
    result = _cli("collect", "--task", "babyai/nope", "--quality", "expert", "--episodes", "2")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "generalist collect: error: unknown task 'babyai/nope'; known tasks: " + ", ".join(list_tasks())]


@pytest.mark.parametrize("argv, line", [
    (("train", "--set", "training.stpes=3"), "generalist train: error: recipe key 'training.stpes' is unknown; did you mean 'steps'?"),
    (("evaluate", "--model", "runs/missing", "--task", "babyai/goto-redball"),
     "generalist evaluate: error: no checkpoint directory 'runs/missing'"),
])
def test_cli_user_errors_of_other_commands_are_one_line_too(argv, line):
    result = _cli(*argv)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith(line), result.stderr


def test_cli_shows_the_traceback_with_debug_or_the_environment_variable():
    for result in (_cli("--debug", "train", "--set", "training.stpes=3"),
                   _cli("train", "--set", "training.stpes=3", "--debug"),
                   _cli("train", "--set", "training.stpes=3", GENERALIST_DEBUG="1")):
        assert result.returncode == 1 and "Traceback" in result.stderr and "training.stpes" in result.stderr


def test_run_command_keeps_the_traceback_of_a_bug(capsys):
    from generalist.cli import run_command

    def buggy(argv):
        raise ZeroDivisionError("a bug")

    def user_mistake(argv):
        raise UnknownNameError("unknown task 'x'")

    assert run_command("train", user_mistake, []) == 2
    assert capsys.readouterr().err == "generalist train: error: unknown task 'x'\n"
    with pytest.raises(ZeroDivisionError):
        run_command("train", buggy, [])
    assert issubclass(UnknownNameError, (UserError, KeyError))


# 4. Non-finite rewards at the agent ----------------------------------------------------------------


@pytest.mark.parametrize("reward", [float("nan"), float("inf"), -float("inf")])
def test_agent_refuses_a_non_finite_reward_and_keeps_its_state(tokenizer, reward):
    import numpy as np

    from generalist import rollout
    from generalist.envs import make_env
    from generalist.factory import build_model

    model = build_model(["babyai/goto-redball"], preset="tiny", tokenizer=tokenizer).eval()
    env = make_env("babyai/goto-redball")
    agent = rollout.Agent(model, "babyai/goto-redball", target_return=1.0)
    observation, _ = env.reset(seed=0)
    agent.act(observation, None)
    before = agent.state
    with pytest.raises(InvalidValueError, match=r"rewards must be finite, got (nan|inf|-inf) for environment 0"):
        agent.act(observation, reward)
    assert agent.state is before and torch.isfinite(agent.state.current_return_to_go).all()
    agent.act(observation, 0.5)
    assert agent.state.current_return_to_go.item() == pytest.approx(0.5)
    state = rollout.initial_state(model, "babyai/goto-redball", 2, 1.0)
    batch = {k: ([v, v] if k == "mission" else np.stack([v, v])) for k, v in observation.items()}
    _, state = rollout.act(model, "babyai/goto-redball", batch, state)
    with pytest.raises(InvalidValueError, match="for environment 1"):
        rollout.act(model, "babyai/goto-redball", batch, state, rewards=[0.0, float("nan")])
    env.close()


# 9. A full disk while checkpointing ----------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("failure", [
    RuntimeError("[enforce fail at inline_container.cc:672] . PytorchStreamWriter failed writing file data/0: "
                 "file write failed"),
    OSError(errno.ENOSPC, "No space left on device"),
])
def test_full_disk_during_checkpointing_cleans_the_staging_folder_and_says_so(home, tmp_path, monkeypatch, failure):
    from accelerate import Accelerator

    from generalist.errors import DiskFullError

    out = tmp_path / "run"
    original = Accelerator.save_state

    def save_state_on_a_full_disk(self, output_dir=None, **kwargs):
        if "step-00000004" in str(output_dir):
            Path(output_dir).mkdir(parents=True, exist_ok=True)
            (Path(output_dir) / "model.safetensors").write_bytes(b"half a file")
            raise failure
        return original(self, output_dir, **kwargs)

    monkeypatch.setattr(Accelerator, "save_state", save_state_on_a_full_disk)
    with pytest.raises(DiskFullError, match=r"could not write checkpoint step-00000004 .*is full \([\d.]+ MiB free\)"):
        train(load_recipe("quickstart", tiny_recipe(out, 6)))
    checkpoints = out / "checkpoints"
    assert sorted(p.name for p in checkpoints.iterdir()) == ["step-00000002"]  # no staging debris, the last one kept
    monkeypatch.setattr(Accelerator, "save_state", original)
    train(load_recipe("quickstart", tiny_recipe(out, 6)))  # a rerun resumes from step 2
    assert (out / "model" / "config.json").is_file()


def test_other_write_errors_are_not_called_a_full_disk():
    from generalist.io import is_disk_full

    assert not is_disk_full(OSError(errno.EACCES, "Permission denied"))
    assert not is_disk_full(RuntimeError("shape mismatch"))
    assert is_disk_full(OSError(errno.EDQUOT, "Disk quota exceeded"))


# 11. Atomically written files get the usual permissions --------------------------------------------


def test_atomic_writes_apply_the_umask_not_tempfile_modes(tmp_path):
    import os
    import stat

    from generalist.io import atomic_directory, atomic_write_text

    previous = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.json", "{}")
        with atomic_directory(tmp_path / "folder") as staging:
            (staging / "inside.txt").write_text("x")
        os.umask(0o027)
        atomic_write_text(tmp_path / "b.json", "{}")
    finally:
        os.umask(previous)
    mode = lambda p: stat.S_IMODE(p.stat().st_mode)  # noqa: E731
    assert mode(tmp_path / "a.json") == 0o644 and mode(tmp_path / "folder") == 0o755
    assert mode(tmp_path / "b.json") == 0o640


def test_a_saved_checkpoint_is_readable_by_others_like_any_other_file(tmp_path):
    """transformers writes model.safetensors through a 0600 temporary file; the checkpoint must
    still come out with the umask's modes, like every other file generalist writes."""
    import os
    import stat

    from generalist.factory import build_model

    model = build_model(["babyai/goto-redball"], preset="tiny")
    previous = os.umask(0o022)
    try:
        model.save_pretrained(tmp_path / "model")
    finally:
        os.umask(previous)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in (tmp_path / "model").iterdir()}
    assert modes["model.safetensors"] == 0o644 and set(modes.values()) == {0o644}, modes


# 5. Data cards, shard checksums and value ranges ---------------------------------------------------


@pytest.fixture
def babyai_home(small_data_home, tmp_path, monkeypatch):
    """A private copy of the session's BabyAI dataset, free to be damaged."""
    import shutil

    source = small_data_home / "datasets" / "babyai" / "goto-redball" / "expert"
    target = tmp_path / "home" / "datasets" / "babyai" / "goto-redball" / "expert"
    shutil.copytree(source, target)
    monkeypatch.setenv("GENERALIST_HOME", str(tmp_path / "home"))
    return target


@pytest.mark.parametrize("key, value", [("task", "babyai/goto-local"), ("quality", "random"), ("episodes", 23),
                                        ("steps", 1)])
def test_an_edited_data_card_is_refused(babyai_home, key, value):
    from generalist.data import DatasetValidationError, load_episodes

    card = json.loads((babyai_home / "data_card.json").read_text())
    card[key] = value
    (babyai_home / "data_card.json").write_text(json.dumps(card))
    with pytest.raises(DatasetValidationError, match=rf"data_card.json:{key}.*the card says {value!r}"):
        load_episodes("babyai/goto-redball", "expert", validate_data=False)  # the card check is always on


def test_a_changed_shard_fails_its_checksum_and_a_truncated_one_its_size(babyai_home):
    from generalist.data import DatasetValidationError, load_episodes

    shard = next(babyai_home.glob("*.arrow"))
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    with pytest.raises(DatasetValidationError, match="does not match the SHA-256 in the data card"):
        load_episodes("babyai/goto-redball", "expert")
    shard.write_bytes(bytes(data[:-8]))
    with pytest.raises(DatasetValidationError, match="bytes, the data card says"):
        load_episodes("babyai/goto-redball", "expert", validate_data=False)


def test_a_card_without_checksums_loads_with_a_warning(babyai_home, caplog):
    from generalist.data import load_episodes

    card = json.loads((babyai_home / "data_card.json").read_text())
    del card["shards"]
    (babyai_home / "data_card.json").write_text(json.dumps(card))
    assert load_episodes("babyai/goto-redball", "expert").num_episodes == card["episodes"]
    assert "records no shard checksums" in caplog.text


@pytest.mark.parametrize("channel, value, message", [(0, 200, r"object id 200 at step 3; minigrid's object ids are < 11"),
                                                     (1, 6, r"colour id 6 at step 3"), (2, 3, r"state id 3 at step 3")])
def test_grid_ids_outside_minigrids_are_refused_at_load(tmp_path, monkeypatch, channel, value, message):
    from generalist.data import DatasetValidationError, load_episodes, save_episodes, storage
    from generalist.data.collect import PolicySpec, generate_episodes

    monkeypatch.setenv("GENERALIST_HOME", str(tmp_path))
    episodes = list(generate_episodes("babyai/goto-redball", PolicySpec("random"), 0, episodes=2, max_episode_steps=6))
    episodes[1]["image"][3, 2, 4, channel] = value
    with pytest.raises(DatasetValidationError, match=message):  # refused when saved ...
        save_episodes("babyai/goto-redball", "bad", iter(episodes), {})
    monkeypatch.setattr(storage, "validate", lambda table, spec: None)  # ... so write it unchecked
    save_episodes("babyai/goto-redball", "bad", iter(episodes), {})
    monkeypatch.undo()
    monkeypatch.setenv("GENERALIST_HOME", str(tmp_path))
    with pytest.raises(DatasetValidationError, match=rf"episode 1, field 'image': {message}"):  # ... and at load
        load_episodes("babyai/goto-redball", "bad")


def test_a_verified_shard_is_not_hashed_again_until_its_file_changes(babyai_home, monkeypatch):
    from generalist.data import load_episodes, storage

    load_episodes("babyai/goto-redball", "expert")
    hashed = []
    monkeypatch.setattr(storage, "_sha256", lambda path: hashed.append(path) or "0" * 64)
    load_episodes("babyai/goto-redball", "expert")
    assert hashed == []  # remembered in .verified.json
    shard = next(babyai_home.glob("*.arrow"))
    shard.write_bytes(shard.read_bytes())  # same bytes, a new file version: hashed again
    with pytest.raises(storage.DatasetValidationError, match="SHA-256"):
        load_episodes("babyai/goto-redball", "expert")
    assert hashed == [shard]
