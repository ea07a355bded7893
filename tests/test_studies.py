"""Studies: the interval maths, the study file's checks, a real run end to end, and the README
tables being exactly what the committed results render."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from generalist import studies
from generalist.errors import InvalidValueError, MissingFileError, UnknownNameError
from generalist.tasks import get_task

ROOT = Path(__file__).resolve().parents[1]


def test_t_quantile_matches_the_table_and_tends_to_the_normal() -> None:
    assert studies.t_quantile(2) == pytest.approx(4.303)
    assert studies.t_quantile(30) == pytest.approx(2.042, abs=2e-3)  # the expansion beyond the table
    assert studies.t_quantile(10 ** 6) == pytest.approx(1.96, abs=1e-3)
    with pytest.raises(ValueError):
        studies.t_quantile(0)


def test_wilson_interval_is_sound_at_the_edges() -> None:
    low, high = studies.wilson_interval(100, 100)
    assert high == 1.0 and 0.96 < low < 0.97  # 100/100 does not mean certainty
    low, high = studies.wilson_interval(0, 100)
    assert low == 0.0 and 0.03 < high < 0.04
    low, high = studies.wilson_interval(50, 100)
    assert low == pytest.approx(0.404, abs=1e-3) and high == pytest.approx(0.596, abs=1e-3)


def test_mean_interval_over_seeds() -> None:
    mean, low, high = studies.mean_interval([0.8, 0.9, 1.0], 0.0, 1.0)
    half = 4.303 * 0.1 / 3 ** 0.5
    assert mean == pytest.approx(0.9) and low == pytest.approx(0.9 - half) and high == 1.0  # clipped
    assert studies.mean_interval([0.5]) == (0.5, 0.5, 0.5)


def _write_study(tmp_path: Path, **changes) -> Path:
    raw = {"name": "tiny-study", "recipe": "quickstart",
           "overrides": ["model.preset=tiny", "training.steps=4", "training.batch_size=4", "logging.every=2",
                         "checkpoint.every=100", "evaluation.episodes=0", "mixture={babyai/goto-redball: 1.0}",
                         "datasets={default: expert}", "heldout_fraction=0.0", "logging.tracker=null"],
           "data": [{"task": "babyai/goto-redball", "quality": "expert", "episodes": 24, "seed": 0}],
           "evaluation": {"tasks": ["babyai/goto-redball"], "episodes": 3},
           "runs": {"pdit": {"overrides": ["model.variant=pdit"], "seeds": [0]},
                    "dt": {"overrides": ["model.variant=dt"], "seeds": [0, 1]}}}
    raw.update(changes)
    path = tmp_path / "tiny-study.yaml"
    path.write_text(yaml.safe_dump(raw), encoding="utf-8")
    return path


def test_study_file_errors_name_the_field(tmp_path) -> None:
    with pytest.raises(InvalidValueError, match="unknown field"):
        studies.load_study(_write_study(tmp_path, seeds=[0]))
    with pytest.raises(InvalidValueError, match="'episodes' must be int"):
        studies.load_study(_write_study(tmp_path, evaluation={"tasks": ["babyai/goto-redball"], "episodes": "all"}))
    with pytest.raises(UnknownNameError, match="no run 'gato'"):
        studies.load_study(_write_study(tmp_path)).run("gato")


def test_a_study_refuses_data_other_than_its_own(tmp_path, home) -> None:
    study = studies.load_study(_write_study(tmp_path, data=[{"task": "babyai/goto-redball", "quality": "expert",
                                                             "episodes": 99, "seed": 0}]))
    with pytest.raises(InvalidValueError, match=r"has 24 episodes \(\d+ steps\) from seed 0, but study 'tiny-study' "
                                                "expects 99 episodes from seed 0"):
        studies.ensure_data(study)


def test_a_study_command_checks_only_the_data_its_runs_train_on(tmp_path, home) -> None:
    """A dataset that does not match the study holds up the runs that train on it, not the others;
    data a run trains on must be one the study pins."""
    hopper = {"task": "mujoco/hopper", "quality": "random", "episodes": 99, "seed": 0}  # the home has 6
    study = studies.load_study(_write_study(tmp_path, data=[
        {"task": "babyai/goto-redball", "quality": "expert", "episodes": 24, "seed": 0}, hopper], runs={
        "babyai": {"overrides": [], "seeds": [0]},
        "both": {"overrides": ["mixture={babyai/goto-redball: 1.0, mujoco/hopper: 1.0}",
                               "datasets.mujoco/hopper=random"], "seeds": [0]}}))
    babyai_data = studies.training_datasets(study, study.run("babyai"))
    assert babyai_data == {("babyai/goto-redball", "expert")}
    assert list(studies.ensure_data(study, babyai_data)) == ["babyai/goto-redball"]
    with pytest.raises(InvalidValueError, match="has 6 episodes .* expects 99 episodes"):
        studies.ensure_data(study, studies.training_datasets(study, study.run("both")))
    with pytest.raises(InvalidValueError, match="its runs train on atari/pong random, which its 'data' does not name"):
        studies.ensure_data(study, {("atari/pong", "random")})


def test_a_dataset_is_sized_by_episodes_or_by_steps_never_both(tmp_path) -> None:
    both = {"task": "mujoco/hopper", "quality": "medium", "episodes": 10, "steps": 1000}
    with pytest.raises(InvalidValueError, match="exactly one of 'episodes' and 'steps', got \\['episodes', 'steps'\\]"):
        studies.load_study(_write_study(tmp_path, data=[both]))
    neither = {"task": "mujoco/hopper", "quality": "medium"}
    with pytest.raises(InvalidValueError, match="got neither"):
        studies.load_study(_write_study(tmp_path, data=[neither]))
    by_steps = studies.load_study(_write_study(tmp_path, data=[{"task": "mujoco/hopper", "quality": "medium",
                                                                "steps": 1000, "seed": 3}])).data[0]
    card = {"seed": 3, "episodes": 7, "sizes": {"unit": "steps", "requested": 1000}}
    assert by_steps.matches(card) and by_steps.size() == "1000 steps"
    assert not by_steps.matches({**card, "seed": 0})
    assert not by_steps.matches({**card, "sizes": {"unit": "steps", "requested": 2000}})
    assert not by_steps.matches({**card, "sizes": {"unit": "episodes", "requested": 1000}})


def test_a_medium_replay_buffer_is_named_by_where_its_sac_run_stopped_and_its_budget(tmp_path) -> None:
    """The buffer's size is the SAC run's outcome: a study names the step it stopped at and the
    budget that makes a fresh collection stop there; the budget belongs to no other quality."""
    replay = {"task": "mujoco/walker2d", "quality": "medium-replay", "steps": 180000, "seed": 0}
    with pytest.raises(InvalidValueError, match="medium-replay: give 'steps' .* and 'train_steps'"):
        studies.load_study(_write_study(tmp_path, data=[replay]))
    spec = studies.load_study(_write_study(tmp_path, data=[{**replay, "train_steps": 300000,
                                                            "eval_every": 2000}])).data[0]
    assert (spec.steps, spec.train_steps, spec.eval_every) == (180000, 300000, 2000)
    assert spec.matches({"seed": 0, "sizes": {"unit": "steps", "requested": 180000}})
    medium = {"task": "mujoco/walker2d", "quality": "medium", "steps": 1000, "train_steps": 300000}
    with pytest.raises(InvalidValueError, match=r"\['train_steps'\] only size a medium-replay buffer"):
        studies.load_study(_write_study(tmp_path, data=[medium]))


def test_an_atari_dataset_may_name_its_experts_epsilon(tmp_path) -> None:
    """A noisy expert's data is another dataset: the card must record the same epsilon, and only
    an Atari behaviour policy has one."""
    noisy = {"task": "atari/breakout", "quality": "expert", "steps": 1000, "epsilon": 0.05}
    spec = studies.load_study(_write_study(tmp_path, data=[noisy])).data[0]
    card = {"seed": 0, "sizes": {"unit": "steps", "requested": 1000}, "source": {"kind": "scripted", "epsilon": 0.05}}
    assert spec.epsilon == 0.05 and spec.matches(card)
    assert not spec.matches({**card, "source": {"kind": "scripted", "epsilon": 0.0}})
    plain = studies.load_study(_write_study(tmp_path, data=[{**noisy, "epsilon": 0}])).data[0]
    assert plain.epsilon == 0.0 and not plain.matches(card)
    with pytest.raises(InvalidValueError, match="field 'epsilon' must be a finite number in \\[0.0, 1.0\\], got 1.5"):
        studies.load_study(_write_study(tmp_path, data=[{**noisy, "epsilon": 1.5}]))
    with pytest.raises(InvalidValueError, match="mujoco/hopper medium: 'epsilon' is the noise of an Atari"):
        studies.load_study(_write_study(tmp_path, data=[{"task": "mujoco/hopper", "quality": "medium",
                                                         "steps": 1000, "epsilon": 0.05}]))


def test_handover_data_is_played_by_a_run_of_the_study_which_must_be_trained_first(tmp_path, home) -> None:
    handover = {"task": "babyai/goto-redball", "quality": "handover", "episodes": 4, "seed": 0, "model_run": "pdit"}
    with pytest.raises(InvalidValueError, match="handover data needs 'model_run'"):
        studies.load_study(_write_study(tmp_path, data=[{k: v for k, v in handover.items() if k != "model_run"}]))
    with pytest.raises(InvalidValueError, match="'model_run' names no run: 'gato'"):
        studies.load_study(_write_study(tmp_path, data=[{**handover, "model_run": "gato"}]))
    spec = studies.load_study(_write_study(tmp_path, data=[{**handover, "handover_steps": 5}])).data[0]
    assert (spec.model_run, spec.handover_steps) == ("pdit", 5)
    card = {"seed": 0, "episodes": 4, "source": {"kind": "handover", "model_steps": 5}}
    assert spec.matches(card) and not spec.matches({**card, "source": {"kind": "handover", "model_steps": 16}})
    study = studies.load_study(_write_study(tmp_path, data=[handover]))
    with pytest.raises(MissingFileError, match="played by run 'pdit', which has no model at .*train it first: "
                                               "generalist study run tiny-study --only pdit"):
        studies.ensure_data(study, {("babyai/goto-redball", "handover")}, runs_dir=tmp_path / "runs")


def test_a_summary_keeps_the_periodic_evaluations_beside_the_loss_curve(tmp_path) -> None:
    rows = [{"step": 1, "loss": 2.0}, {"step": 2, "loss": 1.0},
            {"step": 2, "eval/babyai/goto-redball": 0.5, "eval/mean_normalized_score": 40.0},
            {"step": 3, "loss": 0.5}, {"step": 4, "loss": 0.25}, {"step": 4, "eval/babyai/goto-redball": 0.75}]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert studies.loss_curve(tmp_path, 4) == [[1, 2.0], [2, 1.0], [3, 0.5], [4, 0.25]]
    assert studies.evaluation_curve(tmp_path) == [
        {"step": 2, "babyai/goto-redball": 0.5, "mean_normalized_score": 40.0},
        {"step": 4, "babyai/goto-redball": 0.75}]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows if "loss" in r))
    assert studies.evaluation_curve(tmp_path) == []


@pytest.mark.slow
def test_a_study_trains_evaluates_records_and_renders(tmp_path, home) -> None:
    study = studies.load_study(_write_study(tmp_path))
    written = studies.run_study(study, tmp_path / "runs", tmp_path / "results", only=["pdit"])
    assert [p.name for p in written] == ["pdit-seed0.json"]
    summary = json.loads(written[0].read_text())
    assert summary["seed"] == 0 and summary["recipe"]["model"]["variant"] == "pdit"
    assert summary["data"]["babyai/goto-redball"]["episodes"] == 24
    cell = summary["evaluation"]["tasks"]["babyai/goto-redball"]
    assert cell["episodes"] == 3 and 0 <= cell["successes"] <= 3 and len(cell["returns"]) == 3
    assert summary["training"]["steps"] == 4 and summary["training"]["wall_seconds"] > 0
    assert summary["evaluation"]["wall_seconds"] > 0
    assert studies.run_study(study, tmp_path / "runs", tmp_path / "results", only=["pdit"]) == []  # done: skipped

    document = "before\n<!-- study:tiny-study -->\nstale\n<!-- /study:tiny-study -->\nafter\n"
    rendered = studies.render_document(document.replace("tiny-study", str(tmp_path / "tiny-study.yaml")),
                                       tmp_path / "results")
    assert "stale" not in rendered and "| `pdit` | 1 |" in rendered and rendered.endswith("after\n")
    low, high = studies.wilson_interval(cell["successes"], 3)
    assert f"{cell['success_rate']:.3f} [{low:.2f}, {high:.2f}]" in rendered
    assert f"| {summary['training']['loss_curve'][-1][1]:.3f} |" in rendered  # the final training loss
    assert "`dt`" not in rendered  # a run without results has no row

    written = studies.run_study(study, tmp_path / "runs", tmp_path / "results", seeds=[1])  # dt's second seed alone
    assert [p.name for p in written] == ["dt-seed1.json"]
    with pytest.raises(InvalidValueError, match=r"seeds \[1\] belong to none of the runs \['pdit'\]"):
        studies.run_study(study, tmp_path / "runs", tmp_path / "results", only=["pdit"], seeds=[1])


@pytest.mark.parametrize("document", ["README.md", *sorted(p.name for p in (ROOT / "docs").glob("*.md"))])
def test_the_documents_tables_are_what_the_committed_results_render(document) -> None:
    path = ROOT / document if document == "README.md" else ROOT / "docs" / document
    text = path.read_text(encoding="utf-8")
    assert studies.render_document(text, ROOT / "results") == text, f"run `generalist study render {document}`"


def _summary(run: str, tasks: dict[str, list[float]], variant: str = "pdit", qualities: dict | None = None,
             steps_per_task: int = 1000) -> dict:
    """A study summary as run_one writes it, with the given episode returns per task (equal
    weights, `steps_per_task` steps per task)."""
    import numpy as np

    from generalist.tasks import get_task

    recipe = {"model": {"preset": "small", "variant": variant}, "datasets": {"default": "expert", "mujoco": "medium"},
              "mixture": {t: 1.0 for t in tasks}, "tokenizer": {"grid_mode": "plane"},
              "training": {"steps": steps_per_task * len(tasks)}}
    if qualities:
        recipe["datasets"].update(qualities)
    evaluation = {}
    for task, returns in tasks.items():
        scores = get_task(task).normalized_score(np.asarray(returns))
        evaluation[task] = {"episodes": len(returns), "mean_return": float(np.mean(returns)), "target": 1.0,
                            "normalized_score": float(np.mean(scores)),
                            "normalized_score_ci": [float(np.min(scores)), float(np.max(scores))], "returns": returns}
    data = {key: {"return_mean": mean, "shards": {"data-00000-of-00001.arrow": f"digest of {key}"}}
            for key, mean in (("babyai/goto-redball", 0.9), ("mujoco/hopper/medium", 1400.0),
                              ("mujoco/hopper/medium-replay", 300.0))}
    return {"run": run, "seed": 0, "recipe": recipe, "data": data, "training": {"wall_seconds": 60.0},
            "evaluation": {"tasks": evaluation}}


def test_a_scores_table_sets_the_multi_task_run_against_its_single_task_references(tmp_path) -> None:
    tasks = ["babyai/goto-redball", "mujoco/hopper"]
    study = studies.load_study(_write_study(tmp_path, table={"kind": "scores", "multi_task": "pdit"},
                                            evaluation={"tasks": tasks, "episodes": 2}))
    results = {
        "pdit": [_summary("pdit", {"babyai/goto-redball": [0.9, 0.0], "mujoco/hopper": [1000.0, 1200.0]})],
        "dt": [_summary("st-babyai", {"babyai/goto-redball": [0.9, 0.9]}, variant="dt")],
        "st-pdit-hopper": [_summary("st-pdit-hopper", {"mujoco/hopper": [1600.0, 1600.0]})],
        "st-pdit-hopper-mr": [_summary("x", {"mujoco/hopper": [500.0, 700.0]}, qualities={"mujoco/hopper": "medium-replay"})],
    }
    other_tokens = _summary("st-pdit-hopper-e4", {"mujoco/hopper": [3000.0, 3000.0]})
    other_tokens["recipe"]["tokenizer"]["entries_per_patch"] = 4  # another network: not the reference
    longer = _summary("st-pdit-hopper-3x", {"mujoco/hopper": [3100.0, 3100.0]}, steps_per_task=3000)  # other steps: neither
    other_data = _summary("st-pdit-hopper-again", {"mujoco/hopper": [3200.0, 3200.0]})
    other_data["data"]["mujoco/hopper/medium"]["shards"] = {"data-00000-of-00001.arrow": "a collection on other hardware"}
    results = {"st-pdit-hopper-e4": [other_tokens], "st-pdit-hopper-3x": [longer],
               "st-pdit-hopper-again": [other_data], **results}
    table = studies.render_table(study, results)
    hopper = get_task("mujoco/hopper")
    multi, single = hopper.normalized_score(1100.0), hopper.normalized_score(1600.0)
    row = next(line for line in table.splitlines() if line.startswith("| hopper | medium |"))
    expert = 100 * (1100.0 - hopper.references.random) / (1400.0 - hopper.references.random)
    assert f"| {multi:.1f} [" in row and f"| {single:.1f} [" in row
    # expert-normalised by the data's mean return; the ratio's interval from the multi-task run's two
    # episodes (the reference's are equal): their bootstrap means run from the lower one to the higher
    low, high = hopper.normalized_score(1000.0) / single, hopper.normalized_score(1200.0) / single
    assert row.endswith(f"| {expert:.1f} | {multi / single:.2f} [{low:.2f}, {high:.2f}] |")
    assert "| goto-redball | expert | 0.9 |" in table  # the behaviour return: the data's mean
    # the domain row: expert-normalised by the data's mean return (BabyAI: (0.45 - random) / (0.9 - random))
    random = get_task("babyai/goto-redball").references.random
    assert f"{100 * (0.45 - random) / (0.9 - random):.1f} [" in table
    assert "| JAT (published) |  |  | 99 |  |  | 85 |" in table
    # the paper's comparison: one row per MuJoCo dataset, the medium-replay run on its own row
    assert "| hopper | medium-replay | " + f"{hopper.normalized_score(600.0):.1f} [" in table
    for other in (3000.0, 3100.0, 3200.0):  # no run of another network, budget or data is a reference
        assert f"| {hopper.normalized_score(other):.1f} [" not in table
    # without a multi-task run: one row of normalised scores per run
    per_run = studies.load_study(_write_study(tmp_path, table={"kind": "scores"}, evaluation={"tasks": tasks, "episodes": 2}))
    table = studies.render_table(per_run, results)
    assert f"| `st-pdit-hopper` | 1 |  | {single:.1f} [" in table and "| `pdit` | 1 | " in table
    with pytest.raises(InvalidValueError, match="'multi_task' names no run"):
        studies.load_study(_write_study(tmp_path, table={"kind": "scores", "multi_task": "nope"}))


def test_each_multi_task_run_is_set_against_the_single_task_runs_of_its_own_network(tmp_path) -> None:
    """Two multi-task runs differing in the MuJoCo tokenization: each takes the Hopper reference
    tokenized as it is, and both share the BabyAI reference, whose tokens that setting leaves alone."""
    tasks = ["babyai/goto-redball", "mujoco/hopper"]
    study = studies.load_study(_write_study(tmp_path, table={"kind": "scores", "multi_task": ["pdit", "dt"]},
                                            evaluation={"tasks": tasks, "episodes": 2}))
    assert study.multi_tasks == ("pdit", "dt")

    def entries(summary: dict, e: int) -> dict:
        summary["recipe"]["tokenizer"]["entries_per_patch"] = e
        return summary

    both = {"babyai/goto-redball": [0.9, 0.0], "mujoco/hopper": [1000.0, 1200.0]}
    results = {
        "pdit": [_summary("pdit", both)],
        "dt": [entries(_summary("dt", both), 17)],  # the second multi-task run ("dt" is only its name here)
        "st-babyai": [entries(_summary("st-babyai", {"babyai/goto-redball": [0.6, 0.6]}), 17)],
        "st-hopper": [_summary("st-hopper", {"mujoco/hopper": [1600.0, 1600.0]})],
        "st-hopper-e17": [entries(_summary("st-hopper-e17", {"mujoco/hopper": [2000.0, 2000.0]}), 17)],
    }
    table = studies.render_table(study, results)
    first, second = table.split("**`dt`** against")
    assert first.startswith("**`pdit`** against the single-task runs of its network:")
    hopper, babyai = get_task("mujoco/hopper"), get_task("babyai/goto-redball")
    for part, reference in ((first, 1600.0), (second, 2000.0)):
        row = next(line for line in part.splitlines() if line.startswith("| hopper | medium |"))
        assert f"| {hopper.normalized_score(reference):.1f} [" in row
        other = 3600.0 - reference
        assert f"| {hopper.normalized_score(other):.1f} [" not in row
        row = next(line for line in part.splitlines() if line.startswith("| goto-redball |"))
        assert f"| {babyai.normalized_score(0.6):.1f} [" in row
    assert table.count("Training wall time per run:") == 1
    with pytest.raises(InvalidValueError, match="'multi_task' names no run: 'nope'"):
        studies.load_study(_write_study(tmp_path, table={"kind": "scores", "multi_task": ["pdit", "nope"]}))
