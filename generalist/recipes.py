"""Training recipes: YAML files under tasks/recipes/ (or any path), with command-line overrides.

A recipe is a nested mapping; every key it may hold is declared once, with its default, its check
and its help text, as a field of `RecipeSettings` and its section dataclasses (`setting(...)`);
`DEFAULTS` and `RULES` are derived from them, and docs/recipes.md's table is `settings_table()`.
An unknown key is an error (a typo must not silently train with a default). Overrides are `dotted.key=value` strings
whose value is parsed as YAML, e.g. `training.steps=200` or `model.variant=dt`.

`load_recipe` checks the whole recipe before anything is written: every value's type and range
(`RULES`; `training.steps=5.5` and `training.cpu=maybe` are refused), the `model` section as
PDiTConfig fields (`model.n_layer` is refused, naming `n_layers`), and every task named by
`datasets` or `loss_weights` must be a task of the mixture (a `datasets` key may also name a
domain, which a single-task run outside that domain simply does not use).
"""
from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path
from typing import Any

import yaml

from . import checks
from ._specs import named_spec_file
from .configuration_pdit import FIELDS, PRESETS, check_fields
from .errors import InvalidValueError, UnknownNameError
from .tasks import DOMAIN_MODALITY, get_task, load_mixture
from .tokenization import GRID_MODES, PATCH_SIZES

#: `training.mixed_precision`'s values (see `TrainingSettings`).
MIXED_PRECISIONS = ("auto", "bf16", "fp32", "no", "fp16")


def _betas(value: Any) -> str | None:
    ok = isinstance(value, list) and len(value) == 2 and all(checks.number(0.0, 1.0, high_open=True)(b) is None
                                                             for b in value)
    return None if ok else "a list of two numbers in [0, 1)"


def _mixture(value: Any) -> str | None:
    return None if isinstance(value, (str, dict)) else "a mixture name or a {task: weight} mapping"


def _mixed_precision(value: Any) -> str | None:
    if isinstance(value, bool):
        return "one of ['auto', 'bf16', 'fp32', 'fp16'] (a bare no in YAML reads as false: write fp32)"
    return checks.one_of(MIXED_PRECISIONS)(value)


def setting(default: Any, check: checks.Check | None, help: str, *, free: bool = False) -> Any:
    """One recipe setting, declared once: its default, its check and its help text.

    `free`: a mapping whose keys are not fixed (task names, PDiTConfig fields), so no check here:
    `validate_recipe` checks it as a whole. A list or dict default is copied for every use."""
    metadata = {"check": check, "help": help, "free": free}
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: copy.deepcopy(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def section(settings: type, help: str) -> Any:
    """A recipe section: a mapping whose keys are the settings of the dataclass `settings`."""
    return dataclasses.field(default_factory=settings, metadata={"section": settings, "help": help})


@dataclasses.dataclass(frozen=True)
class OptimizerSettings:
    """The `optimizer` section: AdamW with linear warm-up."""

    lr: float = setting(3e-4, checks.number(0.0, low_open=True), "AdamW's peak learning rate")
    weight_decay: float = setting(1e-4, checks.number(0.0), "AdamW's decoupled weight decay")
    betas: list[float] = setting([0.9, 0.999], _betas, "AdamW's two moment decays, each in [0, 1)")
    warmup_steps: int = setting(100, checks.integer(0), "optimiser steps of linear warm-up to `lr`")
    schedule: str = setting("cosine", checks.one_of(("cosine", "constant")),
                            "after the warm-up: `cosine` decay to 10% of `lr` at the last step, or `constant`")
    grad_clip: float = setting(0.25, checks.number(0.0, low_open=True), "the gradients' global norm is clipped to it")


@dataclasses.dataclass(frozen=True)
class TrainingSettings:
    """The `training` section: how long, how big, on what."""

    steps: int = setting(1000, checks.integer(1), "optimiser steps")
    batch_size: int = setting(64, checks.integer(1), "windows per micro-batch (per process)")
    grad_accum: int = setting(1, checks.integer(1), "micro-batches per optimiser step")
    mixed_precision: str = setting("auto", _mixed_precision,
                                   "`auto`: bf16 autocast where the device has bf16 matrix units (AMX or AVX-512 "
                                   "bf16: measured several times faster with equal learning, docs/performance.md), "
                                   "fp32 where it has not (emulated bf16 is 100x slower); or bf16, fp32 (also "
                                   "spelt `no`, Accelerate's name), fp16")
    seed: int = setting(0, checks.integer(0), "seeds the initial weights and the window sampler")
    init_from: str | None = setting(None, checks.optional(checks.text),
                                    "fine-tuning: a saved model directory whose weights and tokenizer start the run "
                                    "(fresh optimiser and schedule); its tasks must be the mixture's and its model "
                                    "settings the recipe's, except that `model.observation_shortcut` and "
                                    "`model.mission_film` may be added: they start with no effect, so the run "
                                    "starts as the loaded model "
                                    "(null: random initial weights)")
    batching: str = setting("single_task", checks.one_of(("single_task", "mixed")),
                            "`single_task` micro-batches (one task per step; measured faster per window, "
                            "docs/data.md) or `mixed` ones")
    ema_decay: float = setting(0.0, checks.number(0.0, 1.0, high_open=True),
                               "an exponential moving average of the weights with this decay (e.g. 0.99, about "
                               "the last 100 steps), kept after each optimiser step and saved, evaluated and "
                               "released in place of the last step's weights (0: off; generalist/ema.py)")
    num_workers: int = setting(0, checks.integer(0), "DataLoader worker processes")
    cpu: bool = setting(False, checks.boolean, "train on the CPU even where a GPU is found")
    threads: int | None = setting(None, checks.optional(checks.integer(1)),
                                  "torch intra-op threads per process (null: torch's default, one per core)")


@dataclasses.dataclass(frozen=True)
class LoggingSettings:
    """The `logging` section."""

    every: int = setting(10, checks.integer(1), "optimiser steps between logged metrics")
    tracker: str | None = setting("tensorboard", checks.optional(checks.text), "Accelerate tracker (null: none)")


@dataclasses.dataclass(frozen=True)
class CheckpointSettings:
    """The `checkpoint` section."""

    every: int = setting(500, checks.integer(1), "optimiser steps between checkpoints")
    keep_last: int = setting(2, checks.integer(1), "the newest checkpoints kept (older ones are deleted)")


@dataclasses.dataclass(frozen=True)
class EvaluationSettings:
    """The `evaluation` section: periodic evaluation in the real environments."""

    every: int = setting(0, checks.integer(0), "optimiser steps between evaluations (0: only at the end)")
    episodes: int = setting(0, checks.integer(0), "episodes per task and target return (0: never evaluate)")
    num_envs: int = setting(4, checks.integer(1), "vector environments per task")
    max_steps: int | None = setting(None, checks.optional(checks.integer(1)),
                                    "cap on an evaluation episode's length (null: the task's own limit)")


@dataclasses.dataclass(frozen=True)
class RecipeSettings:
    """Every setting a recipe may hold, each declared once (default, check, help), in the order
    recipes are written; `DEFAULTS` and `RULES` are derived from it. A recipe itself stays a
    plain nested mapping (what recipe YAML files, `--set` overrides, the saved recipe.yaml and
    `recipe_changes` read and write)."""

    mixture: str | dict[str, float] = setting("one-per-domain", _mixture,
                                              "a mixture name (tasks/mixtures/<name>.yaml) or an inline "
                                              "{task: weight} mapping")
    reweight: dict[str, float] = setting({}, None,
                                         "{task: weight} replacing those tasks' weights in `mixture` (the file's own "
                                         "weights, before normalising), e.g. `--set reweight.mujoco/walker2d=3`; each "
                                         "must be a task of the mixture",
                                         free=True)
    datasets: dict[str, str] = setting({"default": "expert"}, None,
                                       "dataset quality per task or per domain (`mujoco: medium`); a task's own key wins, "
                                       "then its domain's, then `default`",
                                       free=True)
    temperature: float = setting(1.0, checks.number(0.0, low_open=True),
                                 "sampling temperature over the mixture weights: p_i ~ w_i ** (1 / temperature)")
    model: dict[str, Any] = setting({"preset": "small"}, None,
                                    "PDiTConfig fields on top of a size preset (`preset`: tiny / small / paper)",
                                    free=True)
    tokenizer: dict[str, Any] = setting({}, None,
                                        "UnifiedTokenizer settings on top of tokenizers/unified.json (`TOKENIZER_RULES`:"
                                        " spec, patch_size, entries_per_patch, grid_mode, max_mission_words)",
                                        free=True)
    optimizer: OptimizerSettings = section(OptimizerSettings, "AdamW with warm-up")
    training: TrainingSettings = section(TrainingSettings, "how long, how big, on what")
    logging: LoggingSettings = section(LoggingSettings, "metrics")
    checkpoint: CheckpointSettings = section(CheckpointSettings, "checkpoints (Hugging Face format + Accelerate state)")
    evaluation: EvaluationSettings = section(EvaluationSettings, "periodic evaluation in the real environments")
    heldout_fraction: float = setting(0.1, checks.number(0.0, 1.0, high_open=True),
                                      "episodes of every dataset left out of training (the seeded split of "
                                      "generalist.data.heldout_split, which `generalist evaluate --offline-metrics` "
                                      "scores); 0 trains on every episode")
    loss_weights: dict[str, float] = setting({}, None, "per-task loss weights; tasks not named weigh 1", free=True)
    counterfactual_fractions: dict[str, float] = setting(
        {}, None, "per BabyAI task: the probability that a training window is shown its episode's other mission "
        "and trained on the bot's actions for it (`counterfactual` data, generalist.data.counterfactual); "
        "tasks not named: 0", free=True)
    output_dir: str = setting("runs/default", checks.text, "the run's directory (checkpoints, logs, the final model)")


def _declared(settings: type, prefix: str = "") -> list[tuple[str, dataclasses.Field]]:
    """(dotted key, field) of every setting, sections expanded, in declaration order."""
    out: list[tuple[str, dataclasses.Field]] = []
    for field in dataclasses.fields(settings):
        if "section" in field.metadata:
            out += _declared(field.metadata["section"], f"{prefix}{field.name}.")
        else:
            out.append((f"{prefix}{field.name}", field))
    return out


def _defaults(settings: type) -> dict[str, Any]:
    values = dataclasses.asdict(settings())
    return {f.name: values[f.name] for f in dataclasses.fields(settings)}


#: Every key a recipe may hold and its default (from `RecipeSettings`).
DEFAULTS: dict[str, Any] = _defaults(RecipeSettings)

#: Mappings whose keys are free (task names, PDiTConfig fields), so `_merge` does not check them;
#: `validate_recipe` does.
_FREE_KEYS = {key for key, field in _declared(RecipeSettings) if field.metadata["free"]}

#: What every fixed recipe key must hold (the free mappings are checked in `validate_recipe`).
RULES: dict[str, checks.Check] = {key: field.metadata["check"] for key, field in _declared(RecipeSettings)
                                  if field.metadata["check"] is not None}


def settings_table() -> str:
    """A Markdown table of every recipe key: its default and what it means (docs/recipes.md)."""
    rows = ["| key | default | meaning |", "|---|---|---|"]
    for key, field in _declared(RecipeSettings):
        default = field.default if field.default is not dataclasses.MISSING else field.default_factory()
        rows.append(f"| `{key}` | `{json.dumps(default)}` | {field.metadata['help']} |")
    return "\n".join(rows) + "\n"


#: The PDiTConfig fields a recipe's `model` section may set (the task table and loss weights come
#: from `mixture` and `loss_weights`).
MODEL_KEYS = ("preset", *(f for f in FIELDS if f not in ("tasks", "task_loss_weights")))
#: What the `tokenizer` section may set (UnifiedTokenizer.from_spec arguments).
TOKENIZER_RULES: dict[str, checks.Check] = {
    "spec": checks.text,
    "patch_size": lambda v: None if v in PATCH_SIZES and not isinstance(v, bool) else f"one of {list(PATCH_SIZES)}",
    "entries_per_patch": checks.integer(1),
    "grid_mode": checks.one_of(tuple(GRID_MODES)),
    "max_mission_words": checks.integer(1),
}


def _merge(base: dict[str, Any], update: dict[str, Any], where: str) -> dict[str, Any]:
    merged = copy.deepcopy(base)
    for key, value in update.items():
        path = f"{where}.{key}" if where else key
        if key not in base and where not in _FREE_KEYS:
            raise UnknownNameError(f"recipe key {path!r} is unknown{checks.did_you_mean(key, base)} "
                                   f"(keys: {', '.join(sorted(base))})")
        if isinstance(value, dict) and isinstance(base.get(key), dict) and key != "mixture":
            merged[key] = _merge(base[key], value, path) if path not in _FREE_KEYS else {**base[key], **value}
        else:
            merged[key] = value
    return merged


def recipe_path(name_or_path: str | Path) -> Path:
    """A recipe file: an existing path, or the name of one under tasks/recipes/."""
    return named_spec_file("recipes", name_or_path, "recipe")


def parse_override(text: str) -> dict[str, Any]:
    """`a.b=value` -> {"a": {"b": value}} with the value parsed as YAML."""
    if "=" not in text:
        raise InvalidValueError(f"override {text!r} must look like dotted.key=value")
    key, raw = text.split("=", 1)
    value: Any = yaml.safe_load(raw)
    if isinstance(value, str):  # YAML 1.1 reads "1e-3" (no dot) as text; it is a number
        try:
            value = float(raw)
        except ValueError:
            pass
    for part in reversed(key.strip().split(".")):
        value = {part: value}
    return value


def load_recipe(name_or_path: str | Path | None = None, overrides: list[str] | None = None) -> dict[str, Any]:
    """The defaults, updated by the recipe file, then by each override; validated."""
    recipe = copy.deepcopy(DEFAULTS)
    if name_or_path is not None:
        with open(recipe_path(name_or_path), encoding="utf-8") as handle:
            recipe = _merge(recipe, yaml.safe_load(handle) or {}, "")
    for text in overrides or []:
        recipe = _merge(recipe, parse_override(text), "")
    validate_recipe(recipe)
    return recipe


def _value(recipe: dict[str, Any], dotted: str) -> Any:
    for part in dotted.split("."):
        recipe = recipe[part]
    return recipe


def validate_recipe(recipe: dict[str, Any]) -> None:
    """Refuse a recipe with a value of the wrong type or range, a model section that is not PDiTConfig
    fields, an unknown task or mixture, or a `datasets` / `loss_weights` / `counterfactual_fractions`
    key naming a task outside the mixture. Cheap (no data is read), so `train` runs it again on any
    recipe it is handed."""
    for dotted, check in RULES.items():
        checks.require(_value(recipe, dotted), check, f"recipe key {dotted!r}")
    model = recipe["model"]
    checks.require(model, checks.mapping_of(lambda _: None), "recipe key 'model'")
    check_fields({k: v for k, v in model.items() if k != "preset"}, label="recipe key 'model.{}'".format,
                 allowed=MODEL_KEYS)
    checks.require(model.get("preset"), checks.one_of(tuple(PRESETS)), "recipe key 'model.preset'")
    tasks = mixture_weights(recipe)  # an unknown task or mixture fails here
    checks.require(recipe["datasets"], checks.mapping_of(checks.text), "recipe key 'datasets'")
    checks.require(recipe["loss_weights"], checks.mapping_of(checks.number(0.0)), "recipe key 'loss_weights'")
    checks.require(recipe["counterfactual_fractions"], checks.mapping_of(checks.number(0.0, 1.0)),
                   "recipe key 'counterfactual_fractions'")
    checks.require(recipe["tokenizer"], checks.mapping_of(lambda _: None), "recipe key 'tokenizer'")
    for key, value in recipe["tokenizer"].items():
        if key not in TOKENIZER_RULES:
            raise UnknownNameError(f"recipe key 'tokenizer.{key}' is unknown{checks.did_you_mean(key, TOKENIZER_RULES)}"
                                   f" (keys: {', '.join(TOKENIZER_RULES)})")
        checks.require(value, TOKENIZER_RULES[key], f"recipe key 'tokenizer.{key}'")
    for section in ("datasets", "loss_weights", "counterfactual_fractions"):
        for name in recipe[section]:
            if section == "datasets" and (name == "default" or name in DOMAIN_MODALITY):
                continue
            if name not in tasks:
                raise UnknownNameError(f"recipe key '{section}.{name}' names a task that is not in the mixture "
                                       f"{list(tasks)} (a misspelt task would silently get the default)")


def mixture_weights(recipe: dict[str, Any]) -> dict[str, float]:
    """Task -> sampling weight (normalised), from the recipe's mixture and its `reweight`."""
    mixture = recipe["mixture"]
    if isinstance(mixture, dict):
        for task, w in mixture.items():
            checks.require(w, checks.number(0.0, low_open=True), f"recipe key 'mixture.{task}'")
        weights = {get_task(task).name: float(w) for task, w in mixture.items()}
        if not weights:
            raise InvalidValueError(f"recipe mixture {mixture} must give every task a positive weight")
    else:
        weights = load_mixture(mixture, normalise=False)
    reweight = recipe.get("reweight", {})  # absent from the recipe.yaml of runs older than the key
    checks.require(reweight, checks.mapping_of(checks.number(0.0, low_open=True)), "recipe key 'reweight'")
    for task, w in reweight.items():
        if task not in weights:
            raise UnknownNameError(f"recipe key 'reweight.{task}' names a task that is not in the mixture "
                                   f"{list(weights)}")
        weights[task] = float(w)
    total = sum(weights.values())
    return {task: w / total for task, w in weights.items()}


def dataset_quality(recipe: dict[str, Any], task: str) -> str:
    """The dataset quality the recipe asks for `task`: its own key, else its domain's, else `default`."""
    qualities = recipe["datasets"]
    domain = task.split("/", 1)[0]
    return qualities.get(task, qualities.get(domain, qualities.get("default", "expert")))


#: Sections a resumed run cannot take from a new recipe: the checkpoint's weights and tokenizer fix them.
STRUCTURAL = ("model", "tokenizer")
_ABSENT = "<absent>"


def _flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, dict) and key != "mixture":
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def recipe_changes(saved: dict[str, Any], new: dict[str, Any]) -> dict[str, tuple[Any, Any]]:
    """`{dotted key: (saved value, new value)}` for every key whose value differs (`output_dir`,
    the run's own location, excepted); a key only one side has shows `<absent>` on the other.
    A fixed key the saved recipe lacks reads as its default: it is a setting added after the run
    started, and every setting's default is the behaviour from before it existed."""
    old, now = {**_flatten(DEFAULTS), **_flatten(saved)}, _flatten(new)
    changed = {key: (old.get(key, _ABSENT), now.get(key, _ABSENT)) for key in sorted(set(old) | set(now))
               if key != "output_dir" and old.get(key, _ABSENT) != now.get(key, _ABSENT)}
    if set(mixture_weights(saved)) != set(mixture_weights(new)):
        changed["mixture (its tasks)"] = (list(mixture_weights(saved)), list(mixture_weights(new)))
    return changed


def structural_changes(changes: dict[str, tuple[Any, Any]]) -> list[str]:
    """The changed keys a resumed run can never honour (model shape, tokenizer, the task set)."""
    return [key for key in changes if key.split(".")[0] in STRUCTURAL or key == "mixture (its tasks)"]
