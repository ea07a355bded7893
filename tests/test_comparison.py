"""`generalist compare`: the ratio of a model's score to its reference's, with a hierarchical
bootstrap interval, on real harness output (random policies in real MuJoCo episodes), and its
refusals of evaluations that are not comparable."""
from __future__ import annotations

import json

import numpy as np
import pytest

from generalist import evaluation
from generalist.cli import main as cli_main
from generalist.errors import InvalidValueError, MissingFileError
from generalist.evaluation import Settings, run_evaluation
from generalist.evaluation.comparison import compare, markdown_table
from generalist.evaluation.statistics import ratio_interval, recipe_means
from generalist.factory import build_model

from conftest import make_tokenizer


def test_ratio_interval_is_exact_for_constant_scores_and_scales() -> None:
    ratio, low, high = ratio_interval([np.full(20, 45.0)], [np.full(10, 50.0), np.full(30, 50.0)])
    assert (ratio, low, high) == pytest.approx((0.9, 0.9, 0.9))
    rng = np.random.default_rng(1)
    model, reference = [rng.normal(40, 10, 100)], [rng.normal(50, 10, 100) for _ in range(3)]
    base = ratio_interval(model, reference)
    doubled = ratio_interval([2 * model[0]], reference)
    assert doubled == pytest.approx(tuple(2 * v for v in base))
    assert base[1] < base[0] < base[2]


def test_the_reference_interval_holds_the_seeds_spread() -> None:
    """Two seeds 20 points apart: resampling the seeds widens the interval far beyond what the
    same episodes pooled as one run give."""
    rng = np.random.default_rng(0)
    seeds = [rng.normal(30, 5, 100), rng.normal(50, 5, 100)]
    hierarchical = np.percentile(recipe_means(seeds, np.random.default_rng(0)), [2.5, 97.5])
    pooled = np.percentile(recipe_means([np.concatenate(seeds)], np.random.default_rng(0)), [2.5, 97.5])
    assert hierarchical[1] - hierarchical[0] > 4 * (pooled[1] - pooled[0])
    assert np.mean(recipe_means(seeds, np.random.default_rng(0))) == pytest.approx(40, abs=1)


@pytest.fixture(scope="module")
def evaluations(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """Random-policy evaluations cut at 10 steps: of Hopper (scores just above the random
    reference, which is measured on whole episodes), one with another cut, one of Hopper and
    GoToRedBall, and one of GoToRedBall alone (a random BabyAI policy scores at its reference)."""
    root = tmp_path_factory.mktemp("evaluations")
    dirs = {}
    hopper, both, babyai = ["mujoco/hopper"], ["mujoco/hopper", "babyai/goto-redball"], ["babyai/goto-redball"]
    for name, tasks, episodes, max_steps in (("a", hopper, 6, 10), ("b", hopper, 4, 10), ("c", hopper, 4, 20),
                                             ("both", both, 4, 10), ("babyai", babyai, 4, 10)):
        dirs[name] = str(root / name)
        run_evaluation(tasks, dirs[name], Settings(policy="random", episodes=episodes, max_steps=max_steps),
                       num_envs=2, vectorization="sync")
    return dirs


def test_compare_reads_harness_output(evaluations: dict[str, str]) -> None:
    comparison = compare([evaluations["a"]], [evaluations["b"]])
    row = comparison["tasks"]["mujoco/hopper"]
    assert row["target"] is None  # a random policy is conditioned on no return
    assert row["model"]["episodes"] == [6] and row["reference"]["episodes"] == [4]
    assert row["reference"]["ci"][0] > 0  # 10 steps of a random Hopper score above a random whole episode
    assert row["ratio"] == pytest.approx(row["model"]["mean"] / row["reference"]["mean"])
    assert row["ratio_ci"][0] <= row["ratio"] <= row["ratio_ci"][1]
    assert row["verdict"] in ("at least", "below", "undecided")
    assert f"(6 episodes) | {row['reference']['mean']:.1f} [" in markdown_table(comparison)


def test_each_task_takes_the_references_that_hold_it(evaluations: dict[str, str]) -> None:
    """Single-task references, one source per task, passed at once: each task is compared with its
    own; a reference at the random policy's level gets no ratio."""
    rows = compare([evaluations["both"]], [evaluations["b"], evaluations["babyai"]])["tasks"]
    assert set(rows) == {"mujoco/hopper", "babyai/goto-redball"}
    assert rows["mujoco/hopper"]["reference_sources"] == [evaluations["b"]]
    two = compare([evaluations["a"]], [evaluations["b"], evaluations["both"]])["tasks"]["mujoco/hopper"]["reference"]
    assert two["runs"] == len(two["run_means"]) == 2 and two["mean"] == pytest.approx(np.mean(two["run_means"]))
    assert rows["babyai/goto-redball"]["reference_sources"] == [evaluations["babyai"]]
    assert rows["babyai/goto-redball"]["ratio"] is None
    assert rows["babyai/goto-redball"]["verdict"] == "reference at random level"
    with pytest.raises(MissingFileError, match=r"babyai/goto-redball: no reference source holds it"):
        compare([evaluations["both"]], [evaluations["b"]], tasks=["babyai/goto-redball"])


def test_compare_refuses_other_episode_settings_and_missing_tasks(evaluations: dict[str, str], tmp_path) -> None:
    with pytest.raises(InvalidValueError, match=r"mujoco/hopper: the evaluations differ in max_steps"):
        compare([evaluations["a"]], [evaluations["c"]])
    with pytest.raises(MissingFileError, match=r"mujoco/walker2d: no finished evaluation in"):
        compare([evaluations["a"]], [evaluations["b"]], tasks=["mujoco/walker2d"])
    with pytest.raises(MissingFileError, match="expected a directory written by `generalist evaluate --out`"):
        compare([str(tmp_path)], [evaluations["b"]])


def test_the_cli_prints_the_table_and_writes_json(evaluations: dict[str, str], tmp_path, capsys) -> None:
    out = tmp_path / "comparison.json"
    assert cli_main(["compare", "--model", evaluations["a"], "--reference", evaluations["b"], "--out", str(out)]) == 0
    assert "| mujoco/hopper |  | " in capsys.readouterr().out
    assert json.loads(out.read_text())["tasks"]["mujoco/hopper"]["model"]["episodes"] == [6]
    with pytest.raises(SystemExit):
        cli_main(["compare", "--model", evaluations["a"], "--reference", evaluations["b"], "--threshold", "0"])


def test_evaluations_of_one_checkpoint_pool_into_one_run(tmp_path) -> None:
    """A tiny model's Hopper episodes 0-2 and 3-5 (`--seed-offset 3`), two directories, are the
    same run as its six-episode evaluation: same scores, same interval, one run of six episodes;
    passing the same episodes twice is refused, not counted as a second seed."""
    checkpoint = tmp_path / "tiny"
    build_model(["mujoco/hopper"], preset="tiny", tokenizer=make_tokenizer(["mujoco/hopper"])).save_pretrained(checkpoint)
    def evaluate(name: str, episodes: int, offset: int) -> str:
        out = str(tmp_path / name)
        assert evaluation.main(["--model", str(checkpoint), "--task", "mujoco/hopper", "--episodes", str(episodes),
                                "--seed-offset", str(offset), "--max-steps", "10", "--num-envs", "2",
                                "--vectorization", "sync", "--out", out]) == 0
        return out
    first, later, whole = evaluate("first", 3, 0), evaluate("later", 3, 3), evaluate("whole", 6, 0)
    reference = evaluate("reference", 4, 10)
    pooled = compare([later, first], [reference])["tasks"]["mujoco/hopper"]
    alone = compare([whole], [reference])["tasks"]["mujoco/hopper"]
    assert pooled["model"]["runs"] == 1 and pooled["model"]["episodes"] == [6]
    assert pooled["model"]["run_means"] == [pytest.approx(pooled["model"]["mean"])]
    assert pooled["model"] == alone["model"] and pooled["ratio"] is not None and pooled["ratio_ci"] == alone["ratio_ci"]
    with pytest.raises(InvalidValueError, match=r"mujoco/hopper: .* evaluated one checkpoint .* overlapping card seeds \(0-2 and 0-5\)"):
        compare([first, whole], [reference])


def test_a_paired_ratio_cancels_the_spread_the_seed_sets_for_both() -> None:
    """Five seeds whose level runs from 20 to 60 for both recipes, the candidate 10% above the
    reference on each: drawn independently the seeds' spread swamps the gap; drawn once for both
    the interval lies above 1. Constant scores still give the exact ratio, and unequal run counts
    cannot be paired."""
    rng = np.random.default_rng(0)
    levels = [20.0, 30.0, 40.0, 50.0, 60.0]
    reference = [rng.normal(level, 2, 100) for level in levels]
    candidate = [rng.normal(1.1 * level, 2, 100) for level in levels]
    ratio, low, high = ratio_interval(candidate, reference)
    paired_ratio, paired_low, paired_high = ratio_interval(candidate, reference, paired=True)
    assert paired_ratio == pytest.approx(ratio) == pytest.approx(1.1, abs=0.02)
    assert low < 1 < high
    assert 1 < paired_low < paired_ratio < paired_high and paired_high - paired_low < (high - low) / 4
    assert ratio_interval([np.full(5, 45.0)] * 2, [np.full(7, 50.0)] * 2, paired=True) == pytest.approx((0.9, 0.9, 0.9))
    with pytest.raises(ValueError, match="one candidate run per reference run, got 2 and 3"):
        ratio_interval(candidate[:2], reference[:3], paired=True)


def _study_result(path, seed: int | None, returns: list[float]) -> str:
    """A study result file of a Hopper run: the fields `generalist compare` reads."""
    result = {"run": path.stem, "recipe": {"datasets": {"default": "expert", "mujoco": "medium"}},
              "data": {"mujoco/hopper/medium": {"return_mean": 1400.0}},
              "evaluation": {"tasks": {"mujoco/hopper": {"target": 3600.0, "returns": returns}}}}
    if seed is not None:
        result["seed"] = seed
    path.write_text(json.dumps(result))
    return str(path)


def test_compare_pairs_study_results_by_training_seed(tmp_path, evaluations: dict[str, str]) -> None:
    """Passed in any order, the runs pair by their recorded seed: the model is 100 points of return
    above the reference on each seed while the seeds sit 1,000 apart, so only the paired interval
    decides; a seed on one side only, two runs of one seed, or a source without a seed are refused."""
    levels = {0: 500.0, 1: 1500.0, 2: 1000.0, 3: 2000.0}
    model = [_study_result(tmp_path / f"pdit-seed{s}.json", s, [v + 100, v + 120, v + 80]) for s, v in levels.items()]
    reference = [_study_result(tmp_path / f"dt-seed{s}.json", s, [v, v + 10, v - 10]) for s, v in reversed(levels.items())]
    paired = compare(model, reference, threshold=1, paired=True)
    row = paired["tasks"]["mujoco/hopper"]
    assert paired["paired"] and row["paired"] == {"seeds": [0, 1, 2, 3], "model_ahead": 4}
    assert row["verdict"] == "at least" and row["ratio_ci"][0] > 1
    unpaired = compare(model, reference, threshold=1)["tasks"]["mujoco/hopper"]
    assert unpaired["verdict"] == "undecided" and "paired" not in unpaired
    assert unpaired["ratio"] == pytest.approx(row["ratio"])
    assert "paired by training seed" in markdown_table(paired) and "(model ahead on 4 of 4 seeds)" in markdown_table(paired)
    with pytest.raises(InvalidValueError, match=r"mujoco/hopper: .*the model has \[3\] that the reference lacks"):
        compare(model, reference[1:], paired=True)  # reference[0] is seed 3
    again = _study_result(tmp_path / "pdit-again-seed0.json", 0, [600.0])
    with pytest.raises(InvalidValueError, match="the model has two runs of training seed 0"):
        compare([*model, again], reference, paired=True)
    unseeded = _study_result(tmp_path / "old.json", None, [600.0])
    with pytest.raises(InvalidValueError, match="old.json records no training seed"):
        compare(model, [unseeded], paired=True)
    with pytest.raises(InvalidValueError, match="records no training seed; a paired comparison needs study results"):
        compare([evaluations["a"]], [evaluations["b"]], paired=True)
