"""Weight-space merging of checkpoints of one network: WiSE-FT and uniform model soups.

A fine-tune trades tasks against each other: sampling Walker2d three times as often lifts it and
costs Hopper (docs/generalist.md). Interpolating the weights of the start model and its fine-tune
(WiSE-FT, Wortsman et al., CVPR 2022), or averaging several fine-tunes of one start (a uniform
model soup, Wortsman et al., ICML 2022), can keep most of each one's gains: models fine-tuned
from one start stay in one basin of the loss, where the line between them stays low.

A merge is defined only for checkpoints of one network: the same config (every model setting
and the task set) and the same tokenizer, normalisation statistics included. Anything else is
refused, naming what differs. The merged model is a convex combination of the weights
(non-negative weights summing to 1); integer buffers must agree and are kept.

    generalist merge --model pretrained/generalist-small runs/<fine-tune>/model --weights 0.5 0.5 --out merged
"""
from __future__ import annotations

import argparse
import copy
import json
import math
from collections.abc import Sequence
from pathlib import Path

import torch

from .errors import InvalidValueError
from .io import atomic_write_text
from .modeling_pdit import PDiTForMultiTask

# config.json keys that record how a checkpoint was written, not the network it holds
_WRITER_KEYS = frozenset({"transformers_version", "dtype", "torch_dtype", "_name_or_path"})


def _network(model: PDiTForMultiTask) -> dict:
    return {k: v for k, v in model.config.to_dict().items() if k not in _WRITER_KEYS}


def _differing_keys(a: dict, b: dict) -> str:
    keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    return ", ".join(keys[:5])


def check_mergeable(models: Sequence[PDiTForMultiTask], names: Sequence[str]) -> None:
    """Refuse models that are not checkpoints of one network with one tokenizer."""
    first, first_name = models[0], names[0]
    for model, name in zip(models[1:], names[1:]):
        if (theirs := _network(model)) != (mine := _network(first)):
            raise InvalidValueError(f"merge: {name!r} is another network than {first_name!r} (config keys that "
                                    f"differ: {_differing_keys(mine, theirs)}); only checkpoints of one network merge")
        if first.tokenizer is None or model.tokenizer is None:
            raise InvalidValueError(f"merge: {name if model.tokenizer is None else first_name!r} has no tokenizer; "
                                    "a merged model needs the one tokenizer its inputs were trained through")
        if (theirs := model.tokenizer.to_dict()) != (mine := first.tokenizer.to_dict()):
            raise InvalidValueError(f"merge: {name!r} has another tokenizer than {first_name!r} (keys that differ: "
                                    f"{_differing_keys(mine, theirs)}; normalisation statistics count): its "
                                    "weights were trained on other inputs")


def check_weights(weights: Sequence[float] | None, count: int) -> list[float]:
    """The merge's weights: one per model, each at least 0, summing to 1 (a convex combination);
    uniform when `weights` is None."""
    weights = [1.0 / count] * count if weights is None else [float(w) for w in weights]
    if len(weights) != count:
        raise InvalidValueError(f"merge: {len(weights)} weights for {count} models; give one weight per model")
    if any(not math.isfinite(w) or w < 0 for w in weights):
        raise InvalidValueError(f"merge: weights must be finite and at least 0, got {weights}")
    if abs(sum(weights) - 1.0) > 1e-6:
        raise InvalidValueError(f"merge: weights must sum to 1 (a convex combination of the weights), got "
                                f"{weights} (sum {sum(weights):.6g})")
    return weights


def merge_models(models: Sequence[PDiTForMultiTask], weights: Sequence[float] | None = None,
                 names: Sequence[str] | None = None) -> PDiTForMultiTask:
    """A new model whose floating-point weights are sum_i weights[i] * models[i] (uniform when
    `weights` is None), with the first model's config and tokenizer; the inputs are unchanged."""
    if len(models) < 2:
        raise InvalidValueError(f"merge: needs at least two models, got {len(models)}")
    names = list(names) if names is not None else [f"model {i}" for i in range(len(models))]
    weights = check_weights(weights, len(models))
    check_mergeable(models, names)
    states = [m.state_dict() for m in models]
    merged = {}
    for key, first in states[0].items():
        if first.is_floating_point():
            total = sum(w * s[key].double() for w, s in zip(weights, states))
            merged[key] = total.to(first.dtype)
        elif all(torch.equal(first, s[key]) for s in states[1:]):
            merged[key] = first
        else:
            raise InvalidValueError(f"merge: the integer buffer {key!r} differs between the models; it cannot be averaged")
    result = copy.deepcopy(models[0])
    result.load_state_dict(merged)
    return result


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="generalist merge", description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", nargs="+", required=True, help="two or more checkpoint directories of one network")
    parser.add_argument("--weights", nargs="+", type=float, default=None,
                        help="one per model, at least 0, summing to 1 (default: uniform)")
    parser.add_argument("--out", required=True, help="the new checkpoint directory (must not exist)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from .evaluation.harness import weights_digest
    from .factory import load_model, model_location

    args = build_parser().parse_args(argv)
    out = Path(args.out)
    if out.exists():
        raise InvalidValueError(f"merge: --out {str(out)!r} exists; give a new directory (nothing is overwritten)")
    weights = check_weights(args.weights, len(args.model))
    models = [load_model(path, device="cpu") for path in args.model]
    merged = merge_models(models, weights, names=args.model)
    merged.save_pretrained(out)
    sources = [{"model": path, "weight": w, "model.safetensors sha256": weights_digest(model_location(path))}
               for path, w in zip(args.model, weights)]
    atomic_write_text(out / "merge.json", json.dumps({"method": "weighted average of the weights", "sources": sources},
                                                     indent=2) + "\n")
    print(f"merged {len(models)} models into {out}: weights {weights}")
    return 0
