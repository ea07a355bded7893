"""Offline data: real collection per domain, storage, validation, the window sampler, collation."""
from __future__ import annotations

import json
from pathlib import Path

import datasets
import numpy as np
import pytest
import torch

from generalist._specs import spec_dir
from generalist.data import (
    DatasetValidationError,
    EpisodeTable,
    WindowCollator,
    WindowDataset,
    WindowSampler,
    behaviour,
    dataset_dir,
    features,
    handover,
    heldout_split,
    load_card,
    load_dataset,
    load_episodes,
    make_episode,
    mixture_probabilities,
    policies,
    policy_dir,
    save_episodes,
)
from generalist.data import collect as collectors
from generalist.data.storage import shard_checksums
from generalist.envs import make_env
from generalist.errors import InvalidValueError
from generalist.factory import build_model
from generalist.tasks import get_task

from conftest import make_tokenizer

pytestmark = pytest.mark.usefixtures("data_home")  # every test writes into its own empty home


def hopper_episode(T: int, seed: int = 0, rewards=None, terminated: bool = True) -> dict:
    """A hand-made hopper episode whose state entry 0 is the step number (T + 1 observations)."""
    task = get_task("mujoco/hopper")
    states = np.zeros((T + 1, task.state_dim), np.float32)
    states[:, 0] = np.arange(T + 1)
    actions = np.random.default_rng(seed).uniform(-1, 1, (T, 3))
    rewards = np.arange(1, T + 1, dtype=np.float32) if rewards is None else rewards
    return make_episode(task, [{"state": s} for s in states], actions, rewards, terminated, not terminated, seed)


def write_raw(task_name: str, quality: str, rows: list[dict], feats: datasets.Features, num_shards: int = 1) -> None:
    """Write rows to disk bypassing save_episodes' validation, as a buggy collector might."""
    directory = dataset_dir(task_name, quality)
    datasets.Dataset.from_list(rows, features=feats).save_to_disk(str(directory), num_shards=num_shards)
    card = {"task": task_name, "quality": quality, "episodes": len(rows),
            "steps": sum(len(r["actions"]) for r in rows if "actions" in r), "shards": shard_checksums(directory)}
    (directory / "data_card.json").write_text(json.dumps(card))


# ------------------------------------------------------------------------------ real collection


def test_babyai_bot_solves_every_goto_redball_episode(capsys):
    path = collectors.collect("babyai/goto-redball", "expert", episodes=12, seed=0)
    table = load_episodes("babyai/goto-redball", "expert")
    returns = [table.steps("rewards").episode(e).sum() for e in range(table.num_episodes)]
    assert table.num_episodes == 12
    assert all(table.episode_values("terminated")) and min(returns) > 0  # 100% success
    assert set(table.episode_values("mission")) <= {"go to the red ball", "go to a red ball"}
    assert "Sampling rejected" not in capsys.readouterr().out
    card = json.loads((path / "data_card.json").read_text())
    assert card["source"]["kind"] == "babyai-bot" and card["episodes"] == 12 and card["seed"] == 0
    assert card["command"].startswith("generalist collect --task babyai/goto-redball --quality expert")


@pytest.mark.slow
def test_worker_processes_give_the_same_episodes():
    collectors.collect("babyai/goto-redball", "expert", episodes=4, seed=3, workers=2)
    parallel = load_episodes("babyai/goto-redball", "expert")
    collectors.collect("babyai/goto-redball", "expert", episodes=4, seed=3, workers=1)
    serial = load_episodes("babyai/goto-redball", "expert")
    for e in range(4):
        a, b = parallel.episode(e), serial.episode(e)
        assert a["seed"] == b["seed"] and np.array_equal(a["image"], b["image"]) and np.array_equal(a["actions"], b["actions"])


class _ScriptedAgent:
    """Plays a fixed list of actions: a model's slip, made on purpose."""

    def __init__(self, actions: list[int]) -> None:
        self.actions = actions

    def reset(self) -> None:
        self.step = 0

    def act(self, observation, reward=None) -> int:
        self.step += 1
        return self.actions[self.step - 1]


def _pickup_loc_wrong_pickup(env) -> tuple[int, list[int]]:
    """A PickupLoc reset seed and a few moves that end in picking up an object the mission does
    not ask for (searched over seeds and short left/right/forward prefixes)."""
    left, right, forward, pickup = 0, 1, 2, 3
    for seed in range(200):
        for moves in ([], [left], [right], [forward], [forward, forward], [left, forward], [right, forward]):
            env.reset(seed=seed)
            for move in moves:
                env.step(move)
            level = env.unwrapped
            ahead = level.grid.get(*level.front_pos)
            if ahead is not None and ahead.type in ("key", "ball", "box") and ahead not in level.instrs.desc.obj_set:
                return seed, [*moves, pickup]
    raise AssertionError("no such seed in 200")


def test_handover_bot_drops_the_wrong_object_the_model_picked_up():
    task = get_task("babyai/pickup-loc")
    env = make_env(task)
    seed, slip = _pickup_loc_wrong_pickup(env)
    drop = 4
    episode, outcome = handover.handover_episode(env, _ScriptedAgent(slip), task, seed, takeover=len(slip))
    assert outcome == "recorded" and episode["seed"] == -1  # cut after the model's step
    assert episode["first_step"] == len(slip)  # its timesteps continue the model's steps
    # the row starts where the model left: carrying the wrong object (shown in the agent's own cell)
    assert episode["image"][0][3, 6, 0] in (5, 6, 7)  # minigrid ids of key, ball, box
    assert episode["actions"][0] == drop
    assert episode["terminated"] and episode["rewards"][-1] > 0  # then the bot solves the level
    whole, outcome = handover.handover_episode(env, _ScriptedAgent([]), task, seed, takeover=0)
    assert outcome == "recorded" and whole["seed"] == seed and drop not in whole["actions"]
    assert whole["first_step"] == 0


def test_handover_collection_counts_every_attempt_and_is_reproducible(tmp_path):
    task = "babyai/pickup-loc"
    build_model([task], preset="tiny", tokenizer=make_tokenizer([task])).save_pretrained(tmp_path / "model")
    collectors.collect(task, "handover", episodes=6, seed=2, model=str(tmp_path / "model"), handover_steps=4)
    card = load_card(task, "handover")
    source = card["source"]
    assert source["recorded"] == card["episodes"] == 6
    assert source["attempts"] == 6 + sum(source["skipped"].values())
    table = load_episodes(task, "handover")
    kept_seeds = [s for s in table.dataset["seed"] if s != -1]
    assert len(kept_seeds) == source["whole_bot_episodes"]
    assert "--model" in card["command"] and "--handover-steps 4" in card["command"]
    rows = [list(a) for a in table.dataset["actions"]]
    collectors.collect(task, "handover", episodes=6, seed=2, model=str(tmp_path / "model"), handover_steps=4)
    assert [list(a) for a in load_episodes(task, "handover").dataset["actions"]] == rows


def test_handover_needs_a_babyai_model_with_a_head_for_the_task(tmp_path):
    with pytest.raises(InvalidValueError, match="handover quality, which needs model="):
        collectors.collect("babyai/pickup-loc", "handover", episodes=2)
    with pytest.raises(InvalidValueError, match="handover quality"):
        collectors.collect("babyai/pickup-loc", "expert", episodes=2, model="somewhere")
    build_model(["babyai/goto-redball"], preset="tiny",
                tokenizer=make_tokenizer(["babyai/goto-redball"])).save_pretrained(tmp_path / "model")
    with pytest.raises(InvalidValueError, match=r"babyai/pickup-loc: the handover model .* has no head for it"):
        collectors.collect("babyai/pickup-loc", "handover", episodes=2, model=str(tmp_path / "model"))


def test_random_hopper_episodes_from_the_real_environment():
    collectors.collect("mujoco/hopper", "random", steps=60, seed=1)
    table = load_episodes("mujoco/hopper", "random")
    card = load_card("mujoco/hopper", "random")
    assert card["steps"] == table.lengths("actions").sum() >= 60  # whole episodes: at least 60 steps
    assert table.steps("state").dtype == np.float32 and table.steps("state").step_shape == (11,)
    assert np.array_equal(table.lengths("state"), table.lengths("actions") + 1)
    assert card["sizes"]["caveat"] and "1000000 steps" in card["sizes"]["full_size"]
    # Random hopper episodes end by falling over, well before the time limit.
    assert all(table.episode_values("terminated"))


def test_random_pong_frames_are_stored_once_per_step_as_uint8():
    collectors.collect("atari/pong", "random", episodes=2, seed=0, max_episode_steps=150)
    table = load_episodes("atari/pong", "random")
    frames = table.steps("frame")
    assert frames.dtype == np.uint8 and frames.step_shape == (84, 84)
    assert list(table.lengths("actions")) == [150, 150] and list(table.lengths("frame")) == [151, 151]
    assert table.episode_values("truncated") == [True, True]
    assert frames.episode(0).std() > 0  # real screens, not blanks


def test_collection_is_deterministic_for_a_seed():
    collectors.collect("mujoco/hopper", "random", episodes=2, seed=5)
    first = load_episodes("mujoco/hopper", "random").episode(1)
    collectors.collect("mujoco/hopper", "random", episodes=2, seed=5)
    second = load_episodes("mujoco/hopper", "random").episode(1)
    assert np.array_equal(first["state"], second["state"]) and np.array_equal(first["actions"], second["actions"])


def test_command_line_entry_point(capsys):
    assert collectors.main(["--task", "mujoco/hopper", "--quality", "random", "--episodes", "1",
                            "--max-episode-steps", "5"]) == 0
    assert capsys.readouterr().out.strip().endswith("datasets/mujoco/hopper/random")
    assert load_card("mujoco/hopper", "random")["steps"] <= 5


@pytest.mark.slow
def test_short_sac_run_gives_medium_replay_and_a_reloadable_policy():
    medium = behaviour.train_sac("mujoco/hopper", 0, "medium", 800, learning_starts=200, eval_every=400,
                                  eval_episodes=1, medium_target=1e9)
    assert medium["target_reached"] is False and medium["train_steps"] == 800
    replay = load_episodes("mujoco/hopper", "medium-replay")
    assert replay.lengths("actions").sum() == 800  # the whole buffer, last episode kept (truncated)
    assert replay.episode_values("seed") == [-1] * replay.num_episodes
    collectors.collect("mujoco/hopper", "medium", episodes=1, seed=0, max_episode_steps=50)
    card = load_card("mujoco/hopper", "medium")
    assert card["source"]["kind"] == "sac" and card["source"]["train_steps"] == 800


_TINY_SAC = dict(learning_starts=100, eval_every=200, eval_episodes=1, checkpoint_every=300, medium_target=1e9)


def _latest_checkpoint() -> Path:
    run = policy_dir("mujoco/hopper") / "sac-run"
    return run / (run / "LATEST").read_text().strip()


@pytest.mark.slow
def test_interrupted_sac_run_continues_from_its_checkpoint(monkeypatch):
    """Killed at step 400 after a checkpoint at 300, the same call again starts at exactly the
    checkpointed weights and buffer, ends at the requested 600 steps and says where it resumed."""
    evaluate = behaviour._evaluate

    def interrupt_at_400(model, env, episodes):
        if model.num_timesteps == 400:
            raise KeyboardInterrupt
        return evaluate(model, env, episodes)

    monkeypatch.setattr(behaviour, "_evaluate", interrupt_at_400)
    with pytest.raises(KeyboardInterrupt):
        behaviour.train_sac("mujoco/hopper", 0, "expert", 600, **_TINY_SAC)
    folder = _latest_checkpoint()
    assert json.loads((folder / "state.json").read_text())["num_timesteps"] == 300
    checkpointed = torch.load(folder / "training.pt", weights_only=True)["policy"]
    with np.load(folder / "replay.npz") as replay:
        first = {k: replay[k] for k in ("observations", "actions", "timeouts")}
    (folder.parent / "step-999-0.tmp").mkdir()  # a half-written checkpoint of a killed run is never read

    resumed = {}
    resume = behaviour._SACRun.resume

    def spy(run):
        resumed["ok"] = resume(run)
        resumed["policy"] = {k: v.clone() for k, v in run.model.policy.state_dict().items()}
        return resumed["ok"]

    monkeypatch.setattr(behaviour, "_evaluate", evaluate)
    monkeypatch.setattr(behaviour._SACRun, "resume", spy)
    behaviour.train_sac("mujoco/hopper", 0, "expert", 600, **_TINY_SAC)
    assert resumed["ok"] is True and all(torch.equal(resumed["policy"][k], v) for k, v in checkpointed.items())
    card = policies.policy_card(get_task("mujoco/hopper"), "sac-expert")
    assert card["train_steps"] == 600 and card["resumed_at"] == [300]
    assert [step for step, _ in card["eval_history"]] == [200, 400, 600]
    assert card["eval"]["episodes"] == 10 and len(card["eval"]["returns"]) == 10
    with np.load(_latest_checkpoint() / "replay.npz") as replay:
        assert len(replay["actions"]) == 600
        assert np.array_equal(replay["observations"][:300], first["observations"])
        assert replay["timeouts"][299] == 1 and first["timeouts"][299] == 0  # the cut episode ends as truncated
    latest = _latest_checkpoint()
    assert sorted(p.name for p in latest.parent.iterdir()) == sorted(["LATEST", latest.name])  # old ones removed


@pytest.mark.slow
def test_collect_rolls_out_a_shipped_policy_without_training(tmp_path, monkeypatch):
    """A policy shipped in pretrained/behaviour/ is used as is on a fresh home: no SAC run."""
    monkeypatch.setenv("GENERALIST_HOME", str(tmp_path / "trainer"))
    behaviour.train_sac("mujoco/hopper", 0, "medium", 300, **_TINY_SAC)
    monkeypatch.setenv("GENERALIST_PRETRAINED", str(tmp_path / "pretrained"))
    shipped = policies.ship_policy("mujoco/hopper", "sac-medium", "generalist collect --retrain")
    assert shipped == tmp_path / "pretrained" / "behaviour" / "mujoco-hopper"
    assert "over 10 episodes seeded 100000..100009" in (shipped / "sac-medium.md").read_text()

    monkeypatch.setenv("GENERALIST_HOME", str(tmp_path / "user"))
    monkeypatch.setattr(collectors, "train_sac", lambda *a, **k: pytest.fail("trained although a policy is shipped"))
    collectors.collect("mujoco/hopper", "medium", episodes=2, seed=0, max_episode_steps=30)
    source = load_card("mujoco/hopper", "medium")["source"]
    assert source["path"] == str(shipped / "sac-medium.safetensors") and source["train_steps"] == 300
    assert source["retrain_command"] == "generalist collect --retrain"


def test_the_shipped_policy_cards_are_complete_and_their_weights_load():
    """Every policy committed under pretrained/behaviour/ names its task, says how it was trained
    and how well it did on at least 10 seeded episodes, and its weights load into its network."""
    root = spec_dir("pretrained") / "behaviour"
    cards = sorted(root.glob("*/*.json"))
    assert cards, f"no shipped policy card under {root}"
    for path in cards:
        card = json.loads(path.read_text())
        task = get_task(card["task"])
        assert path.parent.name == task.name.replace("/", "-") and path.stem == card["name"]
        assert {"algorithm", "train_steps", "train_wall_seconds", "command", "retrain_command"} <= card.keys()
        assert card["eval"]["episodes"] >= 10 and len(card["eval"]["returns"]) == card["eval"]["episodes"]
        assert card["eval"]["mean"] == pytest.approx(np.mean(card["eval"]["returns"]), abs=0.1)
        if card["algorithm"] == "scripted RAM controller":  # no weights: the card must match the code
            from generalist.data.scripted_atari import describe

            assert {k: card[k] for k in describe(task.name)} == describe(task.name)
            assert path.with_suffix(".md").is_file() and not path.with_suffix(".safetensors").exists()
            continue
        weights = path.with_suffix(".safetensors")
        assert weights.stat().st_size < 5_000_000 and path.with_suffix(".md").is_file()
        spec = policies.PolicySpec(card["name"].split("-")[0], str(weights))
        policies.load_policy(spec, task, make_env(task).action_space)


@pytest.mark.slow
def test_short_ppo_run_rolls_out_epsilon_greedy_on_pong():
    # retrain: without a trained PPO policy, Pong's expert is the scripted one (tests/test_scripted_atari.py)
    collectors.collect("atari/pong", "expert", episodes=1, seed=0, max_episode_steps=40, train_steps=256, retrain=True)
    card = load_card("atari/pong", "expert")
    assert card["source"]["kind"] == "ppo" and card["source"]["epsilon"] == 0.05
    assert load_episodes("atari/pong", "expert").lengths("frame").tolist() == [41]


# ------------------------------------------------------------------------------- storage


def test_save_load_round_trip(data_home):
    episodes = [hopper_episode(T, seed=T) for T in (3, 1, 7)]
    path = save_episodes("mujoco/hopper", "medium", episodes, {"source": "hand-made", "seed": 0})
    assert path == data_home / "datasets" / "mujoco" / "hopper" / "medium"
    table = load_episodes("mujoco/hopper", "medium")
    for e, expected in enumerate(episodes):
        got = table.episode(e)
        assert set(got) == set(expected)
        for key, value in expected.items():
            assert np.array_equal(got[key], value), key
    assert isinstance(load_dataset("mujoco/hopper", "medium"), datasets.Dataset)
    card = load_card("mujoco/hopper", "medium")
    assert card["episodes"] == 3 and card["steps"] == 11 and card["source"] == "hand-made"
    assert card["return"] == {"mean": pytest.approx((6 + 1 + 28) / 3), "std": pytest.approx(np.std([6, 1, 28])),
                              "min": 1.0, "max": 28.0}


def test_frames_are_read_memory_mapped_without_copies():
    task = get_task("atari/pong")
    frames = np.random.default_rng(0).integers(0, 256, (5, 84, 84), dtype=np.uint8)
    episode = make_episode(task, [{"frame": f} for f in frames], [0, 1, 2, 3], [0.0] * 4, False, True, 0)
    save_episodes(task, "random", [episode], {})
    table = load_episodes(task, "random")
    (_, chunk), = table.steps("frame").chunks()
    assert not chunk.flags.owndata and not chunk.flags.writeable  # a view into the Arrow memory map
    assert np.array_equal(table.steps("frame").take(np.array([[4, 0]])), frames[[4, 0]][None])


def test_steps_are_gathered_across_arrow_shards():
    episodes = [hopper_episode(T, seed=T) for T in (2, 5, 3, 4)]
    write_raw("mujoco/hopper", "random", episodes, features(get_task("mujoco/hopper")), num_shards=3)
    table = load_episodes("mujoco/hopper", "random")
    actions = table.steps("actions")
    assert len(list(actions.chunks())) == 3
    flat = np.concatenate([e["actions"] for e in episodes])
    index = np.array([[0, 13], [6, 2]])  # first and last step, both sides of shard boundaries
    assert np.array_equal(actions.take(index), flat[index]) and np.array_equal(actions.to_numpy(), flat)
    assert actions.locate(13) == (3, 3) and np.array_equal(table.episode(2)["state"], episodes[2]["state"])


def test_invalid_episodes_are_refused_and_leave_the_old_dataset():
    save_episodes("mujoco/hopper", "random", [hopper_episode(2)], {"v": 1})
    bad = hopper_episode(2)
    bad["rewards"] = np.array([1.0, np.inf], np.float32)
    with pytest.raises(DatasetValidationError, match="non-finite"):
        save_episodes("mujoco/hopper", "random", [hopper_episode(2), bad], {"v": 2})
    assert load_card("mujoco/hopper", "random")["v"] == 1
    assert [p.name for p in dataset_dir("mujoco/hopper", "random").parent.iterdir()] == ["random"]


# ---------------------------------------------------------------------------- validation

HOPPER = "dataset 'mujoco/hopper/random', episode 1, field"


def _hopper_rows(n: int = 2) -> list[dict]:
    return [hopper_episode(3, seed=i) for i in range(n)]


def test_validation_wrong_length():
    rows = _hopper_rows()
    rows[1]["rewards"] = rows[1]["rewards"][:2]
    write_raw("mujoco/hopper", "random", rows, features(get_task("mujoco/hopper")))
    with pytest.raises(DatasetValidationError, match=f"{HOPPER} 'rewards': has 2 steps, expected 3") as error:
        load_episodes("mujoco/hopper", "random")
    assert (error.value.dataset, error.value.episode, error.value.field) == ("mujoco/hopper/random", 1, "rewards")


def test_validation_final_observation_missing():
    rows = _hopper_rows()
    rows[1]["state"] = rows[1]["state"][:3]
    write_raw("mujoco/hopper", "random", rows, features(get_task("mujoco/hopper")))
    with pytest.raises(DatasetValidationError, match=rf"{HOPPER} 'state': has 3 steps, expected 4 \(3 actions \+ the final"):
        load_dataset("mujoco/hopper", "random")


def test_validation_non_finite_value():
    rows = _hopper_rows()
    rows[1]["state"][2, 4] = np.nan
    write_raw("mujoco/hopper", "random", rows, features(get_task("mujoco/hopper")))
    with pytest.raises(DatasetValidationError, match=f"{HOPPER} 'state': non-finite value at step 2"):
        load_episodes("mujoco/hopper", "random")


def test_validation_continuous_action_outside_the_action_space():
    rows = _hopper_rows()
    rows[1]["actions"][1, 2] = 1.5
    write_raw("mujoco/hopper", "random", rows, features(get_task("mujoco/hopper")))
    with pytest.raises(DatasetValidationError, match=f"{HOPPER} 'actions': .*1.5"):
        load_episodes("mujoco/hopper", "random")


def test_validation_discrete_action_outside_the_action_space():
    task = get_task("babyai/goto-redball")
    obs = [{"image": np.zeros((7, 7, 3), np.uint8), "direction": 0, "mission": "go to the red ball"}] * 3
    rows = [make_episode(task, obs, [2, 2], [0.0, 0.9], True, False, 0), make_episode(task, obs, [2, 7], [0.0, 0.9], True, False, 1)]
    write_raw(task.name, "expert", rows, features(task))
    with pytest.raises(DatasetValidationError, match=r"dataset 'babyai/goto-redball/expert', episode 1, field 'actions'.*\[0, 7\)"):
        load_episodes(task, "expert")


def _write_hopper_rows_without(column: str) -> None:
    """The random Hopper dataset written with every row and the features lacking `column`."""
    task = get_task("mujoco/hopper")
    rows = _hopper_rows()
    for row in rows:
        del row[column]
    feats = features(task)
    del feats[column]
    write_raw(task.name, "random", rows, feats)


def test_validation_missing_column():
    _write_hopper_rows_without("rewards")
    with pytest.raises(DatasetValidationError, match="dataset 'mujoco/hopper/random', every episode, field 'rewards': missing column"):
        load_episodes("mujoco/hopper", "random")


def test_validation_negative_first_step():
    rows = _hopper_rows()
    rows[1]["first_step"] = -3
    write_raw("mujoco/hopper", "random", rows, features(get_task("mujoco/hopper")))
    with pytest.raises(DatasetValidationError, match=f"{HOPPER} 'first_step': -3; expected a step count >= 0"):
        load_episodes("mujoco/hopper", "random")


def test_validation_wrong_dtype():
    task = get_task("mujoco/hopper")
    feats = features(task)
    feats["state"] = datasets.Array2D((None, 11), "float64")
    write_raw(task.name, "random", _hopper_rows(), feats)
    with pytest.raises(DatasetValidationError, match="every episode, field 'state': has type"):
        load_episodes(task, "random")


# ------------------------------------------------------------------------------- sampler


def _table(episodes: list[dict], task: str = "mujoco/hopper", quality: str = "medium") -> EpisodeTable:
    save_episodes(task, quality, episodes, {})
    return load_episodes(task, quality)


def test_windows_return_to_go_and_left_padding_on_a_hand_made_episode():
    # Episode 0: rewards 1..5; episode 1: a single step with reward 10.
    table = _table([hopper_episode(5), hopper_episode(1, rewards=np.array([10.0], np.float32))])
    windows = WindowSampler({"mujoco/hopper": table}, context_length=3, batch_size=400, seed=0).batch(0)["mujoco/hopper"]
    rtg_ep0 = {0: 15.0, 1: 14.0, 2: 12.0, 3: 9.0, 4: 5.0}
    seen = set()
    for i in range(400):
        mask, steps = windows["attention_mask"][i], windows["timesteps"][i]
        state_step = windows["observations"]["state"][i, :, 0]
        last = int(steps[-1])
        if windows["returns_to_go"][i, -1] == 10.0:  # the one-step episode
            assert mask.tolist() == [False, False, True] and last == 0
            continue
        seen.add(last)
        expected_mask = [last - 2 >= 0, last - 1 >= 0, True]  # left padding at the episode start
        assert mask.tolist() == expected_mask
        for k in range(3):
            if mask[k]:
                t = last - 2 + k
                assert steps[k] == t and state_step[k] == t and windows["returns_to_go"][i, k] == rtg_ep0[t]
                assert np.array_equal(windows["actions"][i, k], table.episode(0)["actions"][t])
            else:  # padding is zeros
                assert steps[k] == 0 and windows["returns_to_go"][i, k] == 0 and not windows["actions"][i, k].any()
                assert not windows["observations"]["state"][i, k].any()
    assert seen == set(rtg_ep0)


def test_a_rows_timesteps_start_at_its_first_step_and_older_datasets_start_at_0():
    """A handover row cut at step k trains on timesteps k, k+1, ... (the harness's); a dataset
    written before the `first_step` column existed reads as starting at 0."""
    cut = dict(hopper_episode(4), first_step=7)
    windows = WindowSampler({"mujoco/hopper": _table([cut])}, context_length=3, batch_size=200, seed=0).batch(0)
    sub = windows["mujoco/hopper"]
    for mask, steps, state in zip(sub["attention_mask"], sub["timesteps"], sub["observations"]["state"][..., 0]):
        assert (steps[mask] == state[mask] + 7).all() and (steps[~mask] == 0).all()
    _write_hopper_rows_without("first_step")
    old = load_episodes("mujoco/hopper", "random")
    sub = WindowSampler({"mujoco/hopper": old}, context_length=3, batch_size=50, seed=0).batch(0)["mujoco/hopper"]
    assert (sub["timesteps"] == np.where(sub["attention_mask"], sub["observations"]["state"][..., 0], 0)).all()


def test_timesteps_are_drawn_uniformly_across_episodes():
    # 1 step and 9 steps: uniform over timesteps draws the short episode 1 time in 10.
    table = _table([hopper_episode(1, rewards=np.array([100.0], np.float32)), hopper_episode(9)])
    windows = WindowSampler({"mujoco/hopper": table}, 1, 5000, seed=1).batch(0)["mujoco/hopper"]
    assert abs((windows["returns_to_go"][:, 0] == 100.0).mean() - 0.1) < 0.015  # binomial sd 0.004


def test_windows_come_only_from_the_chosen_episodes():
    # Three episodes told apart by their single reward; training on the first part of a split.
    table = _table([hopper_episode(4, rewards=np.full(4, r, np.float32)) for r in (1.0, 2.0, 3.0)])
    train, heldout = heldout_split(3, 0.34, seed=0)
    windows = WindowSampler({"mujoco/hopper": table}, 2, 600, seed=0,
                            episodes={"mujoco/hopper": train}).batch(0)["mujoco/hopper"]
    seen = set(np.unique(windows["returns_to_go"][:, -1] / (4 - windows["timesteps"][:, -1])).tolist())
    assert seen == {float(e + 1) for e in train} and not seen & {float(e + 1) for e in heldout}


def test_sampling_is_deterministic_and_differs_per_seed_and_rank():
    table = _table([hopper_episode(T, seed=T) for T in (4, 6, 9)])
    make = lambda **kw: WindowSampler({"mujoco/hopper": table}, 4, 8, **kw)  # noqa: E731
    a, b = make(seed=3).batch(7)["mujoco/hopper"], make(seed=3).batch(7)["mujoco/hopper"]
    assert all(np.array_equal(a[k], b[k]) for k in ("actions", "returns_to_go", "timesteps", "attention_mask"))
    for other in (make(seed=4).batch(7), make(seed=3, rank=1, world_size=2).batch(7), make(seed=3).batch(8)):
        assert not np.array_equal(a["actions"], other["mujoco/hopper"]["actions"])
    # Two processes together see exactly the batches of one process.
    two = [make(seed=3, rank=r, world_size=2).batch(i) for i in range(2) for r in range(2)]
    one = [make(seed=3).batch(i) for i in range(4)]
    assert all(np.array_equal(x["mujoco/hopper"]["actions"], y["mujoco/hopper"]["actions"]) for x, y in zip(two, one))


def test_dataloader_workers_give_the_same_stream():
    table = _table([hopper_episode(T, seed=T) for T in (4, 6, 9)])
    sampler = WindowSampler({"mujoco/hopper": table}, 4, 8, seed=2)
    direct = [sampler.batch(i) for i in range(2, 6)]
    loader = torch.utils.data.DataLoader(WindowDataset(sampler, start=2, stop=6), batch_size=None, num_workers=2)
    streamed = list(loader)  # the stream ends at `stop`, so both workers finish before the loader closes
    assert len(streamed) == len(direct)
    for expected, got in zip(direct, streamed):
        assert np.array_equal(expected["mujoco/hopper"]["actions"], got["mujoco/hopper"]["actions"])
    endless = iter(WindowDataset(sampler, start=2))
    assert all(np.array_equal(expected["mujoco/hopper"]["actions"], next(endless)["mujoco/hopper"]["actions"])
               for expected in direct)
    with pytest.raises(ValueError, match="stop=1 is before start=2"):
        WindowDataset(sampler, start=2, stop=1)


def test_mixture_weights_are_honoured():
    tables = {"mujoco/hopper": _table([hopper_episode(5)]),
              "mujoco/walker2d": _table([make_episode(get_task("mujoco/walker2d"), [{"state": np.zeros(17)}] * 3,
                                                      np.zeros((2, 6)), [1.0, 1.0], True, False, 0)], "mujoco/walker2d")}
    weights = {"mujoco/hopper": 3.0, "mujoco/walker2d": 1.0}
    mixed = WindowSampler(tables, 2, 100, weights=weights, mixed=True, seed=0)
    counts = sum(len(mixed.batch(i).get("mujoco/hopper", {"actions": []})["actions"]) for i in range(50))
    assert abs(counts / 5000 - 0.75) < 0.03  # binomial sd 0.006
    single = WindowSampler(tables, 2, 4, weights=weights, seed=0)
    batches = [single.batch(i) for i in range(400)]
    assert all(len(b) == 1 for b in batches)
    assert abs(sum("mujoco/hopper" in b for b in batches) / 400 - 0.75) < 0.09  # sd 0.022
    assert mixture_probabilities(weights, temperature=2.0) == pytest.approx(
        {"mujoco/hopper": 3 ** 0.5 / (3 ** 0.5 + 1), "mujoco/walker2d": 1 / (3 ** 0.5 + 1)})
    with pytest.raises(ValueError, match="weights name tasks"):
        WindowSampler(tables, 2, 4, weights={"mujoco/hopper": 1.0})


# ------------------------------------------------------------------------------- collation


def test_collation_gives_the_model_batch_contract(tokenizer):
    collectors.collect("babyai/goto-redball", "expert", episodes=3, seed=0)
    collectors.collect("atari/pong", "random", episodes=1, seed=0, max_episode_steps=20)
    tables = {"babyai/goto-redball": load_episodes("babyai/goto-redball", "expert"),
              "mujoco/hopper": _table([hopper_episode(6)]), "atari/pong": load_episodes("atari/pong", "random")}
    sampler = WindowSampler(tables, 4, 12, mixed=True, seed=0)
    batch = WindowCollator(tokenizer)(sampler.batch(0))
    assert set(batch) <= set(tables) and len(batch) >= 2
    for task, sub in batch.items():
        b = sub["attention_mask"].shape[0]
        assert sub["attention_mask"].dtype == torch.bool and sub["attention_mask"].shape == (b, 4)
        assert sub["returns_to_go"].dtype == torch.float32 and sub["timesteps"].dtype == torch.int64
        discrete = get_task(task).action_space.kind == "discrete"
        assert sub["actions"].dtype == (torch.int64 if discrete else torch.float32)
        assert sub["actions"].shape == ((b, 4) if discrete else (b, 4, 3))
        assert all(v.shape[:2] == (b, 4) for v in sub["observations"].values())
    if "atari/pong" in batch:
        assert batch["atari/pong"]["observations"]["patches"].shape[2:] == (49, 144)
