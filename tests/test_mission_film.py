"""`PDiTConfig.mission_film` (beyond the paper): the BabyAI view modulated by its mission, added
to the integration token (generalist/mission_film.py)."""
from __future__ import annotations

import copy

import pytest
import torch
from transformers import AutoModel

from generalist.factory import build_model
from generalist.mission_film import cell_ids
from generalist.tokenization import trim_unused_words

from conftest import DOMAIN_TASKS, make_tokenizer, task_batch

K = 4
TASK = "babyai/goto-redball"
BLUE, KEY = 22, 18  # ids in tokenizers/babyai_vocab.json


def film_model(tokenizer, variant: str = "pdit", tasks=DOMAIN_TASKS, **overrides):
    return build_model(list(tasks), preset="tiny", tokenizer=tokenizer, variant=variant, context_length=K,
                       mission_film=True, **overrides).eval()


def integration_inputs(model, sub: dict) -> torch.Tensor:
    """The integration token as the first perceiving block receives it, [b, K, Dp]."""
    seen = []
    handle = model.perceiver[0].register_forward_pre_hook(lambda m, args: seen.append(args[0][:, 0]))
    model({TASK: sub}, return_loss=False)
    handle.remove()
    return seen[0].view(sub["actions"].shape[0], K, -1)


@pytest.fixture(scope="module", params=["plane", "cell"])
def grid_tokenizer(request):
    return make_tokenizer(grid_mode=request.param)


def test_the_integration_token_gets_the_films_formula(grid_tokenizer):
    """e_int + FiLM(o) + the first position, FiLM written out from its docstring: per-cell
    features, the GRU's state after the mission's last word, the scale 1 + g and shift b, one flat
    map; the same ids whichever grid coding the tokenizer uses."""
    model = film_model(grid_tokenizer)
    sub = task_batch(grid_tokenizer, TASK, b=2, K=K)
    film = model.observation_embedding.mission_film
    obs = sub["observations"]
    cells = cell_ids(obs)
    raw = torch.as_tensor(task_batch(make_tokenizer(grid_mode="cell"), TASK, b=2, K=K)["observations"]["cells"])
    assert torch.equal(cells, raw)
    h = film.feature_map(torch.relu(film.cell_map(film.object(cells[..., 0]) + film.color(cells[..., 1])
                                                  + film.state(cells[..., 2]))))
    words = model.observation_embedding.words(obs["mission"])
    n_words = int(obs["mission_mask"][0, 0].sum())
    _, state = film.mission(words[0, 0, :n_words][None])
    scale, shift = film.modulation(state[0, 0]).chunk(2)
    expected = film.output(torch.relu((1 + scale) * h[0, 0] + shift).flatten())
    embedding = model.observation_embedding
    got = integration_inputs(model, sub)[0, 0] - embedding.integration - embedding.positions[embedding.position_keys[0]][0]
    torch.testing.assert_close(got, expected)


def test_the_film_reads_the_mission_in_order_and_ignores_its_padding(grid_tokenizer):
    """Another mission (or the same words in another order) changes the integration token; the
    padding slots a batch keeps or trims do not."""
    model = film_model(grid_tokenizer)
    sub = task_batch(grid_tokenizer, TASK, b=2, K=K, trim=False)
    full = integration_inputs(model, sub)
    trimmed = copy.deepcopy(sub)
    trimmed["observations"] = trim_unused_words(trimmed["observations"])
    assert trimmed["observations"]["mission"].shape[-1] < sub["observations"]["mission"].shape[-1]
    torch.testing.assert_close(integration_inputs(model, trimmed), full)
    other = copy.deepcopy(sub)
    mission = other["observations"]["mission"]  # "go to the red ball" -> "go to the blue key"
    mission[..., 3], mission[..., 4] = BLUE, KEY
    assert not torch.allclose(integration_inputs(model, other), full)
    swapped = copy.deepcopy(sub)
    mission = swapped["observations"]["mission"]  # "go to red the ball": the same bag of words
    mission[..., 2], mission[..., 3] = sub["observations"]["mission"][..., 3], sub["observations"]["mission"][..., 2]
    assert not torch.allclose(integration_inputs(model, swapped), full)


def test_film_trains_rolls_out_split_and_round_trips(tokenizer, tmp_path):
    """Every FiLM weight gets a gradient from a mixed batch, the other domains' predictions do
    not depend on it, the perceive / predict split gives the full forward's actions, a later
    observation does not reach earlier actions, and save/load keeps the function."""
    model = film_model(tokenizer).train()
    batch = {name: task_batch(tokenizer, name, b=2, K=K) for name in DOMAIN_TASKS}
    model(batch).loss.backward()
    film = model.observation_embedding.mission_film
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in film.parameters())
    model.eval()
    plain = build_model(list(DOMAIN_TASKS), preset="tiny", tokenizer=tokenizer, context_length=K).eval()
    plain.load_state_dict({k: v for k, v in model.state_dict().items() if "mission_film" not in k})
    others = {name: batch[name] for name in DOMAIN_TASKS if name != TASK}
    for name, prediction in model(others, return_loss=False).predictions.items():
        torch.testing.assert_close(prediction, plain(others, return_loss=False).predictions[name])
    sub = batch[TASK]
    full = model({TASK: sub}, return_loss=False).predictions[TASK]
    perception = model.perceive(TASK, sub["observations"])
    split = model.predict_from_perception(TASK, perception, attention_mask=sub["attention_mask"],
                                          returns_to_go=sub["returns_to_go"], timesteps=sub["timesteps"],
                                          actions=sub["actions"])
    torch.testing.assert_close(split, full)
    later = copy.deepcopy(sub)
    later["observations"]["mission"][:, -1, 3] = BLUE  # the last timestep's mission changes
    changed = model({TASK: later}, return_loss=False).predictions[TASK]
    torch.testing.assert_close(changed[:, :-1], full[:, :-1])
    assert not torch.allclose(changed[:, -1], full[:, -1])
    model.save_pretrained(tmp_path / "ckpt")
    assert "modulated by its mission (beyond the paper: `mission_film`" in (tmp_path / "ckpt" / "README.md").read_text()
    loaded = AutoModel.from_pretrained(tmp_path / "ckpt").eval()
    assert loaded.config.mission_film and loaded.observation_embedding.mission_film is not None
    assert torch.equal(loaded({TASK: sub}, return_loss=False).predictions[TASK], full)


@pytest.mark.parametrize("variant", ["dt", "no_perceiver", "gato"])
def test_film_needs_a_variant_with_an_integration_token(tokenizer, variant):
    with pytest.raises(ValueError, match=f"mission_film=True.*{variant}"):
        film_model(tokenizer, variant)


def test_film_needs_a_babyai_task():
    tasks = ["mujoco/hopper"]
    with pytest.raises(ValueError, match=r"mission_film=True reads BabyAI missions.*mujoco/hopper"):
        film_model(make_tokenizer(tasks), tasks=tasks)
