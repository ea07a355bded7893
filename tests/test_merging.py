"""Weight merging (generalist.merging): the merged weights, the function at the ends of the line,
the saved checkpoint, and the refusals for models of different networks or tokenizers."""
from __future__ import annotations

import json

import pytest
import torch

from generalist import PDiTForMultiTask
from generalist.cli import main as cli_main
from generalist.errors import InvalidValueError
from generalist.factory import build_model
from generalist.merging import merge_models

from conftest import make_tokenizer, task_batch

TASKS = ["babyai/goto-redball", "mujoco/hopper"]


@pytest.fixture(scope="module")
def tokenizer():
    return make_tokenizer(TASKS)


def _model(tokenizer, seed: int, **overrides) -> PDiTForMultiTask:
    torch.manual_seed(seed)
    return build_model(TASKS, preset="tiny", tokenizer=tokenizer, dropout=0.0, **overrides).eval()


def _predictions(model: PDiTForMultiTask, batch: dict) -> dict[str, torch.Tensor]:
    with torch.no_grad():
        return model(batch, return_loss=False).predictions


def test_the_merged_weights_are_the_weighted_sum_and_the_inputs_are_unchanged(tokenizer) -> None:
    a, b = _model(tokenizer, 0), _model(tokenizer, 1)
    before = {k: v.clone() for k, v in a.state_dict().items()}
    merged = merge_models([a, b], [0.25, 0.75])
    for key, value in merged.state_dict().items():
        assert torch.allclose(value, 0.25 * a.state_dict()[key] + 0.75 * b.state_dict()[key], atol=1e-6), key
    assert all(torch.equal(v, a.state_dict()[k]) for k, v in before.items())
    assert merged.tokenizer.to_dict() == a.tokenizer.to_dict()
    uniform = merge_models([a, b])
    assert torch.allclose(next(iter(uniform.state_dict().values())),
                          0.5 * (next(iter(a.state_dict().values())) + next(iter(b.state_dict().values()))))


def test_a_merge_with_all_weight_on_one_model_acts_as_that_model(tokenizer) -> None:
    a, b = _model(tokenizer, 0), _model(tokenizer, 1)
    batch = {task: task_batch(tokenizer, task) for task in TASKS}
    for weights, same in (([1.0, 0.0], a), ([0.0, 1.0], b)):
        merged = merge_models([a, b], weights).eval()
        for task, out in _predictions(merged, batch).items():
            assert torch.allclose(out, _predictions(same, batch)[task], atol=1e-5), (weights, task)
    middle = _predictions(merge_models([a, b]).eval(), batch)
    assert not torch.allclose(middle["mujoco/hopper"], _predictions(a, batch)["mujoco/hopper"])


def test_merge_refuses_another_network_another_tokenizer_and_bad_weights(tokenizer) -> None:
    a = _model(tokenizer, 0)
    with pytest.raises(InvalidValueError, match="another network.*observation_shortcut"):
        merge_models([a, _model(tokenizer, 1, observation_shortcut=True)], names=["a", "b"])
    other = make_tokenizer(TASKS)
    other.set_normalization("mujoco/hopper", torch.zeros(11), torch.full((11,), 2.0))
    with pytest.raises(InvalidValueError, match="another tokenizer"):
        merge_models([a, _model(other, 1)], names=["a", "b"])
    b = _model(tokenizer, 1)
    with pytest.raises(InvalidValueError, match="sum to 1"):
        merge_models([a, b], [0.5, 0.6])
    with pytest.raises(InvalidValueError, match="at least 0"):
        merge_models([a, b], [1.5, -0.5])
    with pytest.raises(InvalidValueError, match="one weight per model"):
        merge_models([a, b], [1.0])
    with pytest.raises(InvalidValueError, match="at least two models"):
        merge_models([a])


def test_the_merge_command_writes_a_loadable_checkpoint_with_its_sources(tokenizer, tmp_path, capsys) -> None:
    a, b = _model(tokenizer, 0), _model(tokenizer, 1)
    a.save_pretrained(tmp_path / "a")
    b.save_pretrained(tmp_path / "b")
    out = tmp_path / "merged"
    argv = ["merge", "--model", str(tmp_path / "a"), str(tmp_path / "b"), "--weights", "0.5", "0.5", "--out", str(out)]
    assert cli_main(argv) == 0
    loaded = PDiTForMultiTask.from_pretrained(out).eval()
    expected = merge_models([a, b])
    assert all(torch.allclose(v, expected.state_dict()[k]) for k, v in loaded.state_dict().items())
    sources = json.loads((out / "merge.json").read_text())["sources"]
    assert [s["weight"] for s in sources] == [0.5, 0.5] and all(len(s["model.safetensors sha256"]) == 64 for s in sources)
    assert cli_main(argv) == 2  # the directory exists now: refused, nothing overwritten
    assert "exists" in capsys.readouterr().err
