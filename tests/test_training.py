"""The Accelerate training loop on small real data of all three domains."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from generalist import PDiTForMultiTask
from generalist.data import WindowCollator, WindowSampler, load_episodes
from generalist.recipes import dataset_quality, load_recipe
from generalist.training import train, training_time

from conftest import DOMAIN_TASKS

REPO = Path(__file__).resolve().parents[1]
QUALITY = {"babyai/goto-redball": "expert", "mujoco/hopper": "random", "atari/pong": "random"}


def recipe_overrides(out: Path, steps: int, **extra: object) -> list[str]:
    values = {"output_dir": str(out), "training.steps": steps, "training.batch_size": 12, "model.preset": "tiny",
              "model.context_length": 4, "logging.every": 1, "logging.tracker": None, "checkpoint.every": 4,
              "evaluation.episodes": 0, "optimizer.warmup_steps": 2, "training.cpu": True,
              "training.batching": "mixed", **extra}
    return [f"{k}={json.dumps(v)}" for k, v in values.items()]


def metrics(out: Path) -> dict[int, dict]:
    """Logged rows by step (a resumed run re-logs steps after its checkpoint: the last row wins)."""
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    return {row["step"]: row for row in rows if "loss" in row}


@pytest.mark.slow
def test_short_multitask_training_lowers_every_task_loss_and_acts(home, tmp_path):
    out = tmp_path / "run"
    learnable = {"datasets.mujoco/hopper": "scripted", "optimizer.lr": 3e-3}  # random actions have no signal
    final = train(load_recipe("quickstart", recipe_overrides(out, 60, **learnable)))
    rows = metrics(out)
    for task in DOMAIN_TASKS:
        first = sum(rows[s][f"loss/{task}"] for s in (1, 2, 3)) / 3
        last = sum(rows[s][f"loss/{task}"] for s in (58, 59, 60)) / 3
        assert last < first, f"{task}: loss {first:.4f} -> {last:.4f} did not fall"
    model = PDiTForMultiTask.from_pretrained(final).eval()
    tables = {t: load_episodes(t, QUALITY[t]) for t in DOMAIN_TASKS}
    batch = WindowCollator(model.tokenizer)(WindowSampler(tables, 4, 6, mixed=True, seed=5).batch(0))
    predictions = model(batch, return_loss=False).predictions
    for task, sub in batch.items():
        action = predictions[task][:, -1]
        assert action.shape[0] == sub["attention_mask"].shape[0] and torch.isfinite(action).all()
    assert len(list((out / "checkpoints").iterdir())) == 2  # keep_last


def _train_command(overrides: list[str]) -> list[str]:
    return [sys.executable, str(REPO / "scripts" / "train.py"), "--recipe", "quickstart",
            *[part for o in overrides for part in ("--set", o)]]


@pytest.mark.slow
def test_resume_after_sigkill_continues_with_the_same_losses(home, tmp_path):
    steps = 30  # long enough that the kill lands mid-run on a fast machine
    reference = tmp_path / "uninterrupted"
    train(load_recipe("quickstart", recipe_overrides(reference, steps)))

    killed = tmp_path / "killed"
    process = subprocess.Popen(_train_command(recipe_overrides(killed, steps)), env={**os.environ, "OMP_NUM_THREADS": "1"},
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while not (killed / "checkpoints" / "step-00000004").exists():
        assert process.poll() is None and time.time() < deadline, "the run ended before its first checkpoint"
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert not (killed / "model").exists(), "the run finished before it could be killed"
    before = training_time(killed)
    assert before["pieces"] == 1 and before["train_seconds"] > 0

    train(load_recipe("quickstart", recipe_overrides(killed, steps)))
    after = training_time(killed)  # the killed piece's time up to its last checkpoint, and this one's
    assert after["pieces"] == 2 and after["train_seconds"] > before["train_seconds"]
    assert training_time(reference)["pieces"] == 1
    ours, theirs = metrics(killed), metrics(reference)
    assert sorted(ours) == list(range(1, steps + 1))
    for step in range(1, steps + 1):
        for key in [k for k in theirs[step] if k.startswith("loss")]:
            assert ours[step][key] == pytest.approx(theirs[step][key], rel=1e-6, abs=1e-7), (step, key)


@pytest.mark.slow
def test_two_cpu_processes_run_as_two_ranks(home, tmp_path):
    out = tmp_path / "ddp"
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29731",
               *_train_command(recipe_overrides(out, 3))[1:]]
    subprocess.run(command, check=True, env=os.environ.copy(), timeout=600, capture_output=True)
    records = [json.loads((out / "ranks" / f"rank-{r}.json").read_text()) for r in (0, 1)]
    assert [r["world_size"] for r in records] == [2, 2]
    assert records[0]["first_batch_digest"] != records[1]["first_batch_digest"]  # different data shards
    assert records[0]["weights_digest"] == records[1]["weights_digest"]  # the same weights after the steps


def test_recipe_with_unknown_task_fails_before_training(tmp_path):
    with pytest.raises(KeyError, match="atari/nope"):
        load_recipe("quickstart", ['mixture={"atari/nope": 1.0}'])
    with pytest.raises(KeyError, match="training.stpes"):
        load_recipe("quickstart", ["training.stpes=3"])


def test_recipe_overrides_parse_numbers_and_reject_text_for_numbers():
    recipe = load_recipe("quickstart", ["optimizer.lr=1e-3", "training.steps=7"])
    assert recipe["optimizer"]["lr"] == 1e-3 and recipe["training"]["steps"] == 7
    with pytest.raises(TypeError, match="optimizer.lr"):
        load_recipe("quickstart", ["optimizer.lr=fast"])


def test_dataset_quality_is_the_tasks_own_then_its_domains_then_the_default():
    recipe = load_recipe("quickstart", ["datasets={default: expert, mujoco: medium, atari/pong: mixed}"])
    assert [dataset_quality(recipe, t) for t in ("mujoco/hopper", "atari/pong", "babyai/goto-redball")] == \
        ["medium", "mixed", "expert"]
    # a domain key is not a misspelt task: a run outside that domain keeps it without error
    single = load_recipe("generalist", ["mixture={babyai/goto-redball: 1.0}"])
    assert dataset_quality(single, "babyai/goto-redball") == "expert"
    with pytest.raises(KeyError, match="'datasets.mujco' names a task that is not in the mixture"):
        load_recipe("quickstart", ["datasets.mujco=medium"])


def test_reweight_replaces_named_tasks_weights_in_the_mixture_before_normalising():
    from generalist.errors import InvalidValueError, UnknownNameError
    from generalist.recipes import mixture_weights

    weights = mixture_weights(load_recipe("generalist", ["reweight.mujoco/walker2d=3"]))
    assert len(weights) == 11 and weights["mujoco/walker2d"] == pytest.approx(3 / 13)
    assert all(w == pytest.approx(1 / 13) for task, w in weights.items() if task != "mujoco/walker2d")
    inline = mixture_weights(load_recipe("quickstart", ["mixture={babyai/goto-redball: 2, mujoco/hopper: 2}",
                                                        "reweight.mujoco/hopper=6"]))
    assert inline == {"babyai/goto-redball": pytest.approx(0.25), "mujoco/hopper": pytest.approx(0.75)}
    with pytest.raises(UnknownNameError, match=r"'reweight.mujoco/walker2d' names a task that is not in the mixture"):
        load_recipe("quickstart", ["reweight.mujoco/walker2d=3"])
    with pytest.raises(InvalidValueError, match="reweight"):
        load_recipe("generalist", ["reweight.mujoco/walker2d=0"])


def test_recipe_with_missing_dataset_fails_before_training(tmp_path, monkeypatch):
    monkeypatch.setenv("GENERALIST_HOME", str(tmp_path / "empty"))
    with pytest.raises(FileNotFoundError, match=r"mujoco/hopper/random.*generalist collect"):
        train(load_recipe("quickstart", recipe_overrides(tmp_path / "run", 2)))
    assert not (tmp_path / "run").exists()


def test_each_recipe_setting_is_declared_once_with_its_default_check_and_help():
    from generalist import recipes

    declared = recipes._declared(recipes.RecipeSettings)
    flat = {key for key, _ in declared}
    assert set(recipes.RULES) | recipes._FREE_KEYS == flat and not set(recipes.RULES) & recipes._FREE_KEYS
    for key, field in declared:
        assert field.metadata["help"], key
        if key in recipes.RULES:  # every default passes its own check
            default = recipes._value(recipes.DEFAULTS, key)
            assert recipes.RULES[key](default) is None, (key, default)
    assert recipes.DEFAULTS["optimizer"]["betas"] is not recipes.RecipeSettings().optimizer.betas  # copies
    docs = Path(__file__).resolve().parents[1] / "docs" / "recipes.md"
    assert recipes.settings_table() in docs.read_text(encoding="utf-8"), "docs/recipes.md: rerun settings_table()"


@pytest.mark.parametrize(("capabilities", "expected"), [
    ({"amx_bf16": True, "avx512_bf16": True}, "bf16"),   # a Xeon with AMX
    ({"amx_bf16": False, "avx512_bf16": True}, "bf16"),  # AVX-512 bf16 instructions only
    ({"amx_bf16": False, "avx512_bf16": False}, "fp32"),  # AVX2 only: bf16 would be emulated
])
def test_auto_mixed_precision_is_bf16_only_where_the_cpu_multiplies_bf16_in_hardware(monkeypatch, capabilities,
                                                                                     expected):
    from generalist.precision import resolve_mixed_precision

    monkeypatch.setattr(torch.cpu, "get_capabilities", lambda: {"cpu_name": "test", **capabilities})
    assert resolve_mixed_precision("auto", "cpu") == expected
    assert resolve_mixed_precision("bf16", "cpu") == "bf16" and resolve_mixed_precision("fp32", "cpu") == "fp32"


def test_training_records_the_precision_it_ran_in(home, tmp_path):
    from generalist.precision import resolve_mixed_precision

    out = tmp_path / "run"
    train(load_recipe("quickstart", recipe_overrides(out, 2, **{"training.mixed_precision": "auto"})))
    record = json.loads((out / "ranks" / "rank-0.json").read_text())
    assert record["mixed_precision"] == resolve_mixed_precision("auto", "cpu")


def test_one_process_trains_recipes_of_either_precision_in_turn(home, tmp_path):
    """A study trains its runs in one process; Accelerate's process-wide state must not pin the
    first run's precision (on a bf16 CPU, `auto` after an fp32 run failed this way)."""
    for i, precision in enumerate(("fp32", "bf16", "fp32")):
        out = tmp_path / f"run{i}-{precision}"
        train(load_recipe("quickstart", recipe_overrides(out, 2, **{"training.mixed_precision": precision})))
        assert json.loads((out / "ranks" / "rank-0.json").read_text())["mixed_precision"] == precision


def test_a_fine_tune_starts_from_the_saved_weights_and_tokenizer(home, tmp_path):
    """With a vanishing learning rate, a run started from a model ends with that model's weights,
    while a run from scratch ends with its random initial ones; a fine-tune keeps the task set and
    the model settings of the model it starts from."""
    fp32 = {"training.mixed_precision": "fp32"}
    trained = train(load_recipe("quickstart", recipe_overrides(tmp_path / "base", 4, **fp32)))
    frozen = {**fp32, "optimizer.lr": 1e-30, "optimizer.weight_decay": 0.0}
    tuned = train(load_recipe("quickstart", recipe_overrides(tmp_path / "tuned", 2, **frozen,
                                                            **{"training.init_from": str(trained)})))
    scratch = train(load_recipe("quickstart", recipe_overrides(tmp_path / "scratch", 2, **frozen,
                                                              **{"training.seed": 1})))
    base, tuned, scratch = (PDiTForMultiTask.from_pretrained(p) for p in (trained, tuned, scratch))
    def same(a, b):
        return all(torch.allclose(tensor, b.state_dict()[name], rtol=0, atol=1e-20) for name, tensor in a.state_dict().items())

    assert same(base, tuned) and not same(base, scratch)
    assert tuned.tokenizer.to_dict() == base.tokenizer.to_dict()
    from generalist.errors import ChangedRecipeError

    with pytest.raises(ChangedRecipeError, match="has heads for .* but the mixture's tasks are"):
        train(load_recipe("quickstart", recipe_overrides(tmp_path / "one", 2, **{
            "training.init_from": str(trained), "mixture": {"babyai/goto-redball": 1.0}})))
    with pytest.raises(ChangedRecipeError, match="other model settings than the recipe's"):
        train(load_recipe("quickstart", recipe_overrides(tmp_path / "wide", 2, **{
            "training.init_from": str(trained), "model.decider_width": 64})))


ADDITIONS = {"shortcut": {"model.observation_shortcut": True},
             "gated-shortcut": {"model.observation_shortcut": True, "model.observation_shortcut_gate": True},
             "mission-film": {"model.mission_film": True}}


@pytest.mark.parametrize("addition", sorted(ADDITIONS))
def test_a_fine_tune_may_add_the_shortcut_or_film_and_starts_as_the_model_it_loads(home, tmp_path, addition):
    """`model.observation_shortcut` or `model.mission_film` on a fine-tune of a model trained
    without it: the start is the loaded model's function (same predictions), and the new weights
    still get gradients."""
    fp32 = {"training.mixed_precision": "fp32"}
    trained = train(load_recipe("quickstart", recipe_overrides(tmp_path / "base", 4, **fp32)))
    frozen = {**fp32, "optimizer.lr": 1e-30, "optimizer.weight_decay": 0.0, "training.init_from": str(trained),
              **ADDITIONS[addition]}
    tuned = train(load_recipe("quickstart", recipe_overrides(tmp_path / "tuned", 2, **frozen)))
    base, tuned = (PDiTForMultiTask.from_pretrained(p).eval() for p in (trained, tuned))
    assert base.observation_shortcut is None and base.observation_embedding.mission_film is None
    tables = {t: load_episodes(t, QUALITY[t]) for t in DOMAIN_TASKS}
    batch = WindowCollator(base.tokenizer)(WindowSampler(tables, 4, 6, mixed=True, seed=5).batch(0))
    with torch.no_grad():
        before, after = base(batch, return_loss=False).predictions, tuned(batch, return_loss=False).predictions
    for task in batch:
        torch.testing.assert_close(after[task], before[task], rtol=1e-5, atol=1e-6)
    tuned.train()
    tuned(batch).loss.backward()
    if addition == "mission-film":
        grads = [tuned.observation_embedding.mission_film.output.weight.grad]
    elif addition == "gated-shortcut":
        grads = [tuned.observation_shortcut.gate.grad]
    else:
        grads = [linear.weight.grad for linear in tuned.observation_shortcut.linear]
    assert any(g is not None and g.abs().sum() > 0 for g in grads)
