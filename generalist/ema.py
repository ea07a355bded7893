"""An exponential moving average of a model's weights (`training.ema_decay`): when it is on, the
weights a run saves, evaluates and releases.

Why: on Hopper `medium-replay` a training seed's score moves with where the last optimiser steps
leave the weights (docs/generalist.md, the tail-average probe: averaging two checkpoints 500 steps
apart changes a seed's score, correlation 0.45 with its last checkpoint's). An average over the
last few hundred steps is one model that does not hang on any one step.

The decay warms up as min(decay, (1 + n) / (10 + n)) after n updates (the `num_updates` form of
TensorFlow's ExponentialMovingAverage), so a short run's average is not dominated by the random
initial weights. The average is kept in fp32 beside the parameters, saved as `ema.safetensors`
(with its update count) in every checkpoint and loaded on resume, so a resumed run continues the
same average as an uninterrupted one.
"""
from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from .errors import InvalidValueError, MissingFileError

EMA_FILE = "ema.safetensors"


class WeightEMA:
    """The running average of every parameter of one model, updated after each optimiser step."""

    def __init__(self, model: torch.nn.Module, decay: float) -> None:
        if not 0.0 < decay < 1.0:
            raise InvalidValueError(f"training.ema_decay: expected a decay in (0, 1), got {decay!r}")
        self.decay = decay
        self.updates = 0
        self.shadow = {name: p.detach().float().clone() for name, p in model.named_parameters()}

    def current_decay(self) -> float:
        """The decay of the next update: the warm-up's (1 + n) / (10 + n) until it reaches `decay`."""
        return min(self.decay, (1 + self.updates) / (10 + self.updates))

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        """shadow <- d * shadow + (1 - d) * weights, for the model's weights after an optimiser step."""
        weight = 1.0 - self.current_decay()
        for name, parameter in model.named_parameters():
            self.shadow[name].lerp_(parameter.detach().float(), weight)
        self.updates += 1

    @contextmanager
    def applied(self, model: torch.nn.Module) -> Iterator[torch.nn.Module]:
        """The model holding the average inside the block (to save or evaluate it), its own weights
        back afterwards, bit for bit, so training continues from them."""
        own = {name: p.detach().clone() for name, p in model.named_parameters()}
        with torch.no_grad():
            for name, parameter in model.named_parameters():
                parameter.copy_(self.shadow[name])
        try:
            yield model
        finally:
            with torch.no_grad():
                for name, parameter in model.named_parameters():
                    parameter.copy_(own[name])

    def save(self, path: Path) -> None:
        """The average and its update count, as safetensors."""
        save_file(self.shadow, str(path), metadata={"updates": str(self.updates), "decay": repr(self.decay)})

    def load(self, path: Path) -> None:
        """Continue the average saved at `path` (a checkpoint's `ema.safetensors`)."""
        if not path.is_file():
            raise MissingFileError(f"{path}: no weight average in this checkpoint, but training.ema_decay is "
                                   f"{self.decay}; a run keeps one in every checkpoint when the decay is set")
        with safe_open(str(path), framework="pt") as handle:
            names, metadata = set(handle.keys()), handle.metadata() or {}
            if names != set(self.shadow):
                raise InvalidValueError(f"{path}: the weight average's parameters ({len(names)}) are not the "
                                        f"model's ({len(self.shadow)}); expected the same network")
            shadow = {name: handle.get_tensor(name) for name in names}
        if "updates" not in metadata:
            raise InvalidValueError(f"{path}: no 'updates' count in the metadata; expected one written by WeightEMA")
        for name, tensor in shadow.items():
            if tensor.shape != self.shadow[name].shape:
                raise InvalidValueError(f"{path}: parameter {name} has shape {tuple(tensor.shape)}, the model's "
                                        f"{tuple(self.shadow[name].shape)}")
        self.shadow, self.updates = shadow, int(metadata["updates"])
