"""Numeric precision of the model's maths: `fp32`, or `bf16` autocast.

On a CPU with bf16 matrix units (AMX, or AVX-512 bf16) a bf16 matrix multiply runs at five to
eight times the fp32 rate, so there bf16 autocast is the training default; the weights and the
optimiser stay fp32 (autocast casts the inputs of each matrix product, keeps reductions such as
LayerNorm in fp32). docs/performance.md has the measurements, and the learning comparison that
shows bf16 trains as well as fp32. On a CPU without them (AVX2 only) torch emulates bf16 and a
matrix multiply runs at under 1% of the fp32 rate (measured: 1 against 152 GFLOP/s on an AVX2
EPYC), so the default, `auto`, resolves to fp32 there: `resolve_mixed_precision`.

Training sets it with `training.mixed_precision: auto | bf16 | fp32` (handed to Accelerate, which
calls fp32 "no"); rollouts and evaluation with `fp32 | bf16` (`generalist evaluate --precision`).
"""
from __future__ import annotations

import contextlib
import platform

import torch

PRECISIONS = ("fp32", "bf16")


def check_precision(precision: str) -> str:
    """`precision`, refused with a clear error unless it is one of `PRECISIONS`."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision {precision!r} is unknown; expected one of {PRECISIONS}")
    return precision


def native_bf16(device: torch.device | str) -> bool:
    """Whether `device` multiplies bf16 matrices in hardware: a CUDA device that supports bf16, or
    a CPU with AMX bf16 tiles or AVX-512 bf16 instructions (torch's own CPU feature probe)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        capabilities = torch.cpu.get_capabilities()
        return bool(capabilities.get("amx_bf16") or capabilities.get("avx512_bf16"))
    return False


def cpu_name() -> str:
    """The CPU's model name (torch's feature probe; the platform's name where it has none), recorded
    beside results because bf16's speed, and so the `auto` precision, depend on it."""
    return torch.cpu.get_capabilities().get("cpu_name") or platform.processor() or platform.machine()


def resolve_mixed_precision(setting: str, device: torch.device | str) -> str:
    """`training.mixed_precision` as trained, by one name: `auto` becomes `bf16` where `device` has
    bf16 matrix units (`native_bf16`) and `fp32` elsewhere; `no` (Accelerate's name) is `fp32`;
    any other value is kept as written."""
    if setting == "auto":
        return "bf16" if native_bf16(device) else "fp32"
    return "fp32" if setting == "no" else setting


def autocast(precision: str, device: torch.device | str) -> contextlib.AbstractContextManager:
    """The context that runs the model's maths in `precision` on `device`."""
    check_precision(precision)
    device_type = torch.device(device).type
    return torch.autocast(device_type, dtype=torch.bfloat16, enabled=precision == "bf16")
