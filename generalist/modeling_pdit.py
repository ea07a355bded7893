"""PDiT: the Perception and Decision-making Interleaving Transformer (Mao et al., AAMAS 2024).

Notation: K timesteps in the context, L blocks, perceiver width Dp, decider
width Dd, N observation tokens per timestep.

    z_0^k  = [e_int ; E(o^k)] + E_pos                     perceiving tokens of timestep k
    z_l^k  = P_l(z_{l-1}^k)                               one perceiving block, shared over k
    y_{l-1}[obs slot of k] = W_l z_l^k[0] + time(k)       the integration token enters the decider
    y_l    = D_l(y_{l-1})                                 one causal deciding block
    a^k    = head(FFN([y_1 ; ... ; y_L] at the obs slot of k))      the dense connection

Because z_l never depends on y, the perceiver chain can run first for all layers ("perceive") and
the decider afterwards ("decide"); the maths is identical to interleaving them, and it is what
makes the rollout cache possible: the integration tokens of every layer depend on o^k alone.

Every variant and baseline is a choice of perceive / decide (each row is a `VariantRecord` in
configuration_pdit.py, and the record is all the model reads of its variant):

    variant        perceive (cacheable per timestep?)          decide
    pdit           L perceiving blocks, all layers' e_int (yes)  L deciding blocks, dense readout
    no_dense       same (yes)                                    L deciding blocks, last layer (*)
    vanilla        L perceiving blocks, last e_int (yes)         L deciding blocks, last layer
    no_perceiver   flattened tokens, one linear map (yes)        L deciding blocks, last layer
    dt             linear map (vectors) / Nature CNN (frames)    L deciding blocks, last layer
    no_decider     the K observations perceived as one sequence under a block-causal mask (no)
    gato           every observation token and action in one causal transformer (no)

(*) In the `obs` layout every deciding slot is refilled at every layer, so without the dense
connection only the last deciding block reaches the action; the others get no gradient.

Beyond the paper, `observation_shortcut` adds V flat(E(o^k)), one linear map of the flattened
embedded tokens (the path `dt` decides from), to what every W_l hands the decider; it reads o^k
alone, so the perceiving variants that take it stay cacheable. `observation_shortcut_gate` scales
it by tanh(g_l), one learnt g_l per deciding layer starting at 0. `mission_film` adds to a BabyAI
observation's e_int the view modulated by its mission (FiLM, as BabyAI's own baselines;
generalist/mission_film.py); it too reads o^k alone.
"""
from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from transformers import AutoConfig, AutoModel, PreTrainedModel
from transformers.utils import ModelOutput

from .configuration_pdit import PDiTConfig, TaskEntry
from .dropout import Dropout
from .io import atomic_directory, atomic_write_text
from .mission_film import MissionFiLM, cell_ids
from .model_card import render_model_card
from .model_inputs import IGNORE_INDEX, TaskRows, action_bounds, check_observations, check_sub_batch

DECIDER_SLOTS = {"rtg-obs-act": ("rtg", "obs", "act"), "obs-act": ("obs", "act"), "obs": ("obs",)}


# --------------------------------------------------------------------------------------------
# Transformer blocks
# --------------------------------------------------------------------------------------------


def attention_mask(key_valid: Tensor, structure: Tensor | None = None) -> Tensor:
    """Boolean attention mask [B, 1, S, S] (True = may attend) from key validity and a structure.

    `structure` [S, S] is e.g. the causal lower triangle. Every query may always attend to itself,
    so a padded query never sees an all-masked row (which would make softmax NaN); its output is
    ignored downstream by the loss mask. Where the only structure is padding and some key is
    always valid (the perceiver's integration token), `key_padding_mask` is the cheaper form.
    """
    size = key_valid.shape[-1]
    mask = key_valid[:, None, None, :].expand(-1, 1, size, size)
    if structure is not None:
        mask = mask & structure
    eye = torch.eye(size, dtype=torch.bool, device=key_valid.device)
    return mask | eye


def key_padding_mask(key_valid: Tensor) -> Tensor:
    """Boolean mask [B, 1, 1, S] that broadcasts over queries: S times smaller than the square
    mask. Only safe when every row has a valid key (no query may see an all-masked row)."""
    return key_valid[:, None, None, :]


def attend(q: Tensor, k: Tensor, v: Tensor, mask: Tensor | None, dropout: float,
           need_weights: bool) -> tuple[Tensor, Tensor | None]:
    """Softmax attention over [B, heads, S, d]; `mask` is boolean (True = may attend) or None.

    The kernel follows the precision, because on this class of CPU they differ by up to 8x
    (docs/performance.md): in fp32, SDPA's fused flash kernel is fastest; in bf16 that kernel is
    3-8x slower than fp32, while the two batched matrix products of the spelled-out maths run on
    the bf16 matrix units, so bf16 takes that path (its softmax accumulates in fp32 internally).
    Attention-weight dropout forces SDPA off its fused kernel, so it is a separate, default-off
    setting (`attention_dropout`).
    """
    if not need_weights and (q.device.type != "cpu" or q.dtype == torch.float32):
        return F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=dropout), None
    scores = (q @ k.transpose(-2, -1)) * (q.shape[-1] ** -0.5)
    if mask is not None:
        scores = scores.masked_fill(~mask, float("-inf"))
    weights = scores.softmax(dim=-1)
    out = F.dropout(weights, dropout) @ v if dropout else weights @ v
    return out, (weights if need_weights else None)


class SelfAttention(nn.Module):
    """Multi-head self-attention (`attend` picks the kernel); weights on request."""

    def __init__(self, width: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.dropout = dropout

    def forward(self, x: Tensor, mask: Tensor | None, need_weights: bool = False) -> tuple[Tensor, Tensor | None]:
        batch, length, width = x.shape
        q, k, v = self.qkv(x).view(batch, length, 3, self.heads, width // self.heads).permute(2, 0, 3, 1, 4)
        out, weights = attend(q, k, v, mask, self.dropout if self.training else 0.0, need_weights)
        return self.proj(out.transpose(1, 2).reshape(batch, length, width)), weights


class Block(nn.Module):
    """Pre-LayerNorm transformer block; the mask decides whether it perceives or decides."""

    def __init__(self, width: int, heads: int, mlp_ratio: int, dropout: float, attention_dropout: float = 0.0) -> None:
        super().__init__()
        self.ln_attn = nn.LayerNorm(width)
        self.attn = SelfAttention(width, heads, attention_dropout)
        self.ln_mlp = nn.LayerNorm(width)
        self.mlp = nn.Sequential(nn.Linear(width, mlp_ratio * width), nn.GELU(),
                                 nn.Linear(mlp_ratio * width, width), Dropout(dropout))
        self.drop = Dropout(dropout)

    def forward(self, x: Tensor, mask: Tensor | None, need_weights: bool = False) -> tuple[Tensor, Tensor | None]:
        attended, weights = self.attn(self.ln_attn(x), mask, need_weights)
        x = x + self.drop(attended)
        return x + self.mlp(self.ln_mlp(x)), weights


# --------------------------------------------------------------------------------------------
# Observation embeddings (tokenizer output -> perceiving tokens)
# --------------------------------------------------------------------------------------------


def _grid_tokens(token_spec: Mapping[str, Any]) -> int:
    return token_spec["n_grid_tokens"] + 1 + token_spec["n_words"]


def n_observation_tokens(token_spec: Mapping[str, Any]) -> int:
    """N, the number of observation tokens (without the integration token) of a token spec."""
    return _grid_tokens(token_spec) if token_spec["modality"] == "grid" else token_spec["n_tokens"]


def _position_key(index: int, token_spec: Mapping[str, Any]) -> str:
    """Tasks that share a token layout share position embeddings (all Atari games at one patch
    size, all BabyAI levels); MuJoCo entries mean different things per body, so each task has its
    own per-entry positions."""
    if token_spec["modality"] == "image":
        return f"image_{token_spec['n_tokens']}x{token_spec['token_dim']}"
    if token_spec["modality"] == "grid":
        return f"grid_{token_spec['grid_mode']}_{token_spec['n_words']}"
    return f"state_task{index}"


def _value_key(index: int, token_spec: Mapping[str, Any]) -> str:
    """Real-valued tokens share a linear map where their entries mean the same thing in every task
    that has them: the pixels of every Atari game, BabyAI's planes, and one-entry MuJoCo tokens (a
    scalar, whose meaning is its per-task position's). A MuJoCo token of several entries mixes
    entries whose meaning is its body's, so its map is that task's own."""
    if token_spec["modality"] == "grid":
        return f"plane{token_spec['plane_dim']}"
    if token_spec["modality"] == "state" and token_spec["token_dim"] > 1:
        return f"state_task{index}"
    return f"{token_spec['modality']}{token_spec['token_dim']}"


class ObservationEmbedding(nn.Module):
    """Maps one task's tokenizer output to `[e_int ; E(o)] + E_pos`, shape [..., 1+N, Dp]."""

    def __init__(self, config: PDiTConfig, modalities: tuple[str, ...] = ("image", "state", "grid"),
                 integration: bool = True) -> None:
        super().__init__()
        width = config.perceiver_width
        self.integration = nn.Parameter(torch.zeros(width)) if integration else None
        self.task = nn.Embedding(len(config.tasks), width) if config.task_embedding and integration else None
        self.value = nn.ModuleDict()  # linear maps of real-valued tokens, shared as _value_key says
        self.positions = nn.ParameterDict()
        self.position_keys = []
        grid_task = None
        for task in config.task_table():
            token_spec = task.token_spec
            key = _position_key(task.index, token_spec)
            self.position_keys.append(key)
            if token_spec["modality"] not in modalities:
                continue
            if key not in self.positions:
                self.positions[key] = nn.Parameter(torch.zeros(int(integration) + n_observation_tokens(token_spec), width))
            if token_spec["modality"] in ("image", "state"):
                self._add_value_map(_value_key(task.index, token_spec), token_spec["token_dim"], width)
            elif token_spec["modality"] == "grid":
                grid_task = task
        if grid_task is not None:
            grid = grid_task.token_spec
            if grid["grid_mode"] == "cell":
                self.cell_object = nn.Embedding(grid["n_object"], width)
                self.cell_color = nn.Embedding(grid["n_color"], width)
                self.cell_state = nn.Embedding(grid["n_state"], width)
            elif grid["grid_mode"] in ("onehot", "joint"):
                # onehot: one row per (channel, cell, id), a channel's token the linear map of its
                # plane one-hot encoded, so an id is a category, not a magnitude. joint: one row
                # per (cell, object, colour, state), the view's one token the sum over its cells,
                # so a cell's type and colour are bound before anything pools them.
                # (Plain ints, not a buffer: from_pretrained builds modules on the meta device.)
                sizes, n_cells = (grid["n_object"], grid["n_color"], grid["n_state"]), grid["plane_dim"]
                if grid["grid_mode"] == "joint":
                    sizes = (math.prod(sizes),)
                self.cell_value_offsets = [[n_cells * sum(sizes[:c]) + cell * size for cell in range(n_cells)]
                                           for c, size in enumerate(sizes)]
                self.cell_values = nn.Embedding(n_cells * sum(sizes), width)
            else:
                self._add_value_map(_value_key(grid_task.index, grid), grid["plane_dim"], width)
            self.direction = nn.Embedding(grid["n_directions"], width)
            self.words = nn.Embedding(grid["vocab_size"], width, padding_idx=0)
        # FiLM joins the integration token, so only an embedding that has one takes it.
        self.mission_film = MissionFiLM(grid_task.token_spec, width) \
            if config.mission_film and integration and grid_task is not None else None

    def _add_value_map(self, key: str, n_in: int, width: int) -> None:
        if key not in self.value:
            self.value[key] = nn.Linear(n_in, width)

    def observation_tokens(self, task: TaskEntry, obs: Mapping[str, Tensor]) -> tuple[list[Tensor], Tensor | None]:
        """E(o) in parts to be concatenated once: [..., n_i, Dp] each (no positions), and the
        validity of the trailing mission words [..., M] (None: no token can be padded)."""
        token_spec = task.token_spec
        modality = token_spec["modality"]
        if modality in ("image", "state"):
            values = obs["patches"] if modality == "image" else obs["state_tokens"]
            return [self.value[_value_key(task.index, token_spec)](values)], None
        if token_spec["grid_mode"] == "cell":
            cells = obs["cells"]
            grid = self.cell_object(cells[..., 0]) + self.cell_color(cells[..., 1]) + self.cell_state(cells[..., 2])
        elif token_spec["grid_mode"] in ("onehot", "joint"):
            cells = obs["cells"]
            if token_spec["grid_mode"] == "joint":  # one id per cell for its (object, colour, state)
                n_color, n_state = token_spec["n_color"], token_spec["n_state"]
                cells = ((cells[..., 0] * n_color + cells[..., 1]) * n_state + cells[..., 2])[..., None]
            offsets = torch.tensor(self.cell_value_offsets, device=cells.device)
            rows = cells.transpose(-1, -2) + offsets  # [..., channels, 49]
            bags = F.embedding_bag(rows.reshape(-1, rows.shape[-1]), self.cell_values.weight, mode="sum")
            grid = bags.view(rows.shape[:-1] + (-1,))
        else:
            grid = self.value[_value_key(task.index, token_spec)](obs["planes"])
        # Mission slots may come trimmed to the batch's longest mission
        # (tokenization.trim_unused_words): the token count follows the input.
        return [grid, self.direction(obs["direction"]).unsqueeze(-2), self.words(obs["mission"])], obs["mission_mask"].bool()

    def forward(self, task: TaskEntry, obs: Mapping[str, Tensor]) -> tuple[Tensor, Tensor]:
        """`[e_int ; E(o)] + E_pos` [..., 1+N, Dp] (without e_int when it has none) and validity."""
        parts, word_valid = self.observation_tokens(task, obs)
        lead, width = parts[0].shape[:-2], parts[0].shape[-1]
        if self.integration is not None:
            integration = self.integration
            if self.task is not None:
                integration = integration + self.task.weight[task.index]
            integration = integration.expand(lead + (1, width))
            if self.mission_film is not None and task.token_spec["modality"] == "grid":
                integration = integration + self.mission_film(cell_ids(obs), parts[-1], word_valid).unsqueeze(-2)
            parts.insert(0, integration)
        tokens = parts[0] if len(parts) == 1 else torch.cat(parts, dim=-2)
        tokens = tokens + self.positions[self.position_keys[task.index]][: tokens.shape[-2]]
        valid = torch.ones(lead + (tokens.shape[-2],), dtype=torch.bool, device=tokens.device)
        if word_valid is not None:
            valid[..., tokens.shape[-2] - word_valid.shape[-1]:] = word_valid
        return tokens, valid


class NatureCNN(nn.Module):
    """The DQN Nature CNN over one 84x84 frame, the `dt` baseline's frame encoder."""

    def __init__(self, width: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(1, 32, 8, stride=4), nn.ReLU(), nn.Conv2d(32, 64, 4, stride=2), nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=1), nn.ReLU(), nn.Flatten(), nn.LazyLinear(width), nn.ReLU())

    def forward(self, frames: Tensor) -> Tensor:
        return self.net(frames.unsqueeze(1))


def frames_from_patches(patches: Tensor) -> Tensor:
    """Undo the tokenizer's row-major P x P patching: [..., N, P*P] -> [..., H, W]."""
    n_side = math.isqrt(patches.shape[-2])
    side = math.isqrt(patches.shape[-1])
    grid = patches.reshape(patches.shape[:-2] + (n_side, n_side, side, side))
    return grid.transpose(-3, -2).reshape(patches.shape[:-2] + (n_side * side, n_side * side))


class FlatObservationEncoder(nn.Module):
    """One Dd vector per observation, without a perceiver (`no_perceiver` and `dt`).

    `no_perceiver` (the paper's ablation): the observation tokens flattened and mapped by one
    trainable linear map. `dt`: the Decision Transformer's encoders, the Nature CNN for frames and
    a linear map for vectors. BabyAI's tokens are ids, so both first look them up in the shared
    token embeddings, then flatten and map linearly.
    """

    def __init__(self, config: PDiTConfig) -> None:
        super().__init__()
        self.tokens = ObservationEmbedding(config, modalities=("grid",), integration=False)
        width = config.decider_width
        has_frames = any(t.token_spec["modality"] == "image" for t in config.task_table())
        self.cnn = NatureCNN(width) if config.variant_record.flat_encoder == "nature_cnn" and has_frames else None
        self.linear = nn.ModuleDict()
        for task in config.task_table():
            token_spec = task.token_spec
            if token_spec["modality"] == "image" and self.cnn is not None:
                continue
            if token_spec["modality"] == "grid":
                n_in = n_observation_tokens(token_spec) * config.perceiver_width
            else:
                n_in = token_spec["n_tokens"] * token_spec["token_dim"]
            self.linear[str(task.index)] = nn.Linear(n_in, width)

    def forward(self, task: TaskEntry, obs: Mapping[str, Tensor]) -> Tensor:
        token_spec = task.token_spec
        if token_spec["modality"] == "image":
            if self.cnn is not None:
                frames = frames_from_patches(obs["patches"])
                return self.cnn(frames.flatten(0, -3)).view(frames.shape[:-2] + (-1,))
            flat = obs["patches"].flatten(-2)
        elif token_spec["modality"] == "state":
            flat = obs["state_tokens"].flatten(-2)
        else:
            flat = flatten_tokens(*self.tokens(task, obs), n_observation_tokens(token_spec))
        return self.linear[str(task.index)](flat)


def flatten_tokens(tokens: Tensor, valid: Tensor, n_tokens: int) -> Tensor:
    """Embedded observation tokens [..., n, D] as one vector [..., n_tokens * D]: padded mission
    words zeroed, and slots the batch trimmed (tokenization.trim_unused_words) or a mixed batch
    padded put back to the task's `n_tokens`, so a linear map over it sees a fixed layout."""
    tokens = (tokens * valid[..., None])[..., :n_tokens, :]
    return F.pad(tokens, (0, 0, 0, n_tokens - tokens.shape[-2])).flatten(-2)


class ObservationShortcut(nn.Module):
    """Beyond the paper (`PDiTConfig.observation_shortcut`): one linear map per task from the
    flattened embedded observation tokens to Dd, added to what every integration map hands the
    decider. It gives PDiT's decider the path `dt` and `no_perceiver` decide from, beside the
    integration token's attention pooling (docs/babyai.md, the binding probe); it reads the
    observation alone, so perception stays cacheable per timestep.

    With `observation_shortcut_gate`, deciding layer l gets tanh(g_l) times the map, g_l learnt
    and 0 at the start (Flamingo's gated cross-attention): the map gets no gradient until a gate
    opens, so the perceiver's path trains first and the flat map joins only where it lowers the
    loss."""

    def __init__(self, config: PDiTConfig) -> None:
        super().__init__()
        self.linear = nn.ModuleList(nn.Linear(n_observation_tokens(t.token_spec) * config.perceiver_width,
                                              config.decider_width) for t in config.task_table())
        n_layers = config.variant_record.n_integration_maps(config.n_layers)
        self.gate = nn.Parameter(torch.zeros(n_layers)) if config.observation_shortcut_gate else None

    def forward(self, tasks: list[TaskEntry], sizes: list[int], tokens: Tensor, valid: Tensor) -> Tensor:
        """[B, K, L' or 1, Dd] from the perceiving tokens [B, K, 1+N, Dp] (e_int first) and their
        validity, whose rows are `sizes[i]` rows of `tasks[i]` in turn."""
        shortcut = torch.cat([
            self.linear[task.index](flatten_tokens(t, v, n_observation_tokens(task.token_spec)))
            for task, t, v in zip(tasks, tokens[:, :, 1:].split(sizes), valid[:, :, 1:].split(sizes))])[:, :, None]
        return shortcut if self.gate is None else shortcut * torch.tanh(self.gate)[:, None]


# --------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------


@dataclass
class PDiTOutput(ModelOutput):
    """Output of `PDiTForMultiTask.forward`.

    loss: the weighted mean of the per-task losses (None without labels).
    task_losses: `{task: loss}`: cross-entropy (discrete) or MSE in the action space scaled to
        [-1, 1] (continuous), over the valid timesteps of that task's rows.
    predictions: `{task: tensor}` for every timestep of the window: logits [b, K, n] (discrete) or
        actions inside the task's bounds [b, K, A] (continuous).
    perceiver_attentions / decider_attentions: per layer, when `output_attentions=True`.
        Perceiver: [b*K, heads, 1+N, 1+N] rows in batch order (for `no_decider` one sequence per
        row, [b, heads, K*(1+N), K*(1+N)]). Decider: [b, heads, S, S] over the deciding tokens.
    """

    loss: Tensor | None = None
    task_losses: dict[str, Tensor] | None = None
    predictions: dict[str, Tensor] | None = None
    perceiver_attentions: tuple[Tensor, ...] | None = None
    decider_attentions: tuple[Tensor, ...] | None = None


# --------------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------------


def load_matching_tokenizer(directory: str | os.PathLike, config: PDiTConfig):
    """The tokenizer saved in `directory`, checked against the model's task table."""
    from .tokenization import UnifiedTokenizer  # the tokenizer imports tasks; keep model import light

    path = Path(directory)
    if not (path / "tokenizer_config.json").is_file():
        raise FileNotFoundError(f"{path} has no tokenizer_config.json: a generalist checkpoint carries its "
                                "tokenizer; pass load_tokenizer=False to load the weights alone")
    tokenizer = UnifiedTokenizer.from_pretrained(path)
    for task in config.task_table():
        try:
            saved = tokenizer.token_spec(task.name)
        except KeyError as error:
            raise ValueError(f"checkpoint {path}: the model has task {task.name!r} but its tokenizer "
                             f"does not ({error})") from None
        if dict(saved) != dict(task.token_spec):
            raise ValueError(f"checkpoint {path}: task {task.name!r} is tokenized as {saved} but the model "
                             f"was built for {task.token_spec}")
    return tokenizer


class PDiTPreTrainedModel(PreTrainedModel):
    config_class = PDiTConfig
    base_model_prefix = "pdit"
    main_input_name = "batch"

    @torch.no_grad()
    def _init_weights(self, module: nn.Module) -> None:
        if isinstance(module, (nn.Linear, nn.Conv2d)) and not isinstance(module, nn.LazyLinear):
            nn.init.normal_(module.weight, std=0.02)
            if module.bias is not None:
                nn.init.zeros_(module.bias)
        elif isinstance(module, nn.Embedding):
            nn.init.normal_(module.weight, std=0.02)
            if module.padding_idx is not None:
                module.weight[module.padding_idx].zero_()
        elif isinstance(module, nn.LayerNorm):
            nn.init.ones_(module.weight)
            nn.init.zeros_(module.bias)
        elif isinstance(module, ObservationEmbedding):
            if module.integration is not None:
                nn.init.normal_(module.integration, std=0.02)
            for position in module.positions.values():
                nn.init.normal_(position, std=0.02)
        elif isinstance(module, ObservationShortcut) and module.gate is not None:
            nn.init.zeros_(module.gate)


class PDiTForMultiTask(PDiTPreTrainedModel):
    """One PDiT trunk with one action head per task; a batch may mix tasks.

    `forward(batch)` takes the collator's `{task: sub-batch}` dict (docs/architecture.md) and
    returns a `PDiTOutput`. For rollouts, `perceive` + `predict_from_perception` split the same
    computation so that each observation is perceived once (see generalist/rollout.py).
    """

    def __init__(self, config: PDiTConfig) -> None:
        super().__init__(config)
        if not config.tasks:
            raise ValueError("PDiTConfig.tasks is empty: a PDiT model needs at least one task")
        self.task_table = config.task_table()  # typed rows, built once (config.tasks stays JSON)
        variant, L, Dp, Dd = config.variant_record, config.n_layers, config.perceiver_width, config.decider_width
        self.observation_embedding = ObservationEmbedding(config) if variant.flat_encoder is None else None
        block = lambda w, h: Block(w, h, config.mlp_ratio, config.dropout, config.attention_dropout)  # noqa: E731
        self.perceiver = nn.ModuleList([block(Dp, config.perceiver_heads) for _ in range(L)]) \
            if variant.perceiving_blocks else None
        self.decider = nn.ModuleList([block(Dd, config.decider_heads) for _ in range(L)]) \
            if variant.deciding_blocks else None
        self.integration_maps = nn.ModuleList([nn.Linear(Dp, Dd) for _ in range(variant.n_integration_maps(L))])
        self.observation_shortcut = ObservationShortcut(config) if config.observation_shortcut else None
        self.flat_encoder = FlatObservationEncoder(config) if variant.flat_encoder is not None else None
        stacked = variant.sequence == "stacked_window"
        self.window_position = nn.Embedding(config.context_length, Dp) if stacked else None
        if variant.deciding_blocks:
            n_time = {"absolute": config.max_timestep + 1, "window": config.context_length}.get(config.timestep_encoding)
            self.timestep_embedding = nn.Embedding(n_time, Dd) if n_time else None
            # Only the slots the layout uses get parameters (unused ones would trouble DDP).
            slots = DECIDER_SLOTS[config.layout]
            self.return_embedding = nn.Linear(1, Dd) if "rtg" in slots else None
            self.action_embeddings = nn.ModuleList(
                nn.Embedding(t.action_width, Dd) if t.discrete else nn.Linear(t.action_width, Dd)
                for t in self.task_table) if "act" in slots else None
        readout_in = Dp if not variant.deciding_blocks else L * Dd if variant.dense_readout else Dd
        self.readout = nn.Sequential(nn.LayerNorm(readout_in), nn.Linear(readout_in, config.head_width),
                                     nn.GELU(), nn.LayerNorm(config.head_width))
        self.heads = nn.ModuleList(nn.Linear(config.head_width, t.action_width) for t in self.task_table)
        self.tokenizer = None  # attached by factory.build_model or from_pretrained; saved with the model
        if self.flat_encoder is not None and self.flat_encoder.cnn is not None:
            with torch.no_grad():  # materialise the CNN's lazy linear before weights are initialised
                self.flat_encoder.cnn(torch.zeros(1, 84, 84))
        self.post_init()

    # ---- Hugging Face format ----------------------------------------------------------------

    def save_pretrained(self, save_directory: str | os.PathLike, *args: Any,
                        evaluation_results: dict[str, dict[str, Any]] | None = None, **kwargs: Any) -> None:
        """Write config.json, model.safetensors, the tokenizer (with every normalisation statistic)
        and a model card, atomically: the directory appears complete or not at all."""
        if not kwargs.get("is_main_process", True):
            return
        with atomic_directory(save_directory) as staging:
            super().save_pretrained(staging, *args, **kwargs)
            if self.tokenizer is not None:
                self.tokenizer.save_pretrained(staging)
            name = Path(save_directory).name
            atomic_write_text(staging / "README.md", render_model_card(self.config, evaluation_results, name))

    @classmethod
    def from_pretrained(cls, pretrained_model_name_or_path: str | os.PathLike, *args: Any,
                        load_tokenizer: bool = True, **kwargs: Any) -> PDiTForMultiTask:
        """Load weights (safetensors only) and the tokenizer saved beside them.

        Fails loudly when the tokenizer is missing, lacks a task's normalisation statistics, or
        tokenizes a task differently from the model's task table.
        """
        if kwargs.get("use_safetensors") is False:
            raise ValueError("generalist loads safetensors checkpoints only, never pickles")
        kwargs["use_safetensors"] = True
        model = super().from_pretrained(pretrained_model_name_or_path, *args, **kwargs)
        if load_tokenizer:
            model.tokenizer = load_matching_tokenizer(pretrained_model_name_or_path, model.config)
        return model

    # ---- public API -------------------------------------------------------------------------

    def task_entry(self, name: str) -> TaskEntry:
        """Task `name`'s typed row of the task table; a clear error for a task the model lacks."""
        return self.task_table[self.config.task_index(name)]

    def check_batch(self, batch: dict[str, dict[str, Any]]) -> None:
        """Raise a clear error (naming the task and the field) on a batch the model cannot take:
        missing fields, shapes, dtypes, action ids or bounds, non-finite values."""
        if not batch:
            raise ValueError("empty batch: expected {task name: sub-batch}")
        max_window = self.config.context_length if self.window_position is not None else None
        for name, sub in batch.items():
            check_sub_batch(self.task_entry(name), sub, max_window)

    def forward(self, batch: dict[str, dict[str, Any]], output_attentions: bool = False,
                return_loss: bool = True, check_inputs: bool = True) -> PDiTOutput:
        """Predict the action of every timestep of every window; losses when `return_loss`.

        `check_inputs=False` skips `check_batch`, for callers that ran it already where the
        batch was made (the trainer checks each batch on the host before moving it, so the
        forward pass has no value checks that wait on the device).
        """
        if check_inputs:
            self.check_batch(batch)
        rows = [TaskRows.from_sub_batch(self.task_entry(name), sub) for name, sub in batch.items()]
        attentions: dict[str, list[Tensor]] | None = {"perceiver": [], "decider": []} if output_attentions else None
        sequence = self.config.variant_record.sequence
        if sequence == "perceive_then_decide":
            features = self._decide(self._perceive(rows, attentions), rows, attentions)
        elif sequence == "stacked_window":
            features = self._stacked_perception(rows, attentions)
        else:
            features = self._gato(rows, attentions)
        features = features.split([part.attention_mask.shape[0] for part in rows])
        predictions = [self._head(part.task, self.readout(f)) for part, f in zip(rows, features)]
        output = PDiTOutput(predictions={part.task.name: p for part, p in zip(rows, predictions)})
        if attentions is not None:
            output.perceiver_attentions = tuple(attentions["perceiver"]) or None
            output.decider_attentions = tuple(attentions["decider"]) or None
        if return_loss:
            output.task_losses = {part.task.name: self._task_loss(part, p) for part, p in zip(rows, predictions)}
            weights = [float(self.config.task_loss_weights.get(n, 1.0)) for n in output.task_losses]
            output.loss = sum(w * loss for w, loss in zip(weights, output.task_losses.values())) / sum(weights)
        return output

    @property
    def supports_perception_cache(self) -> bool:
        """True when a timestep's perception depends on its own observation only."""
        return self.config.variant_record.cacheable

    def perceive(self, task: str, observations: dict[str, Tensor]) -> Tensor:
        """Perception of each observation on its own: [b, K, L', Dd] (cacheable per timestep)."""
        if not self.supports_perception_cache:
            raise ValueError(f"variant {self.config.variant!r} perceives the whole window at once; "
                             "its perception cannot be cached per timestep")
        entry = self.task_entry(task)
        check_observations(entry, observations, observations[next(iter(observations))].shape[:2])
        return self._perceive([TaskRows(entry, observations=observations)], None)

    def features_from_perception(self, task: str, perception: Tensor, *, attention_mask: Tensor,
                                 actions: Tensor | None = None, returns_to_go: Tensor | None = None,
                                 timesteps: Tensor | None = None) -> Tensor:
        """Decide from (cached) perception: the dense-connection readout of every timestep
        [b, K, head_width], before the task's head (the features PPO and CQL build on).

        Only what the layout and the timestep encoding read is needed (keywords, so a missing
        one is named): the `obs` layout with `window` timesteps (the RL trunk's) reads the mask alone.
        """
        rows = [TaskRows(self.task_entry(task), attention_mask=attention_mask, actions=actions,
                         returns_to_go=returns_to_go, timesteps=timesteps)]
        return self.readout(self._decide(perception, rows, None))

    def predict_from_perception(self, task: str, perception: Tensor, *, attention_mask: Tensor,
                                actions: Tensor | None = None, returns_to_go: Tensor | None = None,
                                timesteps: Tensor | None = None) -> Tensor:
        """Decide from (cached) perception; predictions for every timestep [b, K, ...]."""
        features = self.features_from_perception(task, perception, attention_mask=attention_mask, actions=actions,
                                                 returns_to_go=returns_to_go, timesteps=timesteps)
        return self._head(self.task_entry(task), features)

    # ---- perception -------------------------------------------------------------------------

    def _embed(self, rows: list[TaskRows]) -> tuple[Tensor, Tensor]:
        """Perceiving tokens of all rows, padded to a common N: [B, K, 1+N, Dp] and validity."""
        parts = [self.observation_embedding(part.task, part.observations) for part in rows]
        if len(parts) == 1:  # a single-task batch (the default): nothing to pad or join
            return parts[0]
        width = max(t.shape[-2] for t, _ in parts)
        tokens = torch.cat([F.pad(t, (0, 0, 0, width - t.shape[-2])) for t, _ in parts])
        valid = torch.cat([F.pad(m, (0, width - m.shape[-1])) for _, m in parts])
        return tokens, valid

    def _perceive(self, rows: list[TaskRows], attentions: dict | None) -> Tensor:
        """[B, K, L', Dd]: what enters the decider's observation slots, before the timestep
        embedding: each layer's integration token through W_l (pdit/no_dense), the last one
        through W (vanilla), or the flat embedding (no_perceiver/dt). The maps run here, once per
        observation, so the rollout cache holds their output."""
        if self.flat_encoder is not None:
            return torch.cat([self.flat_encoder(part.task, part.observations) for part in rows]).unsqueeze(2)
        tokens, valid = self._embed(rows)
        B, K = tokens.shape[:2]
        z = tokens.flatten(0, 1)  # the perceiving block is shared over timesteps: run B*K sequences
        # Only mission words are ever padded, and the integration token always is valid: frames
        # and state vectors need no mask at all, BabyAI a key-padding one.
        pads = any(part.task.token_spec["modality"] == "grid" for part in rows)
        mask = key_padding_mask(valid.flatten(0, 1)) if pads else None
        integration = []
        for block in self.perceiver:
            z, weights = block(z, mask, attentions is not None)
            integration.append(z[:, 0])
            if attentions is not None:
                attentions["perceiver"].append(weights)
        if not self.config.variant_record.interleaved:  # vanilla: one W after the whole perceiver
            integration = integration[-1:]
        observation = torch.stack([w(token) for w, token in zip(self.integration_maps, integration)], dim=1)
        observation = observation.view(B, K, len(integration), -1)
        if self.observation_shortcut is not None:
            sizes = [next(iter(part.observations.values())).shape[0] for part in rows]
            shortcut = self.observation_shortcut([part.task for part in rows], sizes, tokens, valid)
            observation = observation + shortcut
        return observation

    # ---- decision ---------------------------------------------------------------------------

    def _time(self, rows: list[TaskRows]) -> Tensor | float:
        """The timestep embedding of every deciding slot [B, K, Dd] (0 without one)."""
        encoding = self.config.timestep_encoding
        if encoding == "none" or self.timestep_embedding is None:
            return 0.0
        if encoding == "window":
            B, K = sum(part.attention_mask.shape[0] for part in rows), rows[0].attention_mask.shape[1]
            window = torch.arange(K, device=rows[0].attention_mask.device)
            return self.timestep_embedding(window).expand(B, -1, -1)
        timesteps = [part.require("timesteps") for part in rows]
        limits = [torch.full_like(t[:, 0], part.task.max_timestep) for part, t in zip(rows, timesteps)]
        return self.timestep_embedding(torch.minimum(torch.cat(timesteps), torch.cat(limits)[:, None]))

    def _decider_inputs(self, rows: list[TaskRows]) -> tuple[Tensor | None, Tensor | None, Tensor | float, Tensor]:
        """Return, action and timestep embeddings [B, K, Dd] (None for a slot the layout lacks) and
        the timestep validity [B, K]."""
        time = self._time(rows)
        valid = torch.cat([part.attention_mask.bool() for part in rows])
        rtg_emb = act_emb = None
        if self.return_embedding is not None:
            returns = [part.require("returns_to_go").float() for part in rows]
            scales = [torch.full_like(r[:, :1], part.task.return_scale) for part, r in zip(rows, returns)]
            rtg_emb = self.return_embedding((torch.cat(returns) / torch.cat(scales)).unsqueeze(-1)) + time
        if self.action_embeddings is not None:
            act_emb = torch.cat([
                self.action_embeddings[part.task.index](
                    self._action_input(part.task, part.require("actions"), part.attention_mask.bool()))
                for part in rows]) + time
        return rtg_emb, act_emb, time, valid

    def _action_input(self, task: TaskEntry, actions: Tensor, valid: Tensor | None = None) -> Tensor:
        """Discrete ids as they are; continuous actions scaled to [-1, 1] by the task's bounds.

        With `valid`, the filler actions of padded timesteps become 0 (whatever the collator put
        there is not data, and the attention mask hides those slots anyway).
        """
        if task.discrete:
            actions = actions.long()
            return actions if valid is None else actions.masked_fill(~valid, 0)
        low, high = action_bounds(task.action, actions.device)
        scaled = 2 * (actions.float() - low) / (high - low) - 1
        return scaled if valid is None else scaled.masked_fill(~valid[..., None], 0.0)

    def _decide(self, perception: Tensor, rows: list[TaskRows], attentions: dict | None) -> Tensor:
        """Run the deciding transformer; features at each timestep's observation slot [B, K, F]."""
        rtg_emb, act_emb, time, valid = self._decider_inputs(rows)
        slots = DECIDER_SLOTS[self.config.layout]
        obs_slot = slots.index("obs")
        B, K = valid.shape
        base = {"rtg": rtg_emb, "act": act_emb}
        y0 = [base.get(s) for s in slots]
        n_slots = len(slots)
        causal = torch.ones(K * n_slots, K * n_slots, dtype=torch.bool, device=valid.device).tril()
        mask = attention_mask(valid.repeat_interleave(n_slots, dim=1), causal)
        interleaved = self.config.variant_record.interleaved
        observation = perception[:, :, -1] + time  # vanilla, no_perceiver, dt: one observation input
        y, collected = None, []
        for layer, block in enumerate(self.decider):
            if interleaved:  # refill the observation slots from the same layer's perceiver
                observation = perception[:, :, layer] + time
            if layer == 0 or interleaved:
                carried = y0 if layer == 0 or self.config.carry == "reinject" else y.unbind(2)
                y = torch.stack([observation if s == obs_slot else carried[s] for s in range(n_slots)], dim=2)
            y, weights = block(y.flatten(1, 2), mask, attentions is not None)
            y = y.view(B, K, n_slots, -1)
            collected.append(y[:, :, obs_slot])
            if attentions is not None:
                attentions["decider"].append(weights)
        if self.config.variant_record.dense_readout:
            return torch.cat(collected, dim=-1)
        return collected[-1]

    # ---- the two variants that perceive the whole window -------------------------------------

    def _stacked_perception(self, rows: list[TaskRows], attentions: dict | None) -> Tensor:
        """`no_decider`: the K observations stacked and perceived as one sequence.

        Timestep k may only see timesteps <= k (a block-causal mask), so every timestep of the
        window can be trained on without peeking; a learned window position tells frames apart.
        """
        tokens, valid = self._embed(rows)
        B, K, T, _ = tokens.shape
        tokens = tokens + self.window_position.weight[:K, None, :]
        steps = torch.arange(K, device=tokens.device).repeat_interleave(T)
        valid = valid & torch.cat([part.attention_mask.bool() for part in rows])[:, :, None]
        mask = attention_mask(valid.flatten(1), steps[None, :] <= steps[:, None])
        z = tokens.flatten(1, 2)
        for block in self.perceiver:
            z, weights = block(z, mask, attentions is not None)
            if attentions is not None:
                attentions["perceiver"].append(weights)
        return z.view(B, K, T, -1)[:, :, 0]

    def _gato(self, rows: list[TaskRows], attentions: dict | None) -> Tensor:
        """`gato`: returns, every observation token and actions in one causal transformer.

        Per timestep: [R] o_1 ... o_N e_int [a]; the integration token, placed after the
        observation's tokens, is where that timestep's action is read out.
        """
        tokens, token_valid = self._embed(rows)
        rtg_emb, act_emb, time, valid = self._decider_inputs(rows)
        B, K, T, _ = tokens.shape
        observation = self.integration_maps[0](torch.roll(tokens, -1, dims=2))  # e_int moves last
        token_valid = torch.roll(token_valid, -1, dims=2)
        time_tokens = time if isinstance(time, float) else time[:, :, None]
        parts, part_valid = [observation + time_tokens], [token_valid]
        has_rtg = "rtg" in DECIDER_SLOTS[self.config.layout]
        if has_rtg:
            parts.insert(0, rtg_emb[:, :, None])
            part_valid.insert(0, torch.ones_like(token_valid[..., :1]))
        if "act" in DECIDER_SLOTS[self.config.layout]:
            parts.append(act_emb[:, :, None])
            part_valid.append(torch.ones_like(token_valid[..., :1]))
        y = torch.cat(parts, dim=2)
        per_step = y.shape[2]
        key_valid = (torch.cat(part_valid, dim=2) & valid[:, :, None]).flatten(1)
        causal = torch.ones(K * per_step, K * per_step, dtype=torch.bool, device=y.device).tril()
        mask = attention_mask(key_valid, causal)
        y = y.flatten(1, 2)
        for block in self.decider:
            y, weights = block(y, mask, attentions is not None)
            if attentions is not None:
                attentions["decider"].append(weights)
        readout_slot = int(has_rtg) + T - 1
        return y.view(B, K, per_step, -1)[:, :, readout_slot]

    # ---- heads and losses -------------------------------------------------------------------

    def _head(self, task: TaskEntry, readout: Tensor) -> Tensor:
        """The task's head on readout features: logits, or actions squashed into the bounds.
        Always fp32 (under bf16 autocast too), so losses and chosen actions keep full precision."""
        out = self.heads[task.index](readout).float()
        if not task.discrete:
            low, high = action_bounds(task.action, out.device)
            out = low + (torch.tanh(out) + 1) * (high - low) / 2
        return out

    def _task_loss(self, part: TaskRows, prediction: Tensor) -> Tensor:
        valid = part.attention_mask.bool()
        if part.task.discrete:
            if part.labels is None:
                return self._discrete_loss(valid, part.actions.long(), prediction)
            labels = part.labels.long()  # targets other than the action inputs; IGNORE_INDEX takes no loss
            valid = valid & (labels != IGNORE_INDEX)
            if not valid.any():  # every step ignored: no loss, not the NaN of an empty mean
                return prediction.sum() * 0.0
            return self._discrete_loss(valid, labels, prediction)
        target = self._action_input(part.task, part.actions)
        return F.mse_loss(self._action_input(part.task, prediction)[valid], target[valid])

    def _discrete_loss(self, valid: Tensor, actions: Tensor, logits: Tensor) -> Tensor:
        """Cross-entropy over the valid steps, weighted by the two options beyond the paper:
        action_change_weight (keyframes) and action_balance (rare actions); both off is the plain mean."""
        targets = actions[valid]
        if self.config.action_change_weight == 1.0 and self.config.action_balance == 0.0:
            return F.cross_entropy(logits[valid], targets)
        losses = F.cross_entropy(logits[valid], targets, reduction="none")
        weights = torch.ones_like(losses)
        if self.config.action_change_weight != 1.0:
            changed = torch.zeros_like(valid)
            changed[:, 1:] = valid[:, :-1] & (actions[:, 1:] != actions[:, :-1])
            weights = torch.where(changed[valid], self.config.action_change_weight, weights)
        if self.config.action_balance != 0.0:
            counts = torch.bincount(targets, minlength=logits.shape[-1]).to(losses.dtype)
            weights = weights * counts[targets] ** -self.config.action_balance
        return (weights * losses).sum() / weights.sum()


# Registered when this module loads, so `AutoModel.from_pretrained(dir)` finds PDiT once generalist is
# imported (generalist/__init__.py imports this module as soon as transformers loads).
AutoConfig.register("pdit", PDiTConfig, exist_ok=True)
AutoModel.register(PDiTConfig, PDiTForMultiTask, exist_ok=True)
