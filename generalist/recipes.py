"""Training recipes: YAML files under tasks/recipes/ (or any path), with command-line overrides.

A recipe is a nested mapping; every key it may hold is in `DEFAULTS`, and an unknown key is an
error (a typo must not silently train with a default). Overrides are `dotted.key=value` strings
whose value is parsed as YAML, e.g. `training.steps=200` or `model.variant=dt`.

`load_recipe` checks the whole recipe before anything is written: every value's type and range
(`RULES`; `training.steps=5.5` and `training.cpu=maybe` are refused), the `model` section as
PDiTConfig fields (`model.n_layer` is refused, naming `n_layers`), and every task named by
`datasets` or `loss_weights` must be a task of the mixture.
"""
from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml

from . import checks
from ._specs import spec_dir
from .configuration_pdit import FIELDS, PRESETS, check_fields
from .errors import InvalidValueError, MissingFileError, UnknownNameError
from .tasks import get_task, load_mixture
from .tokenization import GRID_MODES, PATCH_SIZES

#: `training.mixed_precision`: bf16 autocast (the default: measured several times faster on this
#: class of CPU with equal learning, docs/performance.md), fp32 (also spelt "no", Accelerate's name)
#: or fp16.
MIXED_PRECISIONS = ("bf16", "fp32", "no", "fp16")

DEFAULTS: dict[str, Any] = {
    # A mixture name (tasks/mixtures/<name>.yaml) or an inline {task: weight} mapping.
    "mixture": "one-per-domain",
    # Dataset quality per task ("default" applies to the tasks not named).
    "datasets": {"default": "expert"},
    # Sampling temperature over the mixture weights: p_i ~ w_i ** (1 / temperature).
    "temperature": 1.0,
    # PDiTConfig fields on top of a size preset (tiny / small / paper).
    "model": {"preset": "small"},
    # UnifiedTokenizer settings on top of tokenizers/unified.json (patch_size, grid_mode, ...).
    "tokenizer": {},
    "optimizer": {"lr": 3e-4, "weight_decay": 1e-4, "betas": [0.9, 0.999], "warmup_steps": 100,
                  "schedule": "cosine", "grad_clip": 0.25},
    "training": {"steps": 1000, "batch_size": 64, "grad_accum": 1, "mixed_precision": "bf16", "seed": 0,
                 # "single_task" micro-batches (one task per step) measured faster per window than
                 # "mixed" ones (docs/data.md), so they are the default.
                 "batching": "single_task", "num_workers": 0, "cpu": False,
                 # torch intra-op threads per process (null: torch's default, one per core).
                 "threads": None},
    "logging": {"every": 10, "tracker": "tensorboard"},
    "checkpoint": {"every": 500, "keep_last": 2},
    # Periodic evaluation in the real environments (every 0: only at the end, episodes 0: never).
    "evaluation": {"every": 0, "episodes": 0, "num_envs": 4, "max_steps": None},
    # Episodes of every dataset left out of training (the seeded split of generalist.data.heldout_split,
    # which `generalist evaluate --offline-metrics` scores); 0 trains on every episode.
    "heldout_fraction": 0.1,
    # Per-task loss weights; tasks not named weigh 1.
    "loss_weights": {},
    "output_dir": "runs/default",
}

# Mappings whose keys are free (task names, PDiTConfig fields), so `_merge` does not check them;
# `validate_recipe` does.
_FREE_KEYS = {"datasets", "model", "tokenizer", "loss_weights"}


def _betas(value: Any) -> str | None:
    ok = isinstance(value, list) and len(value) == 2 and all(checks.number(0.0, 1.0, high_open=True)(b) is None
                                                             for b in value)
    return None if ok else "a list of two numbers in [0, 1)"


def _mixture(value: Any) -> str | None:
    return None if isinstance(value, (str, dict)) else "a mixture name or a {task: weight} mapping"


#: What every fixed recipe key must hold (the free mappings are checked in `validate_recipe`).
RULES: dict[str, checks.Check] = {
    "mixture": _mixture,
    "temperature": checks.number(0.0, low_open=True),
    "optimizer.lr": checks.number(0.0, low_open=True),
    "optimizer.weight_decay": checks.number(0.0),
    "optimizer.betas": _betas,
    "optimizer.warmup_steps": checks.integer(0),
    "optimizer.schedule": checks.one_of(("cosine", "constant")),
    "optimizer.grad_clip": checks.number(0.0, low_open=True),
    "training.steps": checks.integer(1),
    "training.batch_size": checks.integer(1),
    "training.grad_accum": checks.integer(1),
    "training.mixed_precision": lambda value: (
        "one of ['bf16', 'fp32', 'fp16'] (a bare no in YAML reads as false: write fp32)" if isinstance(value, bool)
        else checks.one_of(MIXED_PRECISIONS)(value)),
    "training.seed": checks.integer(0),
    "training.batching": checks.one_of(("single_task", "mixed")),
    "training.num_workers": checks.integer(0),
    "training.cpu": checks.boolean,
    "training.threads": checks.optional(checks.integer(1)),
    "logging.every": checks.integer(1),
    "logging.tracker": checks.optional(checks.text),
    "checkpoint.every": checks.integer(1),
    "checkpoint.keep_last": checks.integer(1),
    "evaluation.every": checks.integer(0),
    "evaluation.episodes": checks.integer(0),
    "evaluation.num_envs": checks.integer(1),
    "evaluation.max_steps": checks.optional(checks.integer(1)),
    "heldout_fraction": checks.number(0.0, 1.0, high_open=True),
    "output_dir": checks.text,
}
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
    path = Path(name_or_path)
    if path.is_file():
        return path
    named = spec_dir("tasks") / "recipes" / f"{name_or_path}.yaml"
    if named.is_file():
        return named
    known = sorted(p.stem for p in (spec_dir("tasks") / "recipes").glob("*.yaml"))
    raise MissingFileError(f"no recipe {str(name_or_path)!r}: not a file, and not one of {known}")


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
    fields, an unknown task or mixture, or a `datasets` / `loss_weights` key naming a task outside
    the mixture. Cheap (no data is read), so `train` runs it again on any recipe it is handed."""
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
    checks.require(recipe["tokenizer"], checks.mapping_of(lambda _: None), "recipe key 'tokenizer'")
    for key, value in recipe["tokenizer"].items():
        if key not in TOKENIZER_RULES:
            raise UnknownNameError(f"recipe key 'tokenizer.{key}' is unknown{checks.did_you_mean(key, TOKENIZER_RULES)}"
                                   f" (keys: {', '.join(TOKENIZER_RULES)})")
        checks.require(value, TOKENIZER_RULES[key], f"recipe key 'tokenizer.{key}'")
    for section in ("datasets", "loss_weights"):
        for name in recipe[section]:
            if section == "datasets" and name == "default":
                continue
            if name not in tasks:
                raise UnknownNameError(f"recipe key '{section}.{name}' names a task that is not in the mixture "
                                       f"{list(tasks)} (a misspelt task would silently get the default)")


def mixture_weights(recipe: dict[str, Any]) -> dict[str, float]:
    """Task -> sampling weight (normalised), from the recipe's mixture."""
    mixture = recipe["mixture"]
    if isinstance(mixture, dict):
        for task, w in mixture.items():
            checks.require(w, checks.number(0.0, low_open=True), f"recipe key 'mixture.{task}'")
        weights = {get_task(task).name: float(w) for task, w in mixture.items()}
        if not weights:
            raise InvalidValueError(f"recipe mixture {mixture} must give every task a positive weight")
        total = sum(weights.values())
        return {task: w / total for task, w in weights.items()}
    return load_mixture(mixture)


def dataset_quality(recipe: dict[str, Any], task: str) -> str:
    """The dataset quality the recipe asks for `task`."""
    qualities = recipe["datasets"]
    return qualities.get(task, qualities.get("default", "expert"))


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
    the run's own location, excepted); a key only one side has shows `<absent>` on the other."""
    old, now = _flatten(saved), _flatten(new)
    changed = {key: (old.get(key, _ABSENT), now.get(key, _ABSENT)) for key in sorted(set(old) | set(now))
               if key != "output_dir" and old.get(key, _ABSENT) != now.get(key, _ABSENT)}
    if set(mixture_weights(saved)) != set(mixture_weights(new)):
        changed["mixture (its tasks)"] = (list(mixture_weights(saved)), list(mixture_weights(new)))
    return changed


def structural_changes(changes: dict[str, tuple[Any, Any]]) -> list[str]:
    """The changed keys a resumed run can never honour (model shape, tokenizer, the task set)."""
    return [key for key in changes if key.split(".")[0] in STRUCTURAL or key == "mixture (its tasks)"]
