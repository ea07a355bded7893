"""What the pictures show, as arrays: attention weights of the real forward pass, saliency of the
chosen action, and per-token values laid out in the observation's shape. No matplotlib here."""
from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from minigrid.core.constants import IDX_TO_COLOR, IDX_TO_OBJECT
from torch import Tensor, nn

from .. import modeling_pdit
from ..modeling_pdit import PDiTForMultiTask, frames_from_patches
from ..tokenization import FRAME_SIZE, POOLED_GRID_TOKENS

DIRECTIONS = ("right", "down", "left", "up")  # minigrid's agent direction ids
_CELL_CODES = {"wall": "W", "floor": "F", "door": "D", "key": "K", "ball": "B", "box": "X", "goal": "G",
               "lava": "L", "agent": "A", "unseen": "·"}
_TEXT_COLOURS = {"yellow": "gold", "grey": "lightgrey"}


@dataclass(frozen=True)
class ObservationMap:
    """Values laid out like the observation, with any leading dims.

    grid: [..., H, W], rows top to bottom: an Atari frame's 7x7 patches (attention) or its 84x84
        pixels (saliency); BabyAI's 7x7 view as it is drawn (row y, column x, the agent at the
        bottom centre facing up). None for MuJoCo.
    strip: [..., M], the named tokens: MuJoCo's state entries; BabyAI's direction and mission
        words (after the three planes in plane mode). None for Atari.
    """

    grid: np.ndarray | None
    strip: np.ndarray | None

    def __getitem__(self, index: Any) -> ObservationMap:
        return ObservationMap(None if self.grid is None else self.grid[index],
                              None if self.strip is None else self.strip[index])


class ObservationView:
    """What one task's observation tokens look like, for laying values out and drawing under them.

    Built from the tokenized sub-batch (frames are rebuilt from the patches, BabyAI cells read
    from the ids), so a picture shows exactly what the model was given.
    """

    def __init__(self, model: PDiTForMultiTask, task: str, sub: dict[str, Any]) -> None:
        self.task = task
        self.token_spec = model.task_entry(task).token_spec
        self.modality = self.token_spec["modality"]
        self.card = model.tokenizer.tasks[task]
        self.vocabulary = model.tokenizer.vocabulary
        self.observations = {k: v.detach().cpu() for k, v in sub["observations"].items()}
        self.valid = sub["attention_mask"].cpu().numpy()
        self.timesteps = sub["timesteps"].cpu().numpy()
        self.frames = frames_from_patches(self.observations["patches"]).numpy() if self.modality == "image" else None

    @property
    def has_grid(self) -> bool:
        return self.modality == "image" or (self.modality == "grid" and self.token_spec["grid_mode"] == "cell")

    @property
    def has_strip(self) -> bool:
        return self.modality != "image"

    def split(self, values: np.ndarray) -> ObservationMap:
        """Per-token values [..., N] (N observation tokens, no integration token) laid out."""
        if self.modality == "image":
            side = math.isqrt(values.shape[-1])
            return ObservationMap(values.reshape(values.shape[:-1] + (side, side)), None)
        if self.modality == "state":  # every entry shows the value of the token that holds it
            entries = np.repeat(values, self.token_spec["token_dim"], axis=-1)[..., : self.token_spec["state_dim"]]
            return ObservationMap(None, entries)
        if self.token_spec["grid_mode"] in POOLED_GRID_TOKENS:
            return ObservationMap(None, values)
        n = self.token_spec["n_grid_tokens"]
        side = math.isqrt(n)
        grid = values[..., :n].reshape(values.shape[:-1] + (side, side)).swapaxes(-1, -2)  # [x, y] -> rows y
        return ObservationMap(grid, values[..., n:])

    def strip_labels(self, b: int, k: int, length: int) -> list[str]:
        """Names of the `length` strip tokens of window b, timestep k."""
        if self.modality == "state":
            entries = self.card.observation.get("entries")
            return list(entries) if entries else [f"s{i}" for i in range(self.token_spec["state_dim"])]
        planes = list(POOLED_GRID_TOKENS.get(self.token_spec["grid_mode"], ()))
        direction = DIRECTIONS[int(self.observations["direction"][b, k])]
        n_words = length - len(planes) - 1
        words = [self.vocabulary[int(i)] for i in self.observations["mission"][b, k, :n_words]]
        return planes + [f"dir: {direction}"] + words

    def cell_codes(self, b: int, k: int) -> Iterator[tuple[int, int, str, str]]:
        """(x, y, letter, colour) of every non-empty cell of BabyAI's view at window b, timestep k."""
        cells = self.observations["cells"][b, k].numpy()
        side = math.isqrt(len(cells))
        for index, (obj, colour, _) in enumerate(cells):
            code = _CELL_CODES.get(IDX_TO_OBJECT[int(obj)])
            if code:
                name = IDX_TO_COLOR[int(colour)]
                yield index // side, index % side, code, _TEXT_COLOURS.get(name, name)


# --------------------------------------------------------------------------------------------
# Attention, from forward(output_attentions=True)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AttentionMaps:
    """Attention weights of one task's sub-batch [b windows of K timesteps].

    integration: [L, b, K, H, 1+N]: at each layer, the row of timestep k's integration token in
        its perceiving sequence (key 0 is the token itself, keys 1..N the observation tokens).
        For `no_decider` (all K observations perceived as one sequence) the row's block over
        timestep k's own tokens (the rest of its weight is on earlier timesteps). None for the
        variants without a perceiver (`no_perceiver`, `dt`, `gato`).
    decider: [L, b, H, S, S] the deciding blocks' weights (query rows, key columns); None for
        `no_decider`.
    slots: the kind of each of the S deciding slots (keys of drawing.SLOT_STYLE), timestep-major.
    """

    integration: np.ndarray | None
    decider: np.ndarray | None
    slots: list[str]


def attention_maps(model: PDiTForMultiTask, task: str, sub: dict[str, Any]) -> AttentionMaps:
    """The attention weights of the real forward pass over one task's sub-batch."""
    with torch.no_grad():
        out = model({task: sub}, output_attentions=True, return_loss=False)
    b, K = sub["attention_mask"].shape
    integration = decider = None
    if out.perceiver_attentions:
        stacked = model.config.variant_record.sequence == "stacked_window"
        integration = np.stack([_integration_rows(w, b, K, stacked).cpu().numpy() for w in out.perceiver_attentions])
    slots: list[str] = []
    if out.decider_attentions:
        decider = np.stack([w.cpu().numpy() for w in out.decider_attentions])
        slots = decider_slots(model, decider.shape[-1] // K) * K
    return AttentionMaps(integration, decider, slots)


def _integration_rows(weights: Tensor, b: int, K: int, stacked: bool) -> Tensor:
    """[b, K, H, T] from one layer's perceiver weights (T = 1 + N tokens per timestep)."""
    if not stacked:  # [b*K, H, T, T], one sequence per timestep
        return weights[:, :, 0].reshape(b, K, weights.shape[1], -1)
    T = weights.shape[-1] // K  # [b, H, K*T, K*T], timestep k's integration token is row k*T
    per_step = weights.view(b, weights.shape[1], K, T, K, T)[:, :, :, 0]  # [b, H, K, K, T]
    return torch.diagonal(per_step, dim1=2, dim2=3).permute(0, 3, 1, 2)


def decider_slots(model: PDiTForMultiTask, per_step: int) -> list[str]:
    """The kinds of the `per_step` deciding slots of one timestep.

    `gato` spells out every observation token: [R] o_1 .. o_N e_int [a], the action read out at
    e_int; the others have one slot per kind, in the model's layout.
    """
    kinds = modeling_pdit.DECIDER_SLOTS[model.config.layout]
    if model.config.variant_record.sequence != "one_sequence":
        return list(kinds)
    rtg, act = ["rtg"] * ("rtg" in kinds), ["act"] * ("act" in kinds)
    return rtg + ["token"] * (per_step - len(rtg) - len(act) - 1) + ["int"] + act


# --------------------------------------------------------------------------------------------
# Saliency: Grad-CAM or input gradients of the chosen action
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Saliency:
    """How strongly each input of each timestep of a window moves the score of the action the
    model chooses at the window's last timestep.

    maps: ObservationMap [b, K, ...], non-negative (Atari: [b, K, 84, 84]; MuJoCo: [b, K, D];
        BabyAI: the 7x7 view and the direction / word tokens).
    actions: the chosen actions [b] (ids) or [b, A].
    method: one line for titles.
    """

    maps: ObservationMap
    actions: np.ndarray
    method: str


def _action_score(model: PDiTForMultiTask, task: str, sub: dict[str, Any]) -> tuple[Tensor, Tensor]:
    """The summed score of every window's chosen last-timestep action (windows are independent,
    so one backward pass gives each its own gradient) and the chosen actions."""
    prediction = model({task: sub}, return_loss=False).predictions[task][:, -1]
    if model.task_entry(task).discrete:
        chosen = prediction.argmax(-1)
        return prediction.gather(1, chosen[:, None]).sum(), chosen
    chosen = prediction.detach()
    return (prediction * chosen).sum(), chosen


@contextlib.contextmanager
def _capture_output(module: nn.Module) -> Iterator[list[Tensor]]:
    """Collects the first output tensor of every call of `module` while the block runs."""
    captured: list[Tensor] = []
    handle = module.register_forward_hook(
        lambda _m, _args, out: captured.append(out[0] if isinstance(out, tuple) else out))
    try:
        yield captured
    finally:
        handle.remove()


def saliency(model: PDiTForMultiTask, task: str, sub: dict[str, Any]) -> Saliency:
    """Grad-CAM for the `dt` baseline on frames, input-gradient saliency for everything else."""
    modality = model.task_entry(task).token_spec["modality"]
    if modality == "image" and model.flat_encoder is not None and model.flat_encoder.cnn is not None:
        return _grad_cam(model, task, sub)
    if modality in ("image", "state"):
        return _raw_input_gradient(model, task, sub, modality)
    return _token_gradient(model, task, sub)


def _grad_cam(model: PDiTForMultiTask, task: str, sub: dict[str, Any]) -> Saliency:
    """Grad-CAM: the last convolution's feature maps (after its ReLU), weighted by their mean
    gradient, summed, rectified and upsampled to the 84x84 frame."""
    layers = list(model.flat_encoder.cnn.net)
    last_conv = max(i for i, layer in enumerate(layers) if isinstance(layer, nn.Conv2d))
    with _capture_output(layers[last_conv + 1]) as captured:
        score, chosen = _action_score(model, task, sub)
    features = captured[0]  # [b*K, C, h, w]
    (gradient,) = torch.autograd.grad(score, features)
    cam = torch.relu((gradient.mean(dim=(-2, -1), keepdim=True) * features).sum(1, keepdim=True))
    cam = nn.functional.interpolate(cam, size=(FRAME_SIZE, FRAME_SIZE), mode="bilinear", align_corners=False)
    b, K = sub["attention_mask"].shape
    maps = ObservationMap(cam.view(b, K, FRAME_SIZE, FRAME_SIZE).detach().cpu().numpy(), None)
    return Saliency(maps, chosen.cpu().numpy(), "Grad-CAM on the Nature CNN's last convolution")


def _raw_input_gradient(model: PDiTForMultiTask, task: str, sub: dict[str, Any], modality: str) -> Saliency:
    """|d score / d input| of the tokenizer's real-valued output: pixels or normalised entries."""
    key = "patches" if modality == "image" else "state_tokens"
    leaf = sub["observations"][key].detach().clone().requires_grad_(True)
    score, chosen = _action_score(model, task, {**sub, "observations": {**sub["observations"], key: leaf}})
    (gradient,) = torch.autograd.grad(score, leaf)
    gradient = gradient.abs().detach().cpu()
    if modality == "image":
        maps = ObservationMap(frames_from_patches(gradient).numpy(), None)
        method = "input-gradient saliency |d score / d pixel|"
    else:
        state_dim = model.task_entry(task).token_spec["state_dim"]
        maps = ObservationMap(None, gradient.flatten(-2)[..., :state_dim].numpy())
        method = "input-gradient saliency |d score / d state entry| (normalised state)"
    return Saliency(maps, chosen.cpu().numpy(), method)


def _token_gradient(model: PDiTForMultiTask, task: str, sub: dict[str, Any]) -> Saliency:
    """The gradient norm of every embedded observation token (BabyAI's tokens are ids, so the
    embedding is the first real-valued input), laid out on the view and the mission."""
    embedding = model.observation_embedding if model.observation_embedding is not None else model.flat_encoder.tokens
    with _capture_output(embedding) as captured:
        score, chosen = _action_score(model, task, sub)
    (gradient,) = torch.autograd.grad(score, captured[0])
    norms = gradient.norm(dim=-1).detach().cpu().numpy()
    if embedding.integration is not None:
        norms = norms[..., 1:]
    maps = ObservationView(model, task, sub).split(norms)
    return Saliency(maps, chosen.cpu().numpy(), "input-gradient saliency |d score / d token embedding|")
