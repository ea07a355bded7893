"""Inverted dropout with a cheaper random mask than torch's, for the residual branches.

`F.dropout` on this CPU draws one Bernoulli sample per element (`aten::bernoulli_`, 12-14% of a
bf16 training step at the `small` and `paper` presets; docs/performance.md). Here one 64-bit random
word yields four 16-bit uniforms, each compared with the drop threshold, so the mask costs a
quarter of the generator calls. The drop probability is `p` rounded to a multiple of 1/65536
(0.1 becomes 0.100006) and the kept values are scaled by the reciprocal of the exact keep
probability, so the output's expectation is the input, as with `F.dropout`. The mask is kept as
booleans for the backward pass (one byte per element, as torch keeps it).
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

_LEVELS = 1 << 16  # 16-bit uniforms


class _MaskedScale(torch.autograd.Function):
    """`x * keep * scale`, saving the boolean mask (not a scaled float copy) for the backward."""

    @staticmethod
    def forward(ctx, x: Tensor, keep: Tensor, scale: float) -> Tensor:  # type: ignore[override]
        ctx.save_for_backward(keep)
        ctx.scale = scale
        return (x * keep).mul_(scale)

    @staticmethod
    def backward(ctx, grad: Tensor) -> tuple[Tensor, None, None]:  # type: ignore[override]
        (keep,) = ctx.saved_tensors
        return (grad * keep).mul_(ctx.scale), None, None


def keep_mask(shape: torch.Size, p: float, device: torch.device) -> tuple[Tensor, float]:
    """A boolean mask of `shape`, each element False with probability round(p * 65536) / 65536,
    and the scale 1 / P(True) that keeps the expectation."""
    dropped = round(p * _LEVELS)
    n = shape.numel()
    words = torch.empty((n + 3) // 4, dtype=torch.int64, device=device).random_(-(1 << 63), None)
    uniforms = words.view(torch.int16)[:n].view(shape)  # each uniform over [-32768, 32767]
    return uniforms >= dropped - _LEVELS // 2, _LEVELS / (_LEVELS - dropped)


def _check_probability(p: float) -> None:
    if not 0.0 <= p < 1.0:
        raise ValueError(f"dropout probability must be in [0, 1), got {p}")


def dropout(x: Tensor, p: float, training: bool = True) -> Tensor:
    """Inverted dropout of `x` (the identity when not training or p == 0)."""
    _check_probability(p)
    if not training or p == 0.0:
        return x
    keep, scale = keep_mask(x.shape, p, x.device)
    return _MaskedScale.apply(x, keep, scale)


class Dropout(nn.Module):
    """`nn.Dropout`'s interface (and checkpoint layout: no parameters) with the cheaper mask."""

    def __init__(self, p: float = 0.5) -> None:
        super().__init__()
        _check_probability(p)
        self.p = p

    def forward(self, x: Tensor) -> Tensor:
        return dropout(x, self.p, self.training)

    def extra_repr(self) -> str:
        return f"p={self.p}"
