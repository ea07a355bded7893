"""Numeric precision of the model's maths: `fp32`, or `bf16` autocast.

On the CPUs this project runs on (AMX and AVX-512 bf16 units) a bf16 matrix multiply runs at
five to eight times the fp32 rate, so bf16 autocast is the training default; the weights and the
optimiser stay fp32 (autocast casts the inputs of each matrix product, keeps reductions such as
LayerNorm in fp32). docs/performance.md has the measurements, and the learning comparison that
shows bf16 trains as well as fp32.

Training sets it with `training.mixed_precision: bf16 | fp32` (handed to Accelerate, which
calls fp32 "no"); rollouts and evaluation with `fp32 | bf16` (`generalist evaluate --precision`).
"""
from __future__ import annotations

import contextlib

import torch

PRECISIONS = ("fp32", "bf16")


def check_precision(precision: str) -> str:
    """`precision`, refused with a clear error unless it is one of `PRECISIONS`."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision {precision!r} is unknown; expected one of {PRECISIONS}")
    return precision


def autocast(precision: str, device: torch.device | str) -> contextlib.AbstractContextManager:
    """The context that runs the model's maths in `precision` on `device`."""
    check_precision(precision)
    device_type = torch.device(device).type
    return torch.autocast(device_type, dtype=torch.bfloat16, enabled=precision == "bf16")
