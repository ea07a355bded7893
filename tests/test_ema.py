"""The weight average (`training.ema_decay`): its maths, its file, and a training run that saves it
and resumes it exactly."""
from __future__ import annotations

import json
import shutil

import pytest
import torch
from safetensors.torch import load_file
from test_training import recipe_overrides

from generalist.ema import EMA_FILE, WeightEMA
from generalist.errors import InvalidValueError, MissingFileError
from generalist.recipes import load_recipe, recipe_changes
from generalist.training import train


def _linear(value: float) -> torch.nn.Linear:
    layer = torch.nn.Linear(2, 1)
    with torch.no_grad():
        layer.weight.fill_(value)
        layer.bias.fill_(value)
    return layer


def test_the_average_follows_the_warmed_up_decay_step_by_step():
    layer = _linear(0.0)
    ema = WeightEMA(layer, decay=0.5)
    expected = 0.0
    for step, value in enumerate([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]):
        with torch.no_grad():
            layer.weight.fill_(value)
        decay = min(0.5, (1 + step) / (10 + step))  # 0.1, 0.18, ... 0.47, then the 0.5 ceiling
        expected = decay * expected + (1 - decay) * value
        ema.update(layer)
        assert ema.shadow["weight"][0, 0].item() == pytest.approx(expected, rel=1e-6)
    assert ema.shadow["bias"].item() == pytest.approx(0.0)  # a weight that never moved stays put
    assert ema.updates == 10 and ema.current_decay() == 0.5


def test_applied_swaps_the_average_in_and_gives_the_weights_back_bit_for_bit():
    layer = _linear(0.0)
    ema = WeightEMA(layer, decay=0.5)
    own = torch.tensor([[0.123456789, -2.5]])
    with torch.no_grad():
        layer.weight.copy_(own)
    with ema.applied(layer) as model:
        assert torch.equal(model.weight, torch.zeros(1, 2))
    assert torch.equal(layer.weight, own)
    with pytest.raises(RuntimeError, match="inside"), ema.applied(layer):
        raise RuntimeError("inside")
    assert torch.equal(layer.weight, own)  # restored even when the block fails


def test_the_saved_average_loads_back_and_a_foreign_one_is_refused(tmp_path):
    layer = _linear(1.0)
    ema = WeightEMA(layer, decay=0.99)
    for _ in range(3):
        ema.update(_linear(2.0))
    ema.save(tmp_path / EMA_FILE)
    again = WeightEMA(_linear(0.0), decay=0.99)
    again.load(tmp_path / EMA_FILE)
    assert again.updates == 3 and all(torch.equal(again.shadow[k], ema.shadow[k]) for k in ema.shadow)

    with pytest.raises(MissingFileError, match="no weight average"):
        again.load(tmp_path / "absent.safetensors")
    WeightEMA(torch.nn.Linear(3, 1), decay=0.99).save(tmp_path / "wider.safetensors")
    with pytest.raises(InvalidValueError, match="shape"):
        again.load(tmp_path / "wider.safetensors")
    with pytest.raises(InvalidValueError, match="not the model's"):
        WeightEMA(torch.nn.Sequential(torch.nn.Linear(2, 1)), decay=0.99).load(tmp_path / EMA_FILE)
    with pytest.raises(InvalidValueError, match="training.ema_decay"):
        WeightEMA(layer, decay=1.0)


def test_the_recipe_checks_the_decay_and_an_older_run_without_the_key_is_unchanged():
    assert load_recipe("quickstart", ["training.ema_decay=0.99"])["training"]["ema_decay"] == 0.99
    with pytest.raises(ValueError, match="training.ema_decay"):
        load_recipe("quickstart", ["training.ema_decay=1.0"])
    recipe = load_recipe("quickstart")
    older = json.loads(json.dumps(recipe))
    del older["training"]["ema_decay"]  # a run started before the setting existed
    assert recipe_changes(older, recipe) == {}
    assert recipe_changes(older, load_recipe("quickstart", ["training.ema_decay=0.9"])) == \
        {"training.ema_decay": (0.0, 0.9)}


@pytest.mark.slow
def test_a_run_saves_the_average_and_a_resumed_run_ends_with_the_same_one(home, tmp_path):
    steps, overrides = 8, {"training.ema_decay": 0.8}
    out = tmp_path / "run"
    final = train(load_recipe("quickstart", recipe_overrides(out, steps, **overrides)))
    last = out / "checkpoints" / f"step-{steps:08d}"
    saved, average = load_file(str(final / "model.safetensors")), load_file(str(last / EMA_FILE))
    assert saved.keys() <= average.keys()
    assert all(torch.equal(saved[k], average[k]) for k in saved)  # the released weights are the average's
    raw = load_file(str(last / "accelerate" / "model.safetensors"))
    assert any(not torch.equal(saved[k], raw[k]) for k in saved if k in raw)  # not the last step's

    # resume from the step-4 checkpoint: the average must continue, not restart
    shutil.rmtree(last)
    shutil.rmtree(final)
    train(load_recipe("quickstart", recipe_overrides(out, steps, **overrides)))
    resumed = load_file(str(final / "model.safetensors"))
    assert all(torch.equal(resumed[k], saved[k]) for k in saved)
