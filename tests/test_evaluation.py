"""The evaluation harness: real vectorized episodes end to end, per-environment missions, seeds,
statistics on hand-made numbers, resume after a crash, and the offline action metrics."""
from __future__ import annotations

import json

import datasets
import numpy as np
import pytest
import torch

from generalist import evaluation, factory
from generalist.data import EpisodeTable, WindowCollator, features, heldout_split, make_episode, save_episodes
from generalist.data.sampler import _TaskWindows
from generalist.envs import make_env, make_vec_env
from generalist.errors import InvalidValueError
from generalist.evaluation import (
    Settings,
    aggregate,
    bootstrap_ci,
    episode_loop,
    evaluate_task,
    harness,
    interquartile_mean,
    offline_action_metrics,
    run_evaluation,
    summarize,
)
from generalist.factory import build_model
from generalist.policy import RandomPolicy
from generalist.tasks import get_task

from conftest import DOMAIN_TASKS, make_tokenizer


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Tiny models gain nothing from intra-op threads, which spin-wait on shared cores."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    model = build_model(list(DOMAIN_TASKS), preset="tiny", tokenizer=make_tokenizer())
    path = tmp_path_factory.mktemp("ckpt") / "tiny-pdit"
    model.save_pretrained(path)
    return path


# ---- statistics on hand-made numbers ---------------------------------------------------------


def test_interquartile_mean_on_hand_numbers():
    assert interquartile_mean([1, 2, 3, 4, 5, 6, 7, 8]) == 4.5  # drops 1, 2 and 7, 8
    assert interquartile_mean([0, 0, 0, 100]) == 0.0  # drops one at each end
    assert interquartile_mean([3.0]) == 3.0


def test_aggregate_mean_of_task_means_and_pooled_iqm():
    result = aggregate({"a": [0, 10, 20, 30], "b": [100, 100]})
    assert result["mean"] == pytest.approx((15 + 100) / 2)
    assert result["iqm"] == pytest.approx(np.mean([10, 20, 30, 100]))  # pooled, one cut at each end
    for key in ("mean", "iqm"):
        low, high = result[f"{key}_ci"]
        assert low <= result[key] <= high
    assert aggregate({"a": [0, 10, 20, 30], "b": [100, 100]}) == result  # seeded
    assert bootstrap_ci([np.full(5, 7.0)], lambda r: r[0].mean(axis=1)) == (7.0, 7.0)


def test_summary_normalised_score_and_success_on_hand_numbers():
    hopper = get_task("mujoco/hopper")
    random, expert = hopper.references.random, hopper.references.expert
    records = [{"seed": s, "target": 3600.0, "return": r, "length": 10, "success": None}
               for s, r in enumerate([random, expert])]
    records.append({"seed": 0, "target": 1800.0, "return": random, "length": 4, "success": None})
    summary = summarize(hopper, records)
    assert summary["target"] == 3600.0 and summary["episodes"] == 2  # the card's first target is the headline
    assert summary["normalized_score"] == pytest.approx(50.0)
    assert summary["mean_return"] == pytest.approx((random + expert) / 2)
    assert summary["success_rate"] is None
    assert summary["targets"]["1800.0"]["normalized_score"] == pytest.approx(0.0)
    babyai = get_task("babyai/goto-redball")
    runs = [{"seed": i, "target": 1.0, "return": r, "length": 5, "success": evaluation.success(babyai, r)}
            for i, r in enumerate([0.0, 0.5, 0.9, 0.0])]
    summary = summarize(babyai, runs)
    random = babyai.references.random  # measured random return: 0 returns score below 0
    assert summary["success_rate"] == 0.5
    assert summary["normalized_score"] == pytest.approx(100 * (0.35 - random) / (1 - random))


def test_heldout_split_is_seeded_disjoint_and_complete():
    train, heldout = heldout_split(50, 0.1)
    assert len(heldout) == 5 and not set(train) & set(heldout) and len(train) + len(heldout) == 50
    again = heldout_split(50, 0.1)
    assert (again[1] == heldout).all()


# ---- real episodes ------------------------------------------------------------------------


def test_vectorized_evaluation_one_task_per_domain_end_to_end(checkpoint, tmp_path):
    out = tmp_path / "eval"
    argv = ["--model", str(checkpoint), "--task", *DOMAIN_TASKS, "--episodes", "3", "--num-envs", "2",
            "--max-steps", "25", "--vectorization", "sync", "--out", str(out), "--write-model-card"]
    assert evaluation.main(argv) == 0
    for task in DOMAIN_TASKS:
        spec = get_task(task)
        record = json.loads((out / "tasks" / f"{task}.json").read_text())
        assert record["status"] == "done"
        targets = spec.evaluation.target_returns
        assert [(e["seed"], e["target"]) for e in record["episodes"]] == [
            (spec.evaluation.seed_base + i, t) for t in targets for i in range(3)]
        assert all(1 <= e["length"] <= 25 for e in record["episodes"])
        assert record["timing"]["env_steps"] == sum(e["length"] for e in record["episodes"])
        assert (out / "plots" / f"{spec.domain}.png").stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["domains"]) == {"babyai", "mujoco", "atari"}
    assert "atari/pong" in (out / "results.md").read_text()
    card = (checkpoint / "README.md").read_text()
    assert "model-index" in card and "mujoco/hopper" in card


def test_a_model_card_holds_every_task_its_checkpoint_finished_under_out(checkpoint, tmp_path):
    """Per-domain episode counts in several commands, one card: the second command's card keeps the
    first's task; a task another checkpoint finished in the same directory stays out of it."""
    import shutil

    out, other = str(tmp_path / "eval"), tmp_path / "other"
    shutil.copytree(checkpoint, other)
    common = ["--num-envs", "2", "--max-steps", "5", "--vectorization", "sync", "--out", out]
    assert evaluation.main(["--model", str(other), "--task", "atari/pong", "--episodes", "2", *common]) == 0
    assert evaluation.main(["--model", str(checkpoint), "--task", "babyai/goto-redball", "--episodes", "2", *common]) == 0
    assert evaluation.main(["--model", str(checkpoint), "--task", "mujoco/hopper", "--episodes", "3", *common,
                            "--write-model-card"]) == 0
    card = (checkpoint / "README.md").read_text()
    assert "| babyai/goto-redball | 2 |" in card and "| mujoco/hopper | 3 |" in card
    assert "atari/pong |" not in card.split("## Evaluation", 1)[1]


def test_video_of_an_episode(checkpoint, tmp_path):
    model = factory.load_model(checkpoint, "cpu")
    path = evaluation.record_video("babyai/goto-redball", model, tmp_path / "episode.gif", seed=100000, max_steps=6)
    from PIL import Image

    with Image.open(path) as gif:
        assert gif.n_frames >= 2


def test_episodes_do_not_depend_on_the_number_of_environments():
    """Each episode is reset with its own seed from the card, whatever env it lands on."""
    one = evaluate_task("babyai/goto-local", episodes=5, num_envs=1, vectorization="sync")["episodes"]
    three = evaluate_task("babyai/goto-local", episodes=5, num_envs=3, vectorization="sync")["episodes"]
    assert one == three
    assert len({e["length"] for e in one}) > 1  # different episodes, not one repeated


class _Alternating:
    """A `Policy` that plays action 1 on each environment's odd steps and 2 on its even ones."""

    def __init__(self, n: int) -> None:
        self.t = np.zeros(n, dtype=np.int64)

    def reset(self, envs, targets, seeds) -> None:
        self.t[envs] = 0

    def act(self, observations, rewards) -> np.ndarray:
        self.t += 1
        return np.where(self.t % 2 == 1, 1, 2)


def test_episode_records_count_the_actions_a_discrete_policy_chose():
    """Each record counts its own episode's actions (its slot's counts restart with every new
    episode), and the summary turns them into each target's action share."""
    card = get_task("babyai/goto-local")
    env = make_vec_env(card, 2, vectorization="sync")
    try:
        records, _ = episode_loop.run_episodes(env, _Alternating(2), card, [(s, 1.0) for s in range(100000, 100005)],
                                               max_steps=7)
    finally:
        env.close()
    for r in records:
        assert len(r["action_counts"]) == card.action_space.n and sum(r["action_counts"]) == r["length"]
        assert r["action_counts"][1] == (r["length"] + 1) // 2 and r["action_counts"][2] == r["length"] // 2
    share = summarize(card, records)["action_share"]
    total = sum(r["length"] for r in records)
    assert share[1] == pytest.approx(sum((r["length"] + 1) // 2 for r in records) / total, abs=1e-4)
    assert sum(share) == pytest.approx(1.0, abs=1e-3)
    continuous = evaluate_task("mujoco/hopper", episodes=2, num_envs=2, max_steps=3, vectorization="sync")
    assert "action_counts" not in continuous["episodes"][0] and "action_share" not in continuous["summary"]


def test_each_environment_gets_its_own_mission(monkeypatch):
    """The classic bug: every environment of a vector env conditioned on the first one's mission."""
    task = "babyai/goto-local"
    model = build_model([task], preset="tiny").eval()
    created, calls = [], []
    monkeypatch.setattr(episode_loop, "make_vec_env", lambda *a, **k: created.append(make_vec_env(*a, **k)) or created[-1])
    tokenize = model.tokenizer.tokenize

    def spy(name, observations):
        truth = [env.unwrapped.mission for env in created[-1].envs]
        out = tokenize(name, observations)
        expected = tokenize(name, {**observations, "mission": truth})["mission"]
        calls.append((list(observations["mission"]), truth, torch.equal(out["mission"], expected)))
        return out

    monkeypatch.setattr(model.tokenizer, "tokenize", spy)
    evaluate_task(task, model, episodes=8, num_envs=3, max_steps=4, vectorization="sync")
    assert calls and all(given == truth and same_ids for given, truth, same_ids in calls)
    assert any(len(set(given)) > 1 for given, _, _ in calls), "the test needs environments with different missions"
    assert len({m for given, _, _ in calls for m in given}) > 3, "new episodes should bring new missions"


def test_a_seed_offset_plays_the_later_episodes_of_the_card() -> None:
    """Held-out episodes: an offset of 2 plays the card's seeds 2 and 3, the same episodes a run
    of 4 plays last (a random policy is seeded by the episode's seed)."""
    base = get_task("babyai/goto-redball").evaluation.seed_base
    four = evaluate_task("babyai/goto-redball", episodes=4, num_envs=2, vectorization="sync")["episodes"]
    later = evaluate_task("babyai/goto-redball", episodes=2, num_envs=2, vectorization="sync", seed_offset=2)["episodes"]
    assert [e["seed"] for e in later] == [base + 2, base + 3]
    assert later == four[2:]
    with pytest.raises(InvalidValueError, match=r"goto-redball: seed_offset must be"):
        evaluate_task("babyai/goto-redball", episodes=2, seed_offset=-1)


def test_resume_after_a_crashed_task(tmp_path, monkeypatch):
    tasks = ["babyai/goto-redball", "mujoco/hopper"]
    settings = Settings(policy="random", episodes=2, max_steps=5)
    real = episode_loop.make_vec_env

    def crash_on_babyai(task, *args, **kwargs):
        if get_task(task).domain == "babyai":
            raise RuntimeError("simulated crash")
        return real(task, *args, **kwargs)

    monkeypatch.setattr(episode_loop, "make_vec_env", crash_on_babyai)
    first = run_evaluation(tasks, tmp_path, settings, num_envs=2, vectorization="sync")
    assert first["babyai/goto-redball"]["status"] == "failed" and "simulated crash" in first["babyai/goto-redball"]["error"]
    assert first["mujoco/hopper"]["status"] == "done"  # the crash did not stop the next task
    evaluation.write_reports(tmp_path, first)
    assert "simulated crash" in (tmp_path / "results.md").read_text()

    monkeypatch.setattr(episode_loop, "make_vec_env", real)
    evaluated = []
    evaluate = evaluation.evaluate_task
    monkeypatch.setattr(harness, "evaluate_task", lambda task, *a, **k: evaluated.append(task) or evaluate(task, *a, **k))
    second = run_evaluation(tasks, tmp_path, settings, num_envs=2, vectorization="sync")
    assert evaluated == ["babyai/goto-redball"]  # the finished task was skipped, the failed one retried
    assert all(r["status"] == "done" for r in second.values())
    assert second["mujoco/hopper"] == first["mujoco/hopper"]
    run_evaluation(tasks, tmp_path, Settings(policy="random", episodes=3, max_steps=5), num_envs=2, vectorization="sync")
    assert evaluated[1:] == tasks  # other settings: both evaluated again


# ---- offline action metrics -----------------------------------------------------------------


def _episodes(task: str, count: int, steps: int) -> list[dict]:
    spec = get_task(task)
    env = make_env(spec)
    env.action_space.seed(0)
    out = []
    for seed in range(count):
        observation, _ = env.reset(seed=seed)
        observations, actions, rewards = [observation], [], []
        for _ in range(steps):
            action = env.action_space.sample()
            observation, reward, terminated, truncated, _ = env.step(action)
            observations.append(observation)
            actions.append(action)
            rewards.append(reward)
            if terminated or truncated:
                break
        out.append(make_episode(spec, observations, actions, rewards, terminated, truncated, seed))
    env.close()
    return out


class _EveryStep:
    """Stands in for the sampler's generator so that it returns one window ending at every step."""

    def integers(self, low, high, size):
        return np.arange(high)


@pytest.mark.parametrize("task", ["mujoco/hopper", "babyai/goto-redball"])
def test_offline_metrics_equal_predictions_on_training_windows(task):
    """Teacher-forcing through the rollout engine sees exactly the training sampler's windows."""
    spec = get_task(task)
    tokenizer = make_tokenizer([task])
    model = build_model([task], preset="tiny", tokenizer=tokenizer, context_length=5).eval()
    episodes = _episodes(task, 3, 12)
    table = EpisodeTable(datasets.Dataset.from_list(episodes, features=features(spec)), f"{task}/test")
    metrics = offline_action_metrics(model, task, table, [0, 1, 2], num_envs=2)
    steps = sum(len(e["actions"]) for e in episodes)
    windows = _TaskWindows(table, spec).sample(_EveryStep(), steps, 5)
    with torch.no_grad():
        predicted = model(WindowCollator(tokenizer)({task: windows}), return_loss=False).predictions[task][:, -1]
    taken = torch.as_tensor(windows["actions"][:, -1])
    assert metrics["steps"] == steps
    if spec.action_space.kind == "discrete":
        correct = (predicted.argmax(-1) == taken).numpy()
        assert metrics["action_accuracy"] == pytest.approx(float(correct.mean()))
        # the copycat check: steps with a previous step in their episode, and those whose action changes
        continuing = np.asarray(windows["attention_mask"][:, -2], dtype=bool)
        repeats = windows["actions"][:, -1] == windows["actions"][:, -2]
        changed = continuing & ~repeats
        assert 0 < changed.sum() < continuing.sum()
        assert metrics["action_repeat_rate"] == pytest.approx(float((continuing & repeats).sum() / continuing.sum()))
        assert metrics["changed_action_accuracy"] == pytest.approx(float(correct[changed].mean()))
        logged_share = np.bincount(windows["actions"][:, -1], minlength=spec.action_space.n) / steps
        majority = int(logged_share.argmax())
        assert metrics["logged_action_share"] == pytest.approx(logged_share.tolist(), abs=1e-4)
        assert metrics["majority_action_accuracy"] == pytest.approx(logged_share[majority])
        assert metrics["changed_majority_action_accuracy"] == pytest.approx(
            float((windows["actions"][:, -1][changed] == majority).mean()))
        predicted_share = np.bincount(predicted.argmax(-1).numpy(), minlength=spec.action_space.n) / steps
        assert metrics["predicted_action_share"] == pytest.approx(predicted_share.tolist(), abs=1e-4)
        for action, recall in enumerate(metrics["action_recall"]):
            logged = windows["actions"][:, -1] == action
            assert recall == (pytest.approx(float(correct[logged].mean())) if logged.any() else None)
    else:
        assert "changed_action_accuracy" not in metrics
        assert metrics["action_mse"] == pytest.approx(float(((predicted - taken) ** 2).mean()), rel=1e-5)


def test_offline_metrics_through_the_harness(tmp_path, monkeypatch):
    monkeypatch.setenv("GENERALIST_HOME", str(tmp_path / "home"))
    task = "mujoco/hopper"
    save_episodes(task, "test", _episodes(task, 10, 6), card={"source": "random, for a test"})
    model = build_model([task], preset="tiny", tokenizer=make_tokenizer([task])).eval()
    settings = Settings(episodes=1, max_steps=3, dataset_quality="test")
    record = run_evaluation([task], tmp_path / "out", settings, model=model, num_envs=2)[task]
    assert record["status"] == "done", record.get("error")
    assert record["offline"]["episodes"] == 1 and record["offline"]["action_mse"] > 0  # 10% of 10 episodes
    evaluation.write_reports(tmp_path / "out", {task: record})
    assert "Offline action metrics" in (tmp_path / "out" / "results.md").read_text()


def test_offline_metrics_first_step_accuracy_is_the_accuracy_of_each_episodes_first_action():
    """The first step's decision sees nothing of what follows: the same episodes cut to their first
    step, each carrying its whole return (the first step's return-to-go) as its one reward, give an
    accuracy equal to the full episodes' `first_step_action_accuracy`."""
    task = "babyai/goto-local"
    spec = get_task(task)
    model = build_model([task], preset="tiny", tokenizer=make_tokenizer([task]), context_length=5).eval()
    episodes = _episodes(task, 6, 6)
    table = EpisodeTable(datasets.Dataset.from_list(episodes, features=features(spec)), f"{task}/test")
    metrics = offline_action_metrics(model, task, table, range(6), num_envs=2)
    cut = [make_episode(spec, [{"image": e["image"][t], "direction": e["direction"][t], "mission": e["mission"]} for t in (0, 1)],
                        e["actions"][:1], [float(e["rewards"].sum())], False, True, e["seed"]) for e in episodes]
    first_steps = EpisodeTable(datasets.Dataset.from_list(cut, features=features(spec)), f"{task}/first")
    alone = offline_action_metrics(model, task, first_steps, range(6), num_envs=2)
    assert alone["steps"] == 6 and metrics["steps"] > 6
    assert metrics["first_step_action_accuracy"] == alone["action_accuracy"] == alone["first_step_action_accuracy"]


def test_shown_missions_replace_what_the_model_reads_and_nothing_else():
    """Teacher-forcing with `shown_missions` equals teacher-forcing on a copy of the episodes
    whose missions were rewritten; missions are BabyAI's alone."""
    from generalist.evaluation.mission_reliance import other_missions

    task = "babyai/goto-local"
    spec = get_task(task)
    model = build_model([task], preset="tiny", tokenizer=make_tokenizer([task]), context_length=5).eval()
    episodes = _episodes(task, 4, 8)
    table = EpisodeTable(datasets.Dataset.from_list(episodes, features=features(spec)), f"{task}/test")
    shown = other_missions(table.episode_values("mission"), [0, 1, 2, 3])
    assert all(shown[e] != episodes[e]["mission"] for e in range(4))
    rewritten = [{**e, "mission": shown[i]} for i, e in enumerate(episodes)]
    swapped = EpisodeTable(datasets.Dataset.from_list(rewritten, features=features(spec)), f"{task}/swapped")
    assert offline_action_metrics(model, task, table, [0, 1, 2, 3], shown_missions=shown) == \
        offline_action_metrics(model, task, swapped, [0, 1, 2, 3])
    hopper = get_task("mujoco/hopper")
    hopper_table = EpisodeTable(datasets.Dataset.from_list(_episodes("mujoco/hopper", 1, 3), features=features(hopper)), "h")
    hopper_model = build_model(["mujoco/hopper"], preset="tiny", tokenizer=make_tokenizer(["mujoco/hopper"])).eval()
    with pytest.raises(InvalidValueError, match="mujoco/hopper: shown_missions replaces BabyAI missions"):
        offline_action_metrics(hopper_model, "mujoco/hopper", hopper_table, [0], shown_missions={0: "go to the box"})


def test_other_missions_show_each_episode_the_next_different_mission_and_refuse_a_one_mission_level():
    from generalist.evaluation.mission_reliance import other_missions

    missions = ["go to the red ball", "go to the box", "go to the box", "pick up the key"]
    assert other_missions(missions, [0, 1, 2, 3]) == {
        0: "go to the box", 1: "pick up the key", 2: "pick up the key", 3: "go to the red ball"}
    assert other_missions(missions, [3, 1]) == {3: "go to the box", 1: "pick up the key"}
    with pytest.raises(InvalidValueError, match="all have the mission 'go to the box'"):
        other_missions(missions, [1, 2])


def test_mission_reliance_cli_reads_the_held_out_bot_episodes_and_names_the_run(data_home, tmp_path):
    """The command on real bot data: one row per model and level, accuracy with the own and the
    other missions over the held-out split, success with each over the card's first seeds; a
    level with one mission and a non-BabyAI task are refused with the reason."""
    from generalist.data.collect import collect
    from generalist.evaluation.mission_reliance import main, mission_reliance

    collect("babyai/goto-local", "expert", episodes=20, seed=0)
    collect("babyai/goto-redball", "expert", episodes=20, seed=0)
    tasks = ["babyai/goto-local", "babyai/goto-redball"]
    model = build_model(tasks, preset="tiny", tokenizer=make_tokenizer(tasks), context_length=4).eval()
    model.save_pretrained(tmp_path / "run-a" / "model")
    out = tmp_path / "rows.json"
    argv = ["--task", "babyai/goto-local", "--models", str(tmp_path / "run-a" / "model"), "--episodes", "4", "--out", str(out)]
    assert main(argv) == 0
    (row,) = json.loads(out.read_text())
    offline, online = row["offline"], row["online"]
    assert row["model"] == "run-a" and row["task"] == "babyai/goto-local"
    assert offline["episodes"] == len(heldout_split(20, 0.1)[1]) == 2  # fewer held out than asked for
    assert offline["own_mission"]["steps"] == offline["other_mission"]["steps"] == offline["steps"] > 2
    assert offline["drop"] == pytest.approx(offline["own_mission"]["action_accuracy"]
                                            - offline["other_mission"]["action_accuracy"])
    assert online["episodes"] == 4 and 0 <= online["own_mission"] <= 1 and 0 <= online["other_mission"] <= 1
    # a model is measured on the levels it has a head for (the others are skipped), and one with
    # no head for any level asked for is refused, naming its tasks
    alone = build_model(["babyai/goto-local"], preset="tiny", tokenizer=make_tokenizer(["babyai/goto-local"]),
                        context_length=4).eval()
    alone.save_pretrained(tmp_path / "run-b" / "model")
    run_b = ["--models", str(tmp_path / "run-b" / "model"), "--episodes", "2", "--out", str(out)]
    assert main(["--task", "babyai/goto-redball", "--task", "babyai/goto-local", *run_b]) == 0
    assert [(row["model"], row["task"]) for row in json.loads(out.read_text())] == [("run-b", "babyai/goto-local")]
    with pytest.raises(InvalidValueError, match=r"model 'run-b' has no head for any of \['babyai/goto-redball'\]; "
                                                r"its tasks are \['babyai/goto-local'\]"):
        main(["--task", "babyai/goto-redball", *run_b])
    with pytest.raises(InvalidValueError, match="no other mission to show"):
        mission_reliance(model, "babyai/goto-redball")
    with pytest.raises(InvalidValueError, match="mujoco/hopper: mission reliance is measured on BabyAI levels only"):
        mission_reliance(model, "mujoco/hopper")


class _Recording:
    """A random policy that records the missions it is shown, per environment."""

    def __init__(self, card, n):
        self.inner, self.seen, self.episode_seeds = RandomPolicy(card, n), [[] for _ in range(n)], [None] * n

    def reset(self, envs, targets, seeds):
        self.inner.reset(envs, targets, seeds)
        for i, seed in zip(np.flatnonzero(envs), seeds):
            self.episode_seeds[i] = seed

    def act(self, observations, rewards):
        for i, mission in enumerate(observations["mission"]):
            self.seen[i].append((self.episode_seeds[i], str(mission)))
        return self.inner.act(observations, rewards)


def test_shown_missions_reach_the_policy_while_the_level_keeps_its_own():
    """Through the harness's episode loop on the real level, every step of an episode shows the
    policy the mission chosen for that episode's seed; the environment's own differs."""
    from generalist.evaluation.mission_reliance import _ShownMissions, other_missions

    card = get_task("babyai/goto-local")
    seeds = card.evaluation.seeds[:5]
    env = make_vec_env(card, 2, vectorization="sync")
    own = [str(env.envs[0].reset(seed=seed)[0]["mission"]) for seed in seeds]
    shown = {seeds[i]: text for i, text in other_missions(own, range(5)).items()}
    recording = _Recording(card, 2)
    records, _ = episode_loop.run_episodes(env, _ShownMissions(recording, shown, 2), card, [(s, 1.0) for s in seeds], max_steps=6)
    env.close()
    steps = [pair for per_env in recording.seen for pair in per_env]
    assert {seed for seed, _ in steps} == set(seeds) and len(records) == 5
    assert all(mission == shown[seed] != own[seeds.index(seed)] for seed, mission in steps)


def test_serve_waits_are_the_runs_without_a_ball() -> None:
    from generalist.evaluation.serves import waits

    ball = np.array([0, 1, 1, 0, 0, 0, 1, 0, 0], dtype=bool)
    assert waits(ball) == [(0, 1, True), (3, 3, True), (7, 2, False)]
    assert waits(np.ones(3, dtype=bool)) == []


@pytest.mark.slow
def test_the_scripted_breakout_expert_serves_on_the_first_step_without_a_ball() -> None:
    """The serve diagnostic replays the harness's episode: the expert's return on the card's first
    seed is its policy card's, and each of its five lives is served at once."""
    from generalist.evaluation.serves import measure_serves

    card = json.loads(open("pretrained/behaviour/atari-breakout/scripted.json").read())
    serves = measure_serves("bot", "atari/breakout", episodes=1)
    assert serves["mean_return"] == card["eval"]["returns"][0]
    assert serves["waits"] == serves["served"] == serves["no_ball_steps"] == 5
    assert serves["fire_given_no_ball"] == 1.0 and serves["fire_given_ball"] == 0.0
    assert serves["wait_steps"] == {"mean": 1.0, "median": 1.0, "max": 1} and serves["stalled_episodes"] == 0
    assert [start for start, _ in serves["per_episode"][0]["waits"]][0] == 0


def test_a_model_that_never_fires_stalls_in_its_first_wait() -> None:
    """An untrained model's serves, cut at 40 steps as the harness cuts them: the first step has
    no ball, every step is counted once, and an episode cut inside an unserved wait has stalled."""
    from generalist.evaluation.serves import measure_serves

    model = build_model(["atari/breakout"], preset="tiny").eval()
    with torch.no_grad():
        model.heads[0].weight.zero_()
        model.heads[0].bias.copy_(torch.tensor([5.0, -5.0, 0.0, 0.0]))  # NOOP, never FIRE
    serves = measure_serves(model, "atari/breakout", episodes=2, max_steps=40)
    assert serves["steps"] == 80 and serves["no_ball_steps"] == 80 and serves["fire_given_no_ball"] == 0.0
    assert serves["fire_given_ball"] is None and serves["wait_steps"] is None
    assert serves["waits"] == 2 and serves["served"] == 0 and serves["stalled_episodes"] == 2
    assert [e["waits"] for e in serves["per_episode"]] == [[[0, 40]], [[0, 40]]]


def test_serves_are_measured_on_breakout_only() -> None:
    from generalist.evaluation.serves import measure_serves

    with pytest.raises(InvalidValueError, match="atari/pong: serves are measured on atari/breakout only"):
        measure_serves("bot", "atari/pong", episodes=1)


def test_the_linear_probe_reads_a_separable_label_and_not_noise() -> None:
    from generalist.evaluation.perception_probe import linear_probe

    rng = np.random.default_rng(0)
    labels = rng.random(400) < 0.1  # the rare class, as Breakout's frames without a ball
    noise = torch.as_tensor(rng.normal(size=(400, 8)), dtype=torch.float32)
    signal = noise.clone()
    signal[:, 3] += torch.as_tensor(labels * 8.0, dtype=torch.float32)  # 8 sigma apart
    train = np.arange(400) % 2 == 0
    assert linear_probe(signal, labels, train)["balanced_accuracy"] > 0.97
    assert abs(linear_probe(noise, labels, train)["balanced_accuracy"] - 0.5) < 0.15
    with pytest.raises(InvalidValueError, match="one class only"):
        linear_probe(noise, np.zeros(400, dtype=bool), train)


def test_the_ball_probe_labels_random_breakout_frames_from_the_ram() -> None:
    """Each random game starts without a ball (FIRE not yet pressed) and serves within it; the
    probe scores the model, its untrained twin and the pixels on the same frames."""
    from generalist.evaluation.perception_probe import labelled_frames, probe_ball

    frames, ball, game = labelled_frames("atari/breakout", 2)
    assert frames.shape[1:] == (84, 84) and frames.dtype == np.uint8 and len(frames) == len(ball) == len(game)
    assert sorted(set(game.tolist())) == [0, 1]
    for g in (0, 1):
        assert not ball[game == g][0] and ball[game == g].any()
    model = build_model(["atari/breakout"], preset="tiny").eval()
    row = probe_ball(model, "atari/breakout", episodes=2)
    assert row["games"] == 2 and row["frames"] == len(frames) and row["no_ball_frames"] == int((~ball).sum())
    for probe in ("perception", "untrained", "pixels"):
        assert 0.0 <= row[probe]["balanced_accuracy"] <= 1.0
    with pytest.raises(InvalidValueError, match="atari/pong: the ball probe runs on atari/breakout only"):
        probe_ball(model, "atari/pong", episodes=1)
