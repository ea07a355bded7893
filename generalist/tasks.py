"""Task cards: the typed, validated description of every task the agent knows.

A task card is a YAML file under `tasks/<domain>/<name>.yaml` (fields documented in docs/tasks.md);
its task name is `<domain>/<name>`, so the file path and the name can never disagree. Cards are
data so that adding a task needs no code; this module turns them into frozen dataclasses and
rejects a malformed card at load time, naming the file and the field, rather than deep inside a
training run. Mixtures (`tasks/mixtures/*.yaml`) name tasks with relative weights.

`TaskSpec.to_dict()` / `TaskSpec.from_dict()` round-trip a card through JSON, which is how the
model config and the tokenizer carry their tasks inside a checkpoint.
"""
from __future__ import annotations

import copy
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from generalist._specs import spec_dir
from generalist.errors import InvalidValueError, MissingFileError, UnknownNameError

#: The modality of each domain's observations (docs/architecture.md, "Raw observations").
DOMAIN_MODALITY: dict[str, str] = {"atari": "image", "mujoco": "state", "babyai": "grid"}

_MISSING = object()


class _Fields:
    """Reads the fields of one mapping of a card, with errors that name the file and the field.

    `done()` rejects fields nobody read, so a typo in a card (`retrun_scale`) fails loudly instead
    of silently falling back to nothing.
    """

    def __init__(self, data: Any, source: str, prefix: str = "") -> None:
        if not isinstance(data, Mapping):
            where = prefix.rstrip(".") or "the card"
            raise InvalidValueError(f"{source}: {where} must be a mapping, got {type(data).__name__}")
        self.data, self.source, self.prefix, self.read = data, source, prefix, set()

    def error(self, field: str, message: str) -> InvalidValueError:
        return InvalidValueError(f"{self.source}: field '{self.prefix}{field}' {message}")

    def get(self, field: str, kind: type | tuple[type, ...], default: Any = _MISSING) -> Any:
        self.read.add(field)
        if field not in self.data or self.data[field] is None:
            if default is _MISSING:
                raise self.error(field, "is missing")
            return default
        value = self.data[field]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(value, bool) and kind is not bool or not isinstance(value, kind):
            expected = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
            raise self.error(field, f"must be {expected}, got {value!r}")
        return value

    def positive_int(self, field: str) -> int:
        value = self.get(field, int)
        if value <= 0:
            raise self.error(field, f"must be a positive integer, got {value}")
        return value

    def sub(self, field: str) -> _Fields:
        return _Fields(self.get(field, Mapping), self.source, f"{self.prefix}{field}.")

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.read)
        if unknown:
            raise InvalidValueError(f"{self.source}: unknown field(s) {[self.prefix + u for u in unknown]}")


def _as_numpy(values: Any) -> np.ndarray:
    """numpy view of a numpy array, torch tensor or nested list (tasks.py does not import torch)."""
    if hasattr(values, "detach"):
        values = values.detach().cpu().numpy()
    return np.asarray(values)


@dataclass(frozen=True)
class ActionSpec:
    """A task's action space: `n` discrete actions, or a `dim`-vector bounded by `low`/`high`.

    Bounds are stored per dimension (a card may give one scalar for all of them).
    """

    kind: Literal["discrete", "continuous"]
    n: int | None = None
    dim: int | None = None
    low: tuple[float, ...] | None = None
    high: tuple[float, ...] | None = None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<dict>", prefix: str = "action_space.") -> ActionSpec:
        """Build from a card's `action_space` mapping (`type: discrete, n` or `type: continuous, dim, low, high`)."""
        f = _Fields(data, source, prefix)
        kind = f.get("type", str)
        if kind == "discrete":
            spec = cls(kind="discrete", n=f.positive_int("n"))
        elif kind == "continuous":
            dim = f.positive_int("dim")
            low, high = (cls._bounds(f, key, dim) for key in ("low", "high"))
            if any(lo >= hi for lo, hi in zip(low, high)):
                raise f.error("low", f"must be below 'high' in every dimension, got {low} and {high}")
            spec = cls(kind="continuous", dim=dim, low=low, high=high)
        else:
            raise f.error("type", f"must be 'discrete' or 'continuous', got {kind!r}")
        f.done()
        return spec

    @staticmethod
    def _bounds(f: _Fields, key: str, dim: int) -> tuple[float, ...]:
        value = f.get(key, (int, float, list))
        values = [float(v) for v in value] if isinstance(value, list) else [float(value)] * dim
        if len(values) != dim or not all(math.isfinite(v) for v in values):
            raise f.error(key, f"must be one finite number or {dim} of them, got {value!r}")
        return tuple(values)

    def to_dict(self) -> dict[str, Any]:
        if self.kind == "discrete":
            return {"type": "discrete", "n": self.n}
        return {"type": "continuous", "dim": self.dim, "low": list(self.low), "high": list(self.high)}

    def validate(self, actions: Any, task: str) -> None:
        """Raise ValueError (naming `task`, the field 'actions' and the expected range) unless every
        action is valid. Never clips: an out-of-range action is a bug upstream, not noise to hide."""
        a = _as_numpy(actions)
        if self.kind == "discrete":
            if not np.issubdtype(a.dtype, np.integer):
                raise InvalidValueError(f"{task}: field 'actions' must hold integers in [0, {self.n}), got dtype {a.dtype}")
            if a.size and (a.min() < 0 or a.max() >= self.n):
                raise InvalidValueError(
                    f"{task}: field 'actions' must hold integers in [0, {self.n}), got values in [{a.min()}, {a.max()}]"
                )
            return
        if not np.issubdtype(a.dtype, np.floating) or a.ndim == 0 or a.shape[-1] != self.dim:
            raise InvalidValueError(
                f"{task}: field 'actions' must be floats of shape [..., {self.dim}], got {a.dtype} {list(a.shape)}"
            )
        low, high = np.asarray(self.low), np.asarray(self.high)
        bad = ~np.isfinite(a) | (a < low) | (a > high)
        if bad.any():
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            raise InvalidValueError(
                f"{task}: field 'actions' must lie in [{list(self.low)}, {list(self.high)}] and be finite; "
                f"index {index} holds {a[index]}"
            )


@dataclass(frozen=True)
class EvalProtocol:
    """How a task is evaluated: number of episodes, the return targets conditioned on, and seeds.

    Episode i uses seed `seed_base + i`, the same for every model, so scores are comparable. The
    cards use a base far above the small seeds data collectors use, so evaluation episodes are not
    training episodes.
    """

    episodes: int
    target_returns: tuple[float, ...]
    seed_base: int

    @property
    def seeds(self) -> list[int]:
        return [self.seed_base + i for i in range(self.episodes)]

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<dict>") -> EvalProtocol:
        f = _Fields(data, source, "evaluation.")
        targets = f.get("target_returns", list)
        if not targets or not all(isinstance(t, (int, float)) and not isinstance(t, bool) for t in targets):
            raise f.error("target_returns", f"must be a non-empty list of numbers, got {targets!r}")
        protocol = cls(f.positive_int("episodes"), tuple(float(t) for t in targets), f.get("seed_base", int))
        f.done()
        return protocol

    def to_dict(self) -> dict[str, Any]:
        return {"episodes": self.episodes, "target_returns": list(self.target_returns), "seed_base": self.seed_base}


@dataclass(frozen=True)
class References:
    """Reference returns for normalised scores, and where they come from.

    `measured_random` is a uniform random policy's mean return measured here through the
    evaluation harness on the card's own environment, kept beside a `random` taken from elsewhere
    (MuJoCo: D4RL's v2 minimum, for comparability with published scores) so the gap is visible.
    """

    random: float
    source: str
    expert: float | None = None
    human: float | None = None
    measured_random: float | None = None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<dict>") -> References:
        f = _Fields(data, source, "references.")
        refs = cls(
            random=f.get("random", float),
            source=f.get("source", str),
            expert=f.get("expert", float, None),
            human=f.get("human", float, None),
            measured_random=f.get("measured_random", float, None),
        )
        f.done()
        return refs

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"random": self.random}
        out.update({k: v for k, v in (("expert", self.expert), ("human", self.human),
                                      ("measured_random", self.measured_random)) if v is not None})
        out["source"] = self.source
        return out


@dataclass(frozen=True)
class TaskSpec:
    """One task: how to build its environment, what it observes and does, and how it is scored.

    `observation` holds the domain's shape facts from the card (`frame_shape` for Atari,
    `state_dim` and optional per-entry `entries` names for MuJoCo, `image_shape` for BabyAI);
    `raw_observation_spec()` turns them into the raw-observation contract of docs/architecture.md.
    """

    name: str
    domain: str
    env_id: str
    env_kwargs: dict[str, Any]
    modality: str
    observation: dict[str, Any]
    action_space: ActionSpec
    return_scale: float
    max_episode_steps: int
    max_timestep: int
    evaluation: EvalProtocol
    references: References

    def __hash__(self) -> int:  # the dict fields are unhashable; a task is identified by its name
        return hash(self.name)

    @property
    def state_dim(self) -> int:
        """Length of the MuJoCo state vector."""
        if self.modality != "state":
            raise AttributeError(f"{self.name} is a {self.modality} task and has no state_dim")
        return self.observation["state_dim"]

    def raw_observation_spec(self) -> dict[str, tuple[tuple[int, ...], str]]:
        """`{key: (shape, dtype)}` of one raw observation (no batch dims), the environments' and
        datasets' contract. BabyAI's mission is a string ('str', shape ())."""
        if self.modality == "image":
            return {"frame": (tuple(self.observation["frame_shape"]), "uint8")}
        if self.modality == "state":
            return {"state": ((self.state_dim,), "float32")}
        return {"image": (tuple(self.observation["image_shape"]), "uint8"), "direction": ((), "int64"), "mission": ((), "str")}

    def normalized_score(self, ret: float | np.ndarray) -> float | np.ndarray:
        """100 * (ret - random) / (reference - random): the human score for Atari (the DQN
        convention), the expert score for MuJoCo (D4RL) and BabyAI (the maximum return)."""
        key = "human" if self.domain == "atari" else "expert"
        reference = getattr(self.references, key)
        if reference is None:
            raise InvalidValueError(f"{self.name}: references.{key} is needed for a normalised score and is missing")
        score = 100.0 * (np.asarray(ret, dtype=np.float64) - self.references.random) / (reference - self.references.random)
        return float(score) if score.ndim == 0 else score

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form, the same fields as the YAML card."""
        return {
            "name": self.name,
            "domain": self.domain,
            "env_id": self.env_id,
            "env_kwargs": copy.deepcopy(self.env_kwargs),
            "modality": self.modality,
            "observation": copy.deepcopy(self.observation),
            "action_space": self.action_space.to_dict(),
            "return_scale": self.return_scale,
            "max_episode_steps": self.max_episode_steps,
            "max_timestep": self.max_timestep,
            "evaluation": self.evaluation.to_dict(),
            "references": self.references.to_dict(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<dict>") -> TaskSpec:
        """Validate a card (a parsed YAML file or a `to_dict()` output); errors name `source` and the field."""
        f = _Fields(data, source)
        name, domain = f.get("name", str), f.get("domain", str)
        if domain not in DOMAIN_MODALITY:
            raise f.error("domain", f"must be one of {sorted(DOMAIN_MODALITY)}, got {domain!r}")
        if not name.startswith(domain + "/"):
            raise f.error("name", f"must be '{domain}/<name>', got {name!r}")
        modality = f.get("modality", str)
        if modality != DOMAIN_MODALITY[domain]:
            raise f.error("modality", f"must be {DOMAIN_MODALITY[domain]!r} for domain {domain!r}, got {modality!r}")
        action_space = ActionSpec.from_dict(f.get("action_space", Mapping), source)
        if domain == "mujoco" and action_space.kind != "continuous" or domain != "mujoco" and action_space.kind != "discrete":
            raise f.error("action_space.type", f"{action_space.kind!r} does not fit domain {domain!r}")
        return_scale = f.get("return_scale", float)
        if not return_scale > 0:
            raise f.error("return_scale", f"must be positive, got {return_scale}")
        spec = cls(
            name=name,
            domain=domain,
            env_id=f.get("env_id", str),
            env_kwargs=copy.deepcopy(dict(f.get("env_kwargs", Mapping, {}))),
            modality=modality,
            observation=_observation(f.sub("observation"), modality),
            action_space=action_space,
            return_scale=return_scale,
            max_episode_steps=f.positive_int("max_episode_steps"),
            max_timestep=f.positive_int("max_timestep"),
            evaluation=EvalProtocol.from_dict(f.get("evaluation", Mapping), source),
            references=References.from_dict(f.get("references", Mapping), source),
        )
        f.done()
        if domain == "atari" and spec.references.human is None:
            raise f.error("references.human", "is missing (Atari scores are human-normalised)")
        if domain != "atari" and spec.references.expert is None:
            raise f.error("references.expert", "is missing")
        return spec


def _shape(f: _Fields, field: str, expected: tuple[int, ...]) -> list[int]:
    value = f.get(field, list)
    if tuple(value) != expected:
        raise f.error(field, f"must be {list(expected)} (the fixed tokenizer contract), got {value!r}")
    return list(value)


def _observation(f: _Fields, modality: str) -> dict[str, Any]:
    """Validate the modality-specific `observation` block of a card."""
    if modality == "image":
        obs: dict[str, Any] = {"frame_shape": _shape(f, "frame_shape", (84, 84))}
    elif modality == "grid":
        obs = {"image_shape": _shape(f, "image_shape", (7, 7, 3))}
    else:
        obs = {"state_dim": f.positive_int("state_dim")}
        entries = f.get("entries", list, None)
        if entries is not None:
            if len(entries) != obs["state_dim"] or not all(isinstance(e, str) for e in entries):
                raise f.error("entries", f"must be {obs['state_dim']} names (one per state entry), got {entries!r}")
            obs["entries"] = list(entries)
    f.done()
    return obs


def _load_yaml(path: Path) -> Any:
    with open(path, encoding="utf-8") as fh:
        return yaml.safe_load(fh)


@functools.lru_cache(maxsize=1)
def _registry() -> dict[str, TaskSpec]:
    """All task cards under tasks/<domain>/, loaded and validated once per process."""
    root = spec_dir("tasks")
    tasks: dict[str, TaskSpec] = {}
    for domain in DOMAIN_MODALITY:
        for path in sorted((root / domain).glob("*.yaml")):
            spec = TaskSpec.from_dict(_load_yaml(path), source=str(path))
            expected = f"{domain}/{path.stem}"
            if spec.name != expected:
                raise InvalidValueError(f"{path}: field 'name' must be {expected!r} (the card's path), got {spec.name!r}")
            tasks[spec.name] = spec
    return tasks


def list_tasks(domain: str | None = None) -> list[str]:
    """Sorted names of every task card, optionally of one domain."""
    if domain is not None and domain not in DOMAIN_MODALITY:
        raise InvalidValueError(f"unknown domain {domain!r}; expected one of {sorted(DOMAIN_MODALITY)}")
    return sorted(n for n, t in _registry().items() if domain is None or t.domain == domain)


def get_task(name: str | TaskSpec) -> TaskSpec:
    """The TaskSpec called `name` (a TaskSpec passes through, so callers accept either)."""
    if isinstance(name, TaskSpec):
        return name
    try:
        return _registry()[name]
    except KeyError:
        raise UnknownNameError(f"unknown task {name!r}; known tasks: {', '.join(list_tasks())}") from None


def list_mixtures() -> list[str]:
    """Names of the mixtures under tasks/mixtures/."""
    return sorted(p.stem for p in (spec_dir("tasks") / "mixtures").glob("*.yaml"))


def load_mixture(name_or_path: str | Path, normalise: bool = True) -> dict[str, float]:
    """Task weights of a mixture, normalised to sum to 1 (or as the file writes them, with
    `normalise=False`), in the file's order.

    `name_or_path` is a mixture name (`tasks/mixtures/<name>.yaml`) or a path to a YAML file with
    `name` and `tasks: {task_name: weight}`. Every task must be a known card and every weight a
    positive finite number.
    """
    path = Path(name_or_path)
    if not path.is_file():
        if path.suffix in (".yaml", ".yml") or path.name != str(name_or_path):
            raise MissingFileError(f"mixture file {str(name_or_path)!r} does not exist")
        path = spec_dir("tasks") / "mixtures" / f"{name_or_path}.yaml"
        if not path.is_file():
            raise UnknownNameError(f"unknown mixture {str(name_or_path)!r}; known mixtures: {', '.join(list_mixtures())}")
    f = _Fields(_load_yaml(path), str(path))
    f.get("name", str)
    weights = f.sub("tasks")
    out: dict[str, float] = {}
    for task in weights.data:
        weight = weights.get(task, float)
        if task not in _registry():
            raise weights.error(task, f"is not a known task; known tasks: {', '.join(list_tasks())}")
        if not (math.isfinite(weight) and weight > 0):
            raise weights.error(task, f"must have a positive finite weight, got {weight}")
        out[task] = weight
    f.done()
    if not out:
        raise f.error("tasks", "must name at least one task")
    total = sum(out.values()) if normalise else 1.0
    return {task: weight / total for task, weight in out.items()}
