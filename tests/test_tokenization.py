"""UnifiedTokenizer on real observations of each domain, its serialisation and its errors."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch
from minigrid.core.constants import COLOR_NAMES
from minigrid.envs.babyai.core.verifier import LOC_NAMES, OBJ_TYPES

from generalist.envs import make_env, make_vec_env
from generalist.tasks import list_tasks
from generalist.tokenization import UNK_ID, MissingNormalizationError, UnifiedTokenizer

TASKS = ["atari/pong", "mujoco/hopper", "babyai/goto-local"]


def _rollout(name: str, steps: int, seed: int = 0) -> list[dict]:
    env = make_env(name, seed=seed)
    obs, _ = env.reset()
    out = [obs]
    for _ in range(steps - 1):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        out.append(obs if not (terminated or truncated) else env.reset()[0])
    env.close()
    return out


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    return np.stack([o["frame"] for o in _rollout("atari/pong", 30)[-6:]]).reshape(2, 3, 84, 84)


@pytest.fixture(scope="module")
def states() -> np.ndarray:
    return np.stack([o["state"] for o in _rollout("mujoco/hopper", 40)])


@pytest.fixture(scope="module")
def grid_batch() -> dict:
    env = make_vec_env("babyai/goto-local", 3, seed=0, vectorization="sync")
    obs, _ = env.reset()
    env.close()
    return obs


def _tokenizer(**kwargs) -> UnifiedTokenizer:
    return UnifiedTokenizer.from_spec(TASKS, **kwargs)


def test_from_spec_reads_unified_json():
    tok = _tokenizer()
    assert (tok.patch_size, tok.entries_per_patch, tok.grid_mode, tok.max_mission_words) == (12, 1, "cell", 32)
    assert tok.vocabulary[:2] == ["<pad>", "<unk>"]
    assert _tokenizer(patch_size=6).patch_size == 6


@pytest.mark.parametrize("p", [6, 12, 42])
def test_atari_patches_are_frame_slices(frames, p):
    out = _tokenizer(patch_size=p).tokenize("atari/pong", {"frame": frames})
    n = 84 // p
    patches = out["patches"]
    assert list(out) == ["patches"] and patches.dtype == torch.float32 and patches.shape == (2, 3, n * n, p * p)
    assert 0.0 <= patches.min() and patches.max() <= 1.0
    for r in range(n):
        for c in range(n):
            expected = frames[1, 2, r * p:(r + 1) * p, c * p:(c + 1) * p].reshape(-1) / 255.0
            np.testing.assert_allclose(patches[1, 2, r * n + c].numpy(), expected, rtol=0, atol=1e-7)
    torch.testing.assert_close(_tokenizer(patch_size=p).tokenize("atari/pong", {"frame": torch.from_numpy(frames)})["patches"], patches)


def test_state_tokens_are_normalised_and_grouped(states):
    tok = _tokenizer()
    tok.fit_normalization("mujoco/hopper", states)
    tokens = tok.tokenize("mujoco/hopper", {"state": states})["state_tokens"]
    assert tokens.dtype == torch.float32 and tokens.shape == (40, 11, 1)
    mean, std = tok.get_normalization("mujoco/hopper")
    np.testing.assert_allclose(mean.numpy(), states.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(tokens[..., 0].mean(0).numpy(), 0.0, atol=1e-5)

    grouped = _tokenizer(entries_per_patch=4)
    grouped.set_normalization("mujoco/hopper", mean, std)
    g = grouped.tokenize("mujoco/hopper", {"state": states.reshape(4, 10, 11)})["state_tokens"]
    assert g.shape == (4, 10, 3, 4)
    torch.testing.assert_close(g.reshape(40, 12)[:, :11], tokens[..., 0])
    assert (g[..., 2, 3] == 0).all()  # the last group is zero-padded
    assert grouped.token_spec("mujoco/hopper") == {"modality": "state", "n_tokens": 3, "token_dim": 4, "state_dim": 11}


def test_std_is_floored():
    tok = _tokenizer()
    tok.set_normalization("mujoco/hopper", np.zeros(11), np.zeros(11))
    assert (tok.get_normalization("mujoco/hopper")[1] == 1e-6).all()
    assert torch.isfinite(tok.tokenize("mujoco/hopper", {"state": np.zeros(11, np.float32)})["state_tokens"]).all()


def test_nan_state_names_task_field_and_index(states):
    tok = _tokenizer()
    tok.fit_normalization("mujoco/hopper", states)
    bad = states.reshape(4, 10, 11).copy()
    bad[1, 3, 2] = np.nan
    with pytest.raises(ValueError, match=r"mujoco/hopper: field 'state' holds nan at index \(1, 3, 2\)"):
        tok.tokenize("mujoco/hopper", {"state": bad})
    with pytest.raises(ValueError, match=r"mujoco/hopper: field 'state' holds inf"):
        tok.fit_normalization("mujoco/hopper", np.full((2, 11), np.inf))


def test_missing_statistics_are_loud(states, tmp_path):
    tok = _tokenizer()
    with pytest.raises(MissingNormalizationError, match="mujoco/hopper"):
        tok.tokenize("mujoco/hopper", {"state": states})
    with pytest.raises(MissingNormalizationError, match="mujoco/hopper"):
        tok.save_pretrained(tmp_path)
    with pytest.raises(MissingNormalizationError, match="mujoco/hopper"):
        UnifiedTokenizer.from_dict(tok.to_dict())
    tok.fit_normalization("mujoco/hopper", states)
    path = tok.save_pretrained(tmp_path)
    config = json.loads(path.read_text())
    del config["normalization"]["mujoco/hopper"]
    path.write_text(json.dumps(config))
    with pytest.raises(MissingNormalizationError, match="mujoco/hopper"):
        UnifiedTokenizer.from_pretrained(tmp_path)


def test_grid_cell_plane_onehot_and_joint_modes(grid_batch):
    cell = _tokenizer().tokenize("babyai/goto-local", grid_batch)
    assert list(cell) == ["cells", "direction", "mission", "mission_mask"]
    image = grid_batch["image"]
    assert cell["cells"].dtype == torch.int64 and cell["cells"].shape == (3, 49, 3)
    np.testing.assert_array_equal(cell["cells"][:, 3 * 7 + 5].numpy(), image[:, 3, 5])
    np.testing.assert_array_equal(cell["direction"].numpy(), grid_batch["direction"])
    assert cell["direction"].dtype == torch.int64 and cell["mission"].shape == cell["mission_mask"].shape == (3, 32)

    tok = _tokenizer(grid_mode="plane")
    plane = tok.tokenize("babyai/goto-local", grid_batch)
    assert list(plane) == ["planes", "direction", "mission", "mission_mask"]
    assert plane["planes"].dtype == torch.float32 and plane["planes"].shape == (3, 3, 49)
    for c in range(3):
        np.testing.assert_array_equal(plane["planes"][:, c].numpy(), image[..., c].reshape(3, 49))
    assert tok.token_spec("babyai/goto-local")["n_grid_tokens"] == 3

    onehot = _tokenizer(grid_mode="onehot")  # the cells' ids, one token per channel for the model
    tokens = onehot.tokenize("babyai/goto-local", grid_batch)
    assert list(tokens) == ["cells", "direction", "mission", "mission_mask"]
    torch.testing.assert_close(tokens["cells"], cell["cells"])
    assert onehot.token_spec("babyai/goto-local")["n_grid_tokens"] == 3

    joint = _tokenizer(grid_mode="joint")  # the cells' ids too, one token for the whole view
    torch.testing.assert_close(joint.tokenize("babyai/goto-local", grid_batch)["cells"], cell["cells"])
    assert joint.token_spec("babyai/goto-local")["n_grid_tokens"] == 1


def test_mission_words_and_mask(grid_batch):
    tok = _tokenizer()
    out = tok.tokenize("babyai/goto-local", grid_batch)
    for i, text in enumerate(grid_batch["mission"]):
        words = text.split()
        n = int(out["mission_mask"][i].sum())
        assert n == len(words) and [tok.vocabulary[j] for j in out["mission"][i, :n]] == words
        assert (out["mission"][i, n:] == 0).all()
    assert not tok.unknown_word_counts
    obs = {"image": grid_batch["image"][0], "direction": 0, "mission": "Go to the red ball, then pick up a key"}
    ids = tok.tokenize("babyai/goto-local", obs)["mission"]
    assert [tok.vocabulary[j] for j in ids if j] == "go to the red ball then pick up a key".split()


def test_nested_missions_match_leading_dims(grid_batch):
    tok = _tokenizer()
    image = np.stack([grid_batch["image"]] * 2)  # [2, 3, 7, 7, 3]
    missions = [list(grid_batch["mission"])] * 2
    out = tok.tokenize("babyai/goto-local", {"image": image, "direction": np.stack([grid_batch["direction"]] * 2), "mission": missions})
    assert out["cells"].shape == (2, 3, 49, 3) and out["mission"].shape == (2, 3, 32)
    single = tok.tokenize("babyai/goto-local", {"image": image[0, 0], "direction": 2, "mission": missions[0][0]})
    assert single["cells"].shape == (49, 3) and single["direction"].shape == () and single["mission"].shape == (32,)
    with pytest.raises(ValueError, match=r"babyai/goto-local: field 'mission' must be strings shaped \[2, 3\]"):
        tok.tokenize("babyai/goto-local", {"image": image, "direction": np.zeros((2, 3), np.int64), "mission": missions[0]})


def test_unknown_words_map_to_unk_and_are_counted(grid_batch):
    tok = _tokenizer()
    obs = {"image": grid_batch["image"][0], "direction": 0, "mission": "go to the magenta ball"}
    for _ in range(2):  # the second call hits the cache and still counts
        ids = tok.tokenize("babyai/goto-local", obs)["mission"]
    assert ids[3] == UNK_ID and tok.unknown_word_counts == {"magenta": 2}


def test_too_long_mission_is_an_error(grid_batch):
    tok = _tokenizer(max_mission_words=4)
    with pytest.raises(ValueError, match=r"field 'mission' has 5 words, more than max_mission_words=4"):
        tok.tokenize("babyai/goto-local", {"image": grid_batch["image"][0], "direction": 0, "mission": "go to the red ball"})


def test_vocabulary_covers_the_grammar_and_every_card():
    tok = _tokenizer()
    grammar = {"go", "to", "pick", "up", "open", "put", "next", "then", "after", "you", "and", "a", "the", "object",
               "in", "front", "of", "behind", "on", "your"}
    assert grammar | set(COLOR_NAMES) | set(OBJ_TYPES) | set(LOC_NAMES) <= set(tok.vocabulary)
    for name in list_tasks("babyai"):
        env = make_env(name)
        missions = {env.reset(seed=seed)[0]["mission"] for seed in range(200)}
        words = [re.findall(r"\w+", m.lower()) for m in missions]
        assert max(map(len, words)) <= tok.max_mission_words, name
        assert set(sum(words, [])) <= set(tok.vocabulary), name


@pytest.mark.parametrize(
    "task, obs, message",
    [
        ("atari/pong", {"frame": np.zeros((84, 84), np.float32)}, r"atari/pong: field 'frame' must be uint8 of shape \[\.\.\., 84, 84\]"),
        ("atari/pong", {"frame": np.zeros((84, 83), np.uint8)}, r"atari/pong: field 'frame' .*got torch.uint8 of shape \[84, 83\]"),
        ("mujoco/hopper", {"state": np.zeros((2, 10), np.float32)}, r"mujoco/hopper: field 'state' must be floating point of shape \[\.\.\., 11\]"),
        ("mujoco/hopper", {"state": np.zeros(11, np.int64)}, r"mujoco/hopper: field 'state' must be floating point"),
        ("babyai/goto-local", {"image": np.zeros((7, 7, 3), np.int64), "direction": 0, "mission": "go"}, r"field 'image' must be uint8 of shape \[\.\.\., 7, 7, 3\]"),
        ("babyai/goto-local", {"image": np.full((7, 7, 3), 11, np.uint8), "direction": 0, "mission": "go"}, r"field 'image' has object id 11"),
        ("babyai/goto-local", {"image": np.zeros((7, 7, 3), np.uint8), "direction": 4, "mission": "go"}, r"field 'direction' must lie in \[0, 4\)"),
        ("babyai/goto-local", {"image": np.zeros((7, 7, 3), np.uint8), "direction": 0.0, "mission": "go"}, r"field 'direction' must be integer"),
        ("babyai/goto-local", {"image": np.zeros((7, 7, 3), np.uint8), "mission": "go"}, r"observations lack field\(s\) \['direction'\]"),
    ],
)
def test_bad_input_names_task_and_field(states, task, obs, message):
    tok = _tokenizer()
    tok.fit_normalization("mujoco/hopper", states)
    with pytest.raises(ValueError, match=message):
        tok.tokenize(task, obs)


def test_unknown_task_and_bad_settings():
    tok = _tokenizer()
    with pytest.raises(KeyError, match="'atari/breakout' is not one of this tokenizer's tasks"):
        tok.tokenize("atari/breakout", {"frame": np.zeros((84, 84), np.uint8)})
    with pytest.raises(ValueError, match="patch_size must be one of"):
        _tokenizer(patch_size=7)
    with pytest.raises(ValueError, match="grid_mode"):
        _tokenizer(grid_mode="pixels")


def test_token_spec_matches_outputs(frames, states, grid_batch):
    tok = _tokenizer()
    tok.fit_normalization("mujoco/hopper", states)
    specs = {t: tok.token_spec(t) for t in TASKS}
    json.dumps(specs)
    assert specs["atari/pong"] == {"modality": "image", "n_tokens": 49, "token_dim": 144, "patch_size": 12}
    assert tuple(tok.tokenize("atari/pong", {"frame": frames})["patches"].shape[-2:]) == (49, 144)
    assert specs["mujoco/hopper"]["n_tokens"] == 11 and specs["mujoco/hopper"]["token_dim"] == 1
    grid = specs["babyai/goto-local"]
    assert grid["n_tokens"] == grid["n_grid_tokens"] + 1 + grid["n_words"] == 49 + 1 + 32
    assert (grid["n_object"], grid["n_color"], grid["n_state"], grid["vocab_size"]) == (11, 6, 3, len(tok.vocabulary))


def test_save_and_load_round_trip(frames, states, grid_batch, tmp_path):
    tok = _tokenizer(patch_size=6, entries_per_patch=2, grid_mode="plane")
    tok.fit_normalization("mujoco/hopper", states)
    tok.save_pretrained(tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["tokenizer_config.json"]  # no temp file left behind
    loaded = UnifiedTokenizer.from_pretrained(tmp_path)
    assert loaded.to_dict() == tok.to_dict() and UnifiedTokenizer.from_dict(tok.to_dict()).to_dict() == tok.to_dict()
    for task, obs in [("atari/pong", {"frame": frames}), ("mujoco/hopper", {"state": states}), ("babyai/goto-local", grid_batch)]:
        a, b = tok.tokenize(task, obs), loaded.tokenize(task, obs)
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
