"""PDiTConfig: every hyper-parameter of a PDiT model, and the task table it serves.

The task table is stored in the config (not looked up from `tasks/` at load time) so that a
checkpoint is self-contained: it knows each task's observation tokens, action space, return scale
and maximum timestep even when the task cards have changed since it was trained.
"""
from __future__ import annotations

import dataclasses
import functools
import json
from collections.abc import Callable, Collection, Mapping
from typing import Any

from transformers import PretrainedConfig

from . import checks
from .errors import InvalidTypeError, InvalidValueError, UnknownNameError
from .tasks import ActionSpec


@dataclasses.dataclass(frozen=True)
class VariantRecord:
    """What one variant perceives and how it decides. The model reads these fields, never the
    variant's name, so a new variant is one row of `VARIANT_RECORDS`.

    sequence: how a window is computed. `perceive_then_decide`: each observation is perceived on
        its own, then the decider runs over the window, so perception is cacheable per timestep;
        `stacked_window`: the K observations perceived as one sequence, no decider;
        `one_sequence`: every observation token and action in one causal transformer.
    perceiving_blocks: L perceiving blocks run over the observation tokens.
    flat_encoder: the observation reaches the decider as one Dd vector without perceiving
        blocks: `linear` (tokens flattened, one linear map) or `nature_cnn` (the DQN CNN for
        frames, a linear map for vectors); None: the observation is embedded as tokens.
    integration_maps: the maps W: Dp -> Dd into the decider. `per_layer` (W_l for every layer:
        the interleaving), `one` (after the last perceiving block, or on every token for gato),
        `none` (the perception already is Dd, or nothing is decided).
    dense_readout: the action is read from every deciding layer's obs slot, [y_1; ...; y_L],
        not from the last layer only.
    """

    sequence: str
    perceiving_blocks: bool
    flat_encoder: str | None
    integration_maps: str
    dense_readout: bool

    def __post_init__(self) -> None:
        for field, value, allowed in (("sequence", self.sequence, SEQUENCES),
                                      ("flat_encoder", self.flat_encoder, (None, "linear", "nature_cnn")),
                                      ("integration_maps", self.integration_maps, ("per_layer", "one", "none"))):
            if value not in allowed:
                raise InvalidValueError(f"VariantRecord.{field}={value!r}; expected one of {allowed}")

    @property
    def cacheable(self) -> bool:
        """A timestep's perception depends on its own observation only (the rollout cache)."""
        return self.sequence == "perceive_then_decide"

    @property
    def deciding_blocks(self) -> bool:
        return self.sequence != "stacked_window"

    @property
    def interleaved(self) -> bool:
        """Every deciding layer's observation slots are refilled from the same layer's perceiver."""
        return self.integration_maps == "per_layer"

    def n_integration_maps(self, n_layers: int) -> int:
        return {"per_layer": n_layers, "one": 1, "none": 0}[self.integration_maps]


SEQUENCES = ("perceive_then_decide", "stacked_window", "one_sequence")

#: The variant table of modeling_pdit.py's docstring, as data.
VARIANT_RECORDS: dict[str, VariantRecord] = {
    "pdit": VariantRecord("perceive_then_decide", perceiving_blocks=True, flat_encoder=None,
                          integration_maps="per_layer", dense_readout=True),
    "vanilla": VariantRecord("perceive_then_decide", perceiving_blocks=True, flat_encoder=None,
                             integration_maps="one", dense_readout=False),
    "no_dense": VariantRecord("perceive_then_decide", perceiving_blocks=True, flat_encoder=None,
                              integration_maps="per_layer", dense_readout=False),
    "no_perceiver": VariantRecord("perceive_then_decide", perceiving_blocks=False, flat_encoder="linear",
                                  integration_maps="none", dense_readout=False),
    "no_decider": VariantRecord("stacked_window", perceiving_blocks=True, flat_encoder=None,
                                integration_maps="none", dense_readout=False),
    "dt": VariantRecord("perceive_then_decide", perceiving_blocks=False, flat_encoder="nature_cnn",
                        integration_maps="none", dense_readout=False),
    "gato": VariantRecord("one_sequence", perceiving_blocks=False, flat_encoder=None,
                          integration_maps="one", dense_readout=False),
}
VARIANTS = tuple(VARIANT_RECORDS)
LAYOUTS = ("rtg-obs-act", "obs-act", "obs")
CARRY_MODES = ("refill", "reinject")
TIMESTEP_ENCODINGS = ("absolute", "window", "none")

# Model sizes, one flag apart (`--preset`, docs/performance.md has their step times): `tiny` for
# tests, `small` for runs that finish on a 2-core CPU, `paper` for the paper's sizes on a GPU.
PRESETS: dict[str, dict[str, Any]] = {
    "tiny": dict(perceiver_width=32, decider_width=32, n_layers=2, perceiver_heads=2,
                 decider_heads=2, context_length=4, dropout=0.0),
    "small": dict(perceiver_width=64, decider_width=128, n_layers=3, perceiver_heads=2,
                  decider_heads=4, context_length=10, dropout=0.1),
    "paper": dict(perceiver_width=128, decider_width=128, n_layers=6, perceiver_heads=4,
                  decider_heads=8, context_length=20, dropout=0.1),
}

_TASK_KEYS = ("name", "domain", "tokens", "action", "return_scale", "max_timestep")


@dataclasses.dataclass(frozen=True)
class TaskEntry:
    """One task of a model's task table, typed: what the model knows of a task without its card.

    `PDiTConfig.tasks` keeps the JSON form config.json stores; the model builds these once from it
    (`PDiTConfig.task_table`) and hands them to every method that works on a task's rows.
    """

    index: int
    name: str
    domain: str
    token_spec: Mapping[str, Any]  # the tokenizer's (modality, token counts and widths)
    action: ActionSpec
    return_scale: float
    max_timestep: int

    @property
    def discrete(self) -> bool:
        return self.action.kind == "discrete"

    @property
    def action_width(self) -> int:
        """Outputs of the task's head: logits over `n` actions, or a `dim`-vector."""
        return self.action.n if self.discrete else self.action.dim


def _action_in_card_dialect(action: Mapping[str, Any]) -> dict[str, Any]:
    """The task card's `type` spelling of an action space (`tasks.ActionSpec.to_dict`); config.json
    files written before this were spelled with `kind`, and still load."""
    action = dict(action)
    if "kind" in action and "type" not in action:
        action["type"] = action.pop("kind")
    return action


def _task_table(value: Any) -> str | None:
    ok = value is None or isinstance(value, list) and all(isinstance(t, Mapping) for t in value)
    return None if ok else "a list of task mappings"


#: Every PDiTConfig field and what it must hold (a check returns None, or what was expected).
FIELDS: dict[str, Callable[[Any], str | None]] = {
    "variant": checks.one_of(VARIANTS),
    "tasks": _task_table,
    "perceiver_width": checks.integer(1),
    "decider_width": checks.integer(1),
    "n_layers": checks.integer(1),
    "perceiver_heads": checks.integer(1),
    "decider_heads": checks.integer(1),
    "mlp_ratio": checks.integer(1),
    "dropout": checks.number(0.0, 1.0, high_open=True),
    "attention_dropout": checks.number(0.0, 1.0, high_open=True),
    "context_length": checks.integer(1),
    "layout": checks.one_of(LAYOUTS),
    "carry": checks.one_of(CARRY_MODES),
    "timestep_encoding": checks.one_of(TIMESTEP_ENCODINGS),
    "head_width": checks.optional(checks.integer(1)),
    "task_embedding": checks.boolean,
    "observation_shortcut": checks.boolean,
    "observation_shortcut_gate": checks.boolean,
    "mission_film": checks.boolean,
    "task_loss_weights": checks.optional(checks.mapping_of(checks.number(0.0))),
    "action_change_weight": checks.number(0.0),
    "action_balance": checks.number(0.0, 1.0),
}

#: Keyword arguments PretrainedConfig itself handles (or that older transformers releases wrote into
#: config.json, such as torch_dtype or use_bfloat16): accepted and passed on, never "unknown".
_LEGACY_BASE_KEYS = frozenset({
    "model_type", "torch_dtype", "num_labels", "name_or_path", "_name_or_path", "_commit_hash",
    "output_attentions", "attn_implementation", "experts_implementation", "per_layer_config",
    "_attn_implementation", "_attn_implementation_internal", "_experts_implementation",
    "_experts_implementation_internal", "use_return_dict", "torchscript", "use_bfloat16", "tf_legacy_loss",
    "pruned_heads", "tie_word_embeddings", "is_decoder", "add_cross_attention", "tie_encoder_decoder",
    "cross_attention_hidden_size", "finetuning_task", "tokenizer_class", "prefix", "bos_token_id",
    "pad_token_id", "eos_token_id", "sep_token_id", "decoder_start_token_id", "task_specific_params",
    "rope_scaling", "rope_theta", "rope_parameters",
})


@functools.lru_cache(maxsize=1)
def base_config_keys() -> frozenset[str]:
    """The keyword arguments that belong to PretrainedConfig rather than to PDiT."""
    keys = set(_LEGACY_BASE_KEYS) | set(PretrainedConfig().to_dict())
    if dataclasses.is_dataclass(PretrainedConfig):
        keys |= {f.name for f in dataclasses.fields(PretrainedConfig)}
    try:  # generation parameters, which PretrainedConfig drops from old config files
        from transformers import GenerationConfig
        keys |= set(GenerationConfig._get_default_generation_params())
    except (ImportError, AttributeError):
        pass
    return frozenset(keys)


def check_fields(values: Mapping[str, Any], label: Callable[[str], str] = "PDiTConfig.{}".format,
                 allowed: Collection[str] | None = None) -> None:
    """Refuse a name that is not a PDiTConfig field (naming the closest one) and a value of the
    wrong type or out of range. `label` names a field in messages (`PDiTConfig.n_layers` in Python,
    `recipe key 'model.n_layers'` for a recipe); `allowed` narrows the accepted names.

    PDiTConfig.__init__, recipes (`model.*`) and `generalist ppo|cql --config` all go through here,
    so a typo is refused the same way wherever a config is written.
    """
    names = list(FIELDS if allowed is None else allowed)
    for field, value in values.items():
        if field not in names:
            raise UnknownNameError(f"{label(field)} is not a PDiT model field{checks.did_you_mean(field, names)} "
                                   f"(fields: {', '.join(sorted(names))})")
        checks.require(value, FIELDS[field], label(field))


def parse_config_json(text: str) -> dict[str, Any]:
    """The `--config` flag of `generalist ppo|cql`: a JSON object of PDiTConfig fields, checked
    like any config (the task table is built from the task, so it cannot be given here)."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise InvalidValueError(f"not valid JSON ({error}): {text!r}") from None
    if not isinstance(value, dict):
        raise InvalidTypeError(f"must be a JSON object of PDiTConfig fields, got {text!r}")
    check_fields(value, allowed=[f for f in FIELDS if f not in ("tasks", "task_loss_weights")])
    return value


class PDiTConfig(PretrainedConfig):
    """Configuration of `PDiTForMultiTask`.

    Args:
        variant: one of `VARIANTS`: `pdit` (interleaved + dense, the paper's model), `vanilla`
            (all perceiving blocks, then all deciding blocks), `no_dense` (interleaved, last layer
            only), `no_perceiver`, `no_decider`, and the baselines `dt` and `gato`.
        tasks: the task table, one dict per task with keys `name`, `domain`, `tokens` (the
            tokenizer's token spec), `action` (`tasks.ActionSpec.to_dict`: `type`, `n` or `dim`,
            `low`, `high`), `return_scale` and `max_timestep`.
        perceiver_width / decider_width: Dp and Dd.
        n_layers: L, the number of PDiT blocks (or of each stack for the other variants).
        perceiver_heads / decider_heads: attention heads of each transformer.
        mlp_ratio: feed-forward width over model width.
        dropout: dropout on the attention and feed-forward outputs (the residual branches).
        attention_dropout: dropout on the attention weights. Off by default: it costs a random
            mask over every [heads, S, S] score matrix and forces attention off the fused kernel
            (measured in docs/performance.md), and learning did not need it there.
        context_length: K, the timesteps in the deciding context.
        layout: the deciding-token layout of every task: `rtg-obs-act`, `obs-act` or `obs`.
        carry: `refill` (return/action slots carry from layer to layer; observation slots are
            refilled from the same layer's perceiver, as in the released code) or `reinject`
            (every layer starts again from the layer-0 return/action embeddings).
        timestep_encoding: `absolute` (episode step clamped to the task's max_timestep),
            `window` (position in the window) or `none`.
        head_width: width of the dense-connection FFN before the task heads (default Dd).
        task_embedding: add a learned task embedding to the integration token (beyond the paper).
        observation_shortcut: beyond the paper: add one linear map of the flattened embedded
            observation tokens (the path `dt` decides from) to every integration map's output, so
            the decider also reads the observation directly (a perceiving variant only; the
            binding probe in docs/babyai.md measures it).
        observation_shortcut_gate: beyond the paper: scale the shortcut by tanh(g_l), one learnt
            g_l per deciding layer starting at 0, so the perceiver's path trains first and the
            flat map joins where it helps (needs `observation_shortcut`).
        mission_film: beyond the paper: add to each BabyAI observation's integration token the
            view's cells modulated by the mission (FiLM, as BabyAI's own baselines read the view;
            generalist/mission_film.py), so a word can switch on the cells it names (a variant
            with perceiving blocks and a BabyAI task only; docs/babyai.md measures it).
        task_loss_weights: optional `{task name: weight}`; missing tasks weigh 1.
        action_change_weight: beyond the paper: the loss weight, in discrete tasks, of a step whose
            logged action differs from the previous step's in the window (others weigh 1; a
            window's first step has no previous step in it and weighs 1). A behaviour policy that
            repeats its action on most steps (Pong's expert: 87%) lets a model with action
            history reach its accuracy by copying (the copycat check of docs/evaluation.md);
            weighting the changes is the keyframe remedy (Wen et al. 2021, "Keyframe-Focused
            Visual Imitation Learning"). 1 is the plain cross-entropy; needs K >= 2.
        action_balance: beyond the paper: in discrete tasks, each step's loss weight is also
            multiplied by n_a ** -action_balance, where n_a counts the micro-batch's valid steps
            whose logged action is the step's own. A behaviour policy that takes one action on a
            handful of steps (Breakout's expert serves with FIRE on about 1 step in 450) leaves
            that action below the argmax wherever it is due; 0 is the plain cross-entropy, 1
            gives every action in the micro-batch the same total weight (the inverse-frequency
            class weighting of long-tailed classification). Combines with action_change_weight by
            multiplying.
    """

    model_type = "pdit"

    def __init__(
        self,
        variant: str = "pdit",
        tasks: list[dict[str, Any]] | None = None,
        perceiver_width: int = 64,
        decider_width: int = 128,
        n_layers: int = 3,
        perceiver_heads: int = 2,
        decider_heads: int = 4,
        mlp_ratio: int = 4,
        dropout: float = 0.1,
        attention_dropout: float = 0.0,
        context_length: int = 10,
        layout: str = "rtg-obs-act",
        carry: str = "refill",
        timestep_encoding: str = "absolute",
        head_width: int | None = None,
        task_embedding: bool = False,
        observation_shortcut: bool = False,
        observation_shortcut_gate: bool = False,
        mission_film: bool = False,
        task_loss_weights: dict[str, float] | None = None,
        action_change_weight: float = 1.0,
        action_balance: float = 0.0,
        **kwargs: Any,
    ) -> None:
        check_fields({k: v for k, v in locals().items() if k in FIELDS})
        unknown = sorted(set(kwargs) - base_config_keys())
        if unknown:
            check_fields({unknown[0]: kwargs[unknown[0]]})  # raises, naming the field and the closest one
        self.variant = variant
        self.tasks = [{**t, "action": _action_in_card_dialect(t["action"])} if "action" in t else dict(t)
                      for t in (tasks or [])]
        self.perceiver_width = perceiver_width
        self.decider_width = decider_width
        self.n_layers = n_layers
        self.perceiver_heads = perceiver_heads
        self.decider_heads = decider_heads
        self.mlp_ratio = mlp_ratio
        self.dropout = dropout
        self.attention_dropout = attention_dropout
        self.context_length = context_length
        self.layout = layout
        self.carry = carry
        self.timestep_encoding = timestep_encoding
        self.head_width = head_width or decider_width
        self.task_embedding = task_embedding
        self.observation_shortcut = observation_shortcut
        self.observation_shortcut_gate = observation_shortcut_gate
        self.mission_film = mission_film
        self.task_loss_weights = dict(task_loss_weights or {})
        self.action_change_weight = action_change_weight
        self.action_balance = action_balance
        super().__init__(**kwargs)
        self._check()

    @classmethod
    def from_preset(cls, preset: str, tasks: list[dict[str, Any]], **overrides: Any) -> PDiTConfig:
        """Build a config from a named size preset (`tiny`, `small`, `paper`) plus overrides."""
        if preset not in PRESETS:
            raise InvalidValueError(f"unknown preset {preset!r}; expected one of {sorted(PRESETS)}")
        return cls(tasks=tasks, **{**PRESETS[preset], **overrides})

    @property
    def task_names(self) -> list[str]:
        return [t["name"] for t in self.tasks]

    def task_index(self, name: str) -> int:
        """Index of task `name` in the task table; a clear error for a task the model lacks."""
        for i, task in enumerate(self.tasks):
            if task["name"] == name:
                return i
        raise KeyError(f"task {name!r} is not in this model's task table {self.task_names}")

    def task_table(self) -> list[TaskEntry]:
        """The task table as typed records, in table order (validated: a malformed action space
        fails here, naming the task)."""
        return [TaskEntry(index=i, name=t["name"], domain=t["domain"], token_spec=t["tokens"],
                          action=ActionSpec.from_dict(t["action"], f"PDiTConfig.tasks[{t['name']!r}]", "action."),
                          return_scale=float(t["return_scale"]), max_timestep=int(t["max_timestep"]))
                for i, t in enumerate(self.tasks)]

    @property
    def variant_record(self) -> VariantRecord:
        """What this config's variant perceives and decides (`VARIANT_RECORDS`)."""
        return VARIANT_RECORDS[self.variant]

    @property
    def max_timestep(self) -> int:
        return max((int(t["max_timestep"]) for t in self.tasks), default=1)

    def _check(self) -> None:
        for width, heads, name in ((self.perceiver_width, self.perceiver_heads, "perceiver"),
                                   (self.decider_width, self.decider_heads, "decider")):
            if width % heads:
                raise InvalidValueError(f"PDiTConfig.{name}_width={width} is not divisible by "
                                 f"{name}_heads={heads}")
        record = self.variant_record
        if self.observation_shortcut and not (record.perceiving_blocks and record.cacheable):
            raise InvalidValueError(f"PDiTConfig.observation_shortcut=True needs a variant that perceives each "
                                    f"observation with perceiving blocks (pdit, vanilla, no_dense); "
                                    f"variant {self.variant!r} does not")
        if self.action_change_weight != 1.0 and self.context_length < 2:
            raise InvalidValueError(f"PDiTConfig.action_change_weight={self.action_change_weight} weighs steps whose "
                                    "action differs from the previous step's in the window; with context_length=1 "
                                    "a window has no previous step (use context_length >= 2, or weight 1)")
        if self.mission_film and not record.perceiving_blocks:
            raise InvalidValueError(f"PDiTConfig.mission_film=True adds the mission-modulated view to the integration "
                                    f"token of a perceiving variant (pdit, vanilla, no_dense, no_decider); variant "
                                    f"{self.variant!r} has no perceiving blocks")
        if self.observation_shortcut_gate and not self.observation_shortcut:
            raise InvalidValueError("PDiTConfig.observation_shortcut_gate=True gates the observation shortcut, "
                                    "so it needs observation_shortcut=True")
        names = set()
        for task in self.tasks:
            missing = [k for k in _TASK_KEYS if k not in task]
            if missing:
                raise InvalidValueError(f"PDiTConfig.tasks entry {task.get('name', '?')!r} lacks {missing}")
            if task["name"] in names:
                raise InvalidValueError(f"PDiTConfig.tasks lists {task['name']!r} twice")
            names.add(task["name"])
            if task.get("layout") is not None:  # refused rather than ignored: the model would decide differently
                raise InvalidValueError(f"PDiTConfig.tasks entry {task['name']!r} sets a layout; one layout "
                                        "serves every task (PDiTConfig.layout)")
        grid_specs = {tuple(sorted((k, v) for k, v in t["tokens"].items() if k != "n_words"))
                      for t in self.tasks if t["tokens"]["modality"] == "grid"}
        if len(grid_specs) > 1:
            raise InvalidValueError("all BabyAI (grid) tasks of one model must share one token spec "
                             f"(vocabulary and grid mode); got {grid_specs}")
        if self.mission_film and self.tasks and not grid_specs:
            raise InvalidValueError(f"PDiTConfig.mission_film=True reads BabyAI missions, but none of the tasks "
                                    f"{self.task_names} is a BabyAI (grid) task")
        self.task_table()  # a malformed action space fails here, naming the task
        strangers = sorted(set(self.task_loss_weights) - set(names))
        if strangers:
            raise UnknownNameError(f"PDiTConfig.task_loss_weights names {strangers}, which are not tasks of this model "
                                   f"{sorted(names)}")


# A config is only useful with its model class registered beside it (AutoModel.from_pretrained).
from . import modeling_pdit  # noqa: E402,F401  (the model module registers both Auto classes)
