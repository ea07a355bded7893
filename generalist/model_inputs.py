"""What one PDiT call takes, per task: the typed rows, their checks, and action bounds as tensors.

A model batch is `{task name: sub-batch}` (docs/architecture.md, "Model batch"). Inside the model
every task's share travels as one `TaskRows`: its `TaskEntry` (the typed row of the task table)
beside the tensors of that task, so no method pairs parallel lists of names, indices and rows, and
a call that has only observations (`perceive`) or only decision inputs (`features_from_perception`)
says so instead of wrapping them in a made-up batch.

The checks raise errors that name the task and the field, instead of a shape error deep in the
trunk (docs/bad_input.md).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

if TYPE_CHECKING:  # annotations only: configuration_pdit imports the model, which imports this module
    from .configuration_pdit import TaskEntry
    from .tasks import ActionSpec

BATCH_FIELDS = ("observations", "actions", "returns_to_go", "timesteps", "attention_mask")
#: The optional field of a discrete task's sub-batch: the training targets when they are not the
#: action inputs (the counterfactual windows, generalist.data.counterfactual); IGNORE_INDEX: no loss.
LABELS = "labels"
IGNORE_INDEX = -100


@dataclass(frozen=True)
class TaskRows:
    """One task's rows of a model call, [b, K, ...] each.

    A field the call does not need is None: `perceive` gives observations only, and a decision in
    the `obs` layout with window timesteps (the RL trunk) reads no return, action or episode step.
    """

    task: TaskEntry
    observations: Mapping[str, Tensor] | None = None
    attention_mask: Tensor | None = None
    actions: Tensor | None = None
    returns_to_go: Tensor | None = None
    timesteps: Tensor | None = None
    labels: Tensor | None = None

    @classmethod
    def from_sub_batch(cls, task: TaskEntry, sub: Mapping[str, Any]) -> TaskRows:
        return cls(task, **{field: sub[field] for field in BATCH_FIELDS}, labels=sub.get(LABELS))

    def require(self, field: str) -> Any:
        """The field, or an error naming the task and the field when the call did not give it."""
        value = getattr(self, field)
        if value is None:
            raise ValueError(f"task {self.task.name!r}: this model's layout and timestep encoding read "
                             f"field {field!r}, which was not given")
        return value


def action_bounds(action: ActionSpec, device: torch.device | str = "cpu") -> tuple[Tensor, Tensor]:
    """A continuous task's low and high bounds, [A] each."""
    return (torch.as_tensor(action.low, dtype=torch.float32, device=device),
            torch.as_tensor(action.high, dtype=torch.float32, device=device))


def check_sub_batch(task: TaskEntry, sub: Mapping[str, Any], max_window: int | None) -> None:
    """Refuse a sub-batch the model cannot take: missing fields, shapes, dtypes, action ids or
    bounds, non-finite values; a window longer than `max_window` (None: any length)."""
    name = task.name
    for field in BATCH_FIELDS:
        if field not in sub:
            raise ValueError(f"task {name!r}: the batch lacks field {field!r}")
    mask = sub["attention_mask"]
    if mask.dim() != 2 or mask.dtype != torch.bool:
        raise ValueError(f"task {name!r}: field 'attention_mask' must be a bool tensor [b, K]; "
                         f"got {mask.dtype} {tuple(mask.shape)}")
    if max_window is not None and mask.shape[1] > max_window:
        raise ValueError(f"task {name!r}: window of {mask.shape[1]} timesteps exceeds context_length {max_window}")
    lead = tuple(mask.shape)
    for field in ("returns_to_go", "timesteps"):
        if tuple(sub[field].shape) != lead:
            raise ValueError(f"task {name!r}: field {field!r} has shape {tuple(sub[field].shape)}, expected {lead}")
    if sub["timesteps"].is_floating_point():
        raise ValueError(f"task {name!r}: field 'timesteps' must be an integer tensor")
    _check_actions(task, sub["actions"], mask)
    if LABELS in sub:
        _check_labels(task, sub[LABELS], mask)
    if not torch.isfinite(sub["returns_to_go"].float()).all():
        raise ValueError(f"task {name!r}: field 'returns_to_go' is not finite")
    check_observations(task, sub["observations"], lead)


def _check_actions(task: TaskEntry, actions: Tensor, mask: Tensor) -> None:
    """Only real timesteps are range-checked: left padding may hold any filler."""
    name, action, lead = task.name, task.action, tuple(mask.shape)
    if task.discrete:
        if tuple(actions.shape) != lead or actions.is_floating_point():
            raise ValueError(f"task {name!r}: field 'actions' must be integer ids of shape {lead}; "
                             f"got {actions.dtype} {tuple(actions.shape)}")
        real = actions[mask]
        if real.numel() and (real.min() < 0 or real.max() >= action.n):
            raise ValueError(f"task {name!r}: field 'actions' holds ids outside [0, {action.n}): "
                             f"min {int(real.min())}, max {int(real.max())}")
        return
    if tuple(actions.shape) != lead + (action.dim,) or not actions.is_floating_point():
        raise ValueError(f"task {name!r}: field 'actions' must be float of shape {lead + (action.dim,)}; "
                         f"got {actions.dtype} {tuple(actions.shape)}")
    low, high = action_bounds(action, actions.device)
    real = actions[mask]
    if not torch.isfinite(real).all() or (real < low - 1e-6).any() or (real > high + 1e-6).any():
        raise ValueError(f"task {name!r}: field 'actions' leaves the action bounds "
                         f"[{list(action.low)}, {list(action.high)}] (or is not finite)")


def _check_labels(task: TaskEntry, labels: Tensor, mask: Tensor) -> None:
    """Labels: a discrete task's action ids, or IGNORE_INDEX, on the real timesteps."""
    name, lead = task.name, tuple(mask.shape)
    if not task.discrete:
        raise ValueError(f"task {name!r}: field {LABELS!r} is for discrete tasks; a continuous task's targets are "
                         f"its 'actions'")
    if tuple(labels.shape) != lead or labels.is_floating_point():
        raise ValueError(f"task {name!r}: field {LABELS!r} must be integer ids of shape {lead}; "
                         f"got {labels.dtype} {tuple(labels.shape)}")
    real = labels[mask]
    bad = (real != IGNORE_INDEX) & ((real < 0) | (real >= task.action.n))
    if bad.any():
        raise ValueError(f"task {name!r}: field {LABELS!r} holds {int(real[bad][0])}; expected ids in "
                         f"[0, {task.action.n}) or {IGNORE_INDEX} (no loss)")


def check_observations(task: TaskEntry, obs: Mapping[str, Tensor], lead: tuple[int, ...]) -> None:
    """Refuse tokenized observations of the wrong fields, shapes or dtypes, or holding NaN or inf."""
    name, tokens, lead = task.name, task.token_spec, tuple(lead)
    if tokens["modality"] == "image":
        expected = {"patches": ((tokens["n_tokens"], tokens["token_dim"]), True)}
    elif tokens["modality"] == "state":
        expected = {"state_tokens": ((tokens["n_tokens"], tokens["token_dim"]), True)}
    else:
        grid = {"cells": ((tokens["plane_dim"], 3), False)} if tokens["grid_mode"] != "plane" else \
            {"planes": ((tokens["n_grid_tokens"], tokens["plane_dim"]), True)}
        # The word slots may be trimmed (tokenization.trim_unused_words), never widened.
        words = obs.get("mission", torch.empty(0)).shape[-1:]
        if not words or words[0] > tokens["n_words"]:
            words = (tokens["n_words"],)
        expected = {**grid, "direction": ((), False), "mission": (words, False), "mission_mask": (words, None)}
    for field, (shape, floating) in expected.items():
        if field not in obs:
            raise ValueError(f"task {name!r}: observations lack field {field!r} "
                             f"(a {tokens['modality']} task expects {sorted(expected)})")
        value = obs[field]
        if tuple(value.shape) != lead + shape:
            raise ValueError(f"task {name!r}: observation field {field!r} has shape {tuple(value.shape)}, "
                             f"expected {lead + shape}")
        if floating is not None and value.is_floating_point() != floating:
            raise ValueError(f"task {name!r}: observation field {field!r} has dtype {value.dtype}, "
                             f"expected {'a float' if floating else 'an integer'} tensor")
        if floating and not torch.isfinite(value).all():
            raise ValueError(f"task {name!r}: observation field {field!r} holds NaN or inf")
