"""UnifiedTokenizer: a task's raw observation -> the modality-tagged tensors the model embeds.

The output contract (keys, dtypes, shapes) is docs/architecture.md's "Tokenizer output" table:

- image (Atari): `patches` float32 `[..., (84/P)^2, P*P]` in [0, 1]; patch r*(84/P)+c is the
  frame's rows r*P:(r+1)*P, columns c*P:(c+1)*P, flattened row-major.
- state (MuJoCo): `state_tokens` float32 `[..., ceil(D/e), e]`, the state normalised with the
  training data's per-entry mean and std, grouped `e = entries_per_patch` entries per token, the
  last group zero-padded. Std is floored at 1e-6 so a constant entry maps to 0 instead of inf/nan.
- grid (BabyAI): `cells` int64 `[..., 49, 3]` (object, colour, state ids; cell i*7+j is the
  view's `image[i, j]`, which minigrid indexes [x, y]), in cell mode one token per cell, in
  onehot mode one token per channel (the model embeds every (cell, id) pair and sums over the
  view) and in joint mode one token for the view (the model embeds every (cell, object, colour,
  state) and sums over the view), or, in plane mode, `planes` float32 `[..., 3, 49]` (each
  channel of the view one token, holding raw ids, the released code's choice); `direction` int64
  `[...]`; `mission` int64 `[..., M]` word ids (0 = PAD, 1 = UNK); `mission_mask` bool `[..., M]`, True on words.

Inputs are numpy arrays or torch tensors with any leading dims; outputs are torch tensors on the
input's device. Malformed input raises ValueError naming the task, the field and what was expected.
A mission longer than `max_mission_words` is an error (no word is ever dropped silently); an
unknown word maps to UNK and is counted in `unknown_word_counts`.

Normalisation statistics are part of the tokenizer: `save_pretrained` writes all of them to
`tokenizer_config.json` (JSON only, written atomically), and loading a tokenizer whose state task
lacks them raises `MissingNormalizationError`.
"""
from __future__ import annotations

import json
import logging
import math
import os
import re
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX, STATE_TO_IDX

from generalist._specs import spec_dir
from generalist.io import atomic_write_text
from generalist.tasks import TaskSpec, get_task

from .errors import InvalidValueError, UnknownNameError

logger = logging.getLogger(__name__)

CONFIG_NAME = "tokenizer_config.json"
PAD_ID, UNK_ID = 0, 1
PAD_TOKEN, UNK_TOKEN = "<pad>", "<unk>"
PATCH_SIZES = (6, 12, 42)  # the paper's search; all divide 84
GRID_MODES = ("cell", "plane", "onehot", "joint")
#: The grid modes whose view tokens are not cells, with their tokens' names: one per channel plane
#: (object, colour, state), or one for the whole view; `cell` mode has one token per view cell.
POOLED_GRID_TOKENS = {"plane": ("object plane", "colour plane", "state plane"),
                      "onehot": ("object plane", "colour plane", "state plane"),
                      "joint": ("view",)}
STD_FLOOR = 1e-6
N_DIRECTIONS = 4
FRAME_SIZE = 84
VIEW_SIZE = 7
#: Number of ids per BabyAI image channel (object, colour, state), from minigrid's tables.
GRID_CHANNEL_SIZES = (len(OBJECT_TO_IDX), len(COLOR_TO_IDX), len(STATE_TO_IDX))
GRID_CHANNEL_NAMES = ("object", "colour", "state")
#: The tokenizer settings that shape each modality's tokens (the others leave them unchanged):
#: two tokenizers differing only outside a task's entry tokenize that task identically.
MODALITY_SETTINGS = {"image": ("patch_size",), "state": ("entries_per_patch",), "grid": ("grid_mode", "max_mission_words")}
_WORD = re.compile(r"[^\W_]+")  # punctuation and whitespace separate words and are dropped
_MISSION_CACHE_SIZE = 65536  # distinct missions kept; the cache is emptied when full
_CONFIG_KEYS = ("patch_size", "entries_per_patch", "grid_mode", "max_mission_words", "tasks", "vocabulary", "normalization")


class MissingNormalizationError(ValueError):
    """A state task has no normalisation statistics (they come from its training dataset)."""


def _as_tensor(task: str, field: str, value: Any) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        return value
    array = np.asarray(value)
    if not array.flags.writeable:  # e.g. memory-mapped dataset columns; torch wants writable memory
        array = array.copy()
    try:
        return torch.from_numpy(array)
    except TypeError as err:
        raise ValueError(f"{task}: field '{field}' must be a numeric array, got dtype {array.dtype}") from err


def _checked(task: str, field: str, value: Any, kind: str, trailing: tuple[int, ...]) -> torch.Tensor:
    """`value` as a tensor, or ValueError unless its dtype is of `kind` ('uint8', 'float' or 'int')
    and its shape ends with `trailing`."""
    t = _as_tensor(task, field, value)
    dtype_ok = {
        "uint8": t.dtype == torch.uint8,
        "float": t.dtype.is_floating_point,
        "int": not (t.dtype.is_floating_point or t.dtype.is_complex or t.dtype == torch.bool),
    }[kind]
    shape_ok = t.ndim >= len(trailing) and tuple(t.shape[t.ndim - len(trailing):]) == trailing
    if not (dtype_ok and shape_ok):
        expected = {"uint8": "uint8", "float": "floating point", "int": "integer"}[kind]
        dims = ", ".join(["..."] + [str(d) for d in trailing])
        raise ValueError(f"{task}: field '{field}' must be {expected} of shape [{dims}], got {t.dtype} of shape {list(t.shape)}")
    return t


def _first_index(mask: torch.Tensor) -> tuple[int, ...]:
    return tuple(int(i) for i in mask.nonzero()[0].tolist())


class UnifiedTokenizer:
    """Tokenizes the raw observations of a fixed set of tasks (see the module docstring).

    Args:
        tasks: the tasks (TaskSpecs or names) this tokenizer serves.
        patch_size: Atari patch side P, one of 6, 12, 42.
        entries_per_patch: MuJoCo state entries per token (1 = the paper's one token per entry).
        grid_mode: "cell" (one token per view cell), "plane" (one token per channel plane, its raw
            ids mapped linearly), "onehot" (one token per channel plane, its cells one-hot) or
            "joint" (one token for the view, each cell's (object, colour, state) one-hot, so a
            cell's type and colour are bound before anything pools them).
        max_mission_words: BabyAI mission length M after padding; a longer mission is an error.
        vocabulary: BabyAI words by id, starting with "<pad>", "<unk>"; default tokenizers/babyai_vocab.json.
        normalization: `{task: {"mean": [...], "std": [...]}}` for state tasks (e.g. from `to_dict`).
    """

    def __init__(
        self,
        tasks: Iterable[TaskSpec | str],
        patch_size: int = 12,
        entries_per_patch: int = 1,
        grid_mode: str = "cell",
        max_mission_words: int = 32,
        vocabulary: Sequence[str] | None = None,
        normalization: Mapping[str, Mapping[str, Sequence[float]]] | None = None,
    ) -> None:
        specs = [get_task(t) for t in tasks]
        self.tasks: dict[str, TaskSpec] = {t.name: t for t in specs}
        if len(self.tasks) != len(specs):
            raise InvalidValueError(f"tasks must be distinct, got {[t.name for t in specs]}")
        if patch_size not in PATCH_SIZES:
            raise InvalidValueError(f"patch_size must be one of {PATCH_SIZES}, got {patch_size}")
        if grid_mode not in GRID_MODES:
            raise InvalidValueError(f"grid_mode must be one of {GRID_MODES}, got {grid_mode!r}")
        for name, value in (("entries_per_patch", entries_per_patch), ("max_mission_words", max_mission_words)):
            if not isinstance(value, int) or value < 1:
                raise InvalidValueError(f"{name} must be a positive integer, got {value!r}")
        self.patch_size, self.entries_per_patch = patch_size, entries_per_patch
        self.grid_mode, self.max_mission_words = grid_mode, max_mission_words
        self.vocabulary = list(vocabulary) if vocabulary is not None else _load_vocabulary(spec_dir("tokenizers") / "babyai_vocab.json")
        if self.vocabulary[:2] != [PAD_TOKEN, UNK_TOKEN] or len(set(self.vocabulary)) != len(self.vocabulary):
            raise ValueError(f"vocabulary must start with {PAD_TOKEN!r}, {UNK_TOKEN!r} and hold distinct words")
        self.word_ids = {w: i for i, w in enumerate(self.vocabulary)}
        #: How often each out-of-vocabulary mission word was seen (mapped to UNK).
        self.unknown_word_counts: Counter[str] = Counter()
        self._missions: dict[str, tuple[np.ndarray, tuple[str, ...]]] = {}
        self._normalization: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
        for task, stats in (normalization or {}).items():
            self.set_normalization(task, stats["mean"], stats["std"])

    # ----------------------------------------------------------------------------------- tasks
    def _task(self, task: TaskSpec | str) -> TaskSpec:
        name = task.name if isinstance(task, TaskSpec) else task
        if name not in self.tasks:
            raise KeyError(f"task {name!r} is not one of this tokenizer's tasks: {', '.join(self.tasks)}")
        return self.tasks[name]

    @property
    def vocab_size(self) -> int:
        return len(self.vocabulary)

    def token_spec(self, task: TaskSpec | str) -> dict[str, Any]:
        """JSON-serialisable description of `tokenize(task, ...)`'s tensors, for the model's
        embedding layers. `n_tokens` counts every observation token (grid: view + direction + words)."""
        card = self._task(task)
        if card.modality == "image":
            n = (FRAME_SIZE // self.patch_size) ** 2
            return {"modality": "image", "n_tokens": n, "token_dim": self.patch_size**2, "patch_size": self.patch_size}
        if card.modality == "state":
            e = self.entries_per_patch
            return {"modality": "state", "n_tokens": math.ceil(card.state_dim / e), "token_dim": e, "state_dim": card.state_dim}
        n_grid = len(POOLED_GRID_TOKENS.get(self.grid_mode, ())) or VIEW_SIZE * VIEW_SIZE
        return {
            "modality": "grid",
            "grid_mode": self.grid_mode,
            "n_tokens": n_grid + 1 + self.max_mission_words,
            "n_grid_tokens": n_grid,
            "plane_dim": VIEW_SIZE * VIEW_SIZE,
            "n_object": GRID_CHANNEL_SIZES[0],
            "n_color": GRID_CHANNEL_SIZES[1],
            "n_state": GRID_CHANNEL_SIZES[2],
            "n_directions": N_DIRECTIONS,
            "n_words": self.max_mission_words,
            "vocab_size": self.vocab_size,
        }

    # --------------------------------------------------------------------------- normalisation
    def set_normalization(self, task: TaskSpec | str, mean: Any, std: Any) -> None:
        """Use `mean`/`std` (length state_dim) for a state task; std is floored at 1e-6."""
        card = self._task(task)
        if card.modality != "state":
            raise ValueError(f"{card.name}: only state tasks are normalised, this one is {card.modality}")
        stats = []
        for field, value in (("mean", mean), ("std", std)):
            t = _checked(card.name, field, value, "float", (card.state_dim,))
            if t.ndim != 1 or not torch.isfinite(t).all():
                raise ValueError(f"{card.name}: field '{field}' must be {card.state_dim} finite numbers, got {t.tolist()}")
            stats.append(t.detach().to("cpu", torch.float32).clone())
        mean_t, std_t = stats
        if (std_t < 0).any():
            raise ValueError(f"{card.name}: field 'std' must be non-negative, got {std_t.tolist()}")
        self._normalization[card.name] = (mean_t, std_t.clamp_min(STD_FLOOR))

    def fit_normalization(self, task: TaskSpec | str, states: Any) -> None:
        """Set a state task's statistics from its dataset's states `[..., D]` (all leading dims
        pooled; population std, as D4RL/DT compute it)."""
        card = self._task(task)
        x = self._finite_states(card, states).reshape(-1, card.state_dim).to(torch.float64)
        if x.shape[0] == 0:
            raise ValueError(f"{card.name}: field 'state' is empty; cannot fit normalisation statistics")
        self.set_normalization(card, x.mean(0), x.std(0, correction=0))

    def get_normalization(self, task: TaskSpec | str) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, std) float32 tensors of a state task; MissingNormalizationError if unset."""
        card = self._task(task)
        if card.name not in self._normalization:
            raise MissingNormalizationError(
                f"{card.name}: no state normalisation statistics; call fit_normalization(task, dataset_states) "
                "or set_normalization(task, mean, std) (a saved tokenizer must carry them)"
            )
        return self._normalization[card.name]

    def check_normalization(self) -> None:
        """MissingNormalizationError naming every state task without statistics."""
        missing = [n for n, t in self.tasks.items() if t.modality == "state" and n not in self._normalization]
        if missing:
            raise MissingNormalizationError(
                f"no state normalisation statistics for {', '.join(missing)}; fit them on the training data "
                "(fit_normalization) before saving, or load a tokenizer that has them"
            )

    # -------------------------------------------------------------------------------- tokenize
    def tokenize(self, task: TaskSpec | str, observations: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        """Tokens of a batch of raw observations of `task` (any leading dims)."""
        card = self._task(task)
        required = tuple(card.raw_observation_spec())
        missing = [k for k in required if k not in observations]
        if missing:
            raise ValueError(f"{card.name}: observations lack field(s) {missing}; expected {list(required)}, got {list(observations)}")
        if card.modality == "image":
            return {"patches": self._patches(card, observations["frame"])}
        if card.modality == "state":
            return {"state_tokens": self._state_tokens(card, observations["state"])}
        return self._grid(card, observations)

    __call__ = tokenize

    def _patches(self, card: TaskSpec, frames: Any) -> torch.Tensor:
        x = _checked(card.name, "frame", frames, "uint8", (FRAME_SIZE, FRAME_SIZE))
        p, lead = self.patch_size, x.shape[:-2]
        n = FRAME_SIZE // p
        x = x.reshape(*lead, n, p, n, p).transpose(-3, -2)  # [..., row block, col block, p, p]
        return x.reshape(*lead, n * n, p * p).to(torch.float32).div_(255.0)

    def _finite_states(self, card: TaskSpec, states: Any) -> torch.Tensor:
        x = _checked(card.name, "state", states, "float", (card.state_dim,))
        bad = ~torch.isfinite(x)
        if bad.any():
            index = _first_index(bad)
            raise ValueError(f"{card.name}: field 'state' holds {x[index].item()} at index {index}; states must be finite")
        return x

    def _state_tokens(self, card: TaskSpec, states: Any) -> torch.Tensor:
        x = self._finite_states(card, states)
        mean, std = self.get_normalization(card)
        x = (x.to(torch.float32) - mean.to(x.device)) / std.to(x.device)
        e, d = self.entries_per_patch, card.state_dim
        n = math.ceil(d / e)
        x = torch.nn.functional.pad(x, (0, n * e - d))
        return x.reshape(*x.shape[:-1], n, e)

    def _grid(self, card: TaskSpec, observations: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        image = _checked(card.name, "image", observations["image"], "uint8", (VIEW_SIZE, VIEW_SIZE, 3))
        lead = tuple(image.shape[:-3])
        cells = image.reshape(*lead, VIEW_SIZE * VIEW_SIZE, 3).to(torch.int64)
        for channel, (size, name) in enumerate(zip(GRID_CHANNEL_SIZES, GRID_CHANNEL_NAMES)):
            bad = cells[..., channel] >= size
            if bad.any():
                index = _first_index(bad)
                raise ValueError(
                    f"{card.name}: field 'image' has {name} id {cells[..., channel][index].item()} at cell {index} "
                    f"(channel {channel}); minigrid's ids are < {size}"
                )
        direction = _checked(card.name, "direction", observations["direction"], "int", ()).to(torch.int64)
        if tuple(direction.shape) != lead:
            raise ValueError(f"{card.name}: field 'direction' must have shape {list(lead)} (the image's leading dims), got {list(direction.shape)}")
        if ((direction < 0) | (direction >= N_DIRECTIONS)).any():
            raise ValueError(f"{card.name}: field 'direction' must lie in [0, {N_DIRECTIONS}), got {direction.unique().tolist()}")
        mission = torch.from_numpy(self._mission_ids(card, observations["mission"], lead)).to(image.device)
        grid = {"cells": cells} if self.grid_mode != "plane" else {
            "planes": image.movedim(-1, -3).reshape(*lead, 3, VIEW_SIZE * VIEW_SIZE).to(torch.float32)
        }
        return {**grid, "direction": direction, "mission": mission, "mission_mask": mission != PAD_ID}

    # ------------------------------------------------------------------------------- missions
    def _mission_ids(self, card: TaskSpec, missions: Any, lead: tuple[int, ...]) -> np.ndarray:
        """int64 `[*lead, M]` word ids of a str or a nested sequence of str shaped like `lead`."""
        try:
            array = np.asarray(missions, dtype=object)
        except ValueError:  # ragged nesting
            array = None
        if array is None or array.shape != lead or not all(isinstance(m, str) for m in array.flat):
            shape = "ragged" if array is None else f"of shape {list(array.shape)}"
            raise ValueError(
                f"{card.name}: field 'mission' must be strings shaped {list(lead)} (the image's leading dims), "
                f"got {type(missions).__name__} {shape}"
            )
        rows = []
        for text in array.flat:
            ids, unknown = self._encode(card, text)
            if unknown:
                self.unknown_word_counts.update(unknown)
            rows.append(ids)
        if not rows:
            return np.zeros((*lead, self.max_mission_words), dtype=np.int64)
        return np.stack(rows).reshape(*lead, self.max_mission_words)

    def _encode(self, card: TaskSpec, text: str) -> tuple[np.ndarray, tuple[str, ...]]:
        """Padded ids and unknown words of one mission (cached: missions repeat over an episode)."""
        if text in self._missions:
            return self._missions[text]
        words = _WORD.findall(text.lower())
        if len(words) > self.max_mission_words:
            raise ValueError(
                f"{card.name}: field 'mission' has {len(words)} words, more than max_mission_words="
                f"{self.max_mission_words}: {text!r}; build the tokenizer with a larger max_mission_words"
            )
        ids = np.zeros(self.max_mission_words, dtype=np.int64)
        ids[: len(words)] = [self.word_ids.get(w, UNK_ID) for w in words]
        unknown = tuple(w for w in words if w not in self.word_ids)
        for word in sorted(set(unknown) - set(self.unknown_word_counts)):
            logger.warning("BabyAI mission word %r is not in the vocabulary; mapped to %s", word, UNK_TOKEN)
        if len(self._missions) >= _MISSION_CACHE_SIZE:
            self._missions.clear()
        self._missions[text] = (ids, unknown)
        return ids, unknown

    # -------------------------------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable settings, task cards, vocabulary and every normalisation statistic."""
        return {
            "tokenizer_class": type(self).__name__,
            "patch_size": self.patch_size,
            "entries_per_patch": self.entries_per_patch,
            "grid_mode": self.grid_mode,
            "max_mission_words": self.max_mission_words,
            "tasks": [t.to_dict() for t in self.tasks.values()],
            "vocabulary": list(self.vocabulary),
            "normalization": {
                name: {"mean": mean.tolist(), "std": std.tolist()} for name, (mean, std) in self._normalization.items()
            },
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<dict>") -> UnifiedTokenizer:
        """Inverse of `to_dict` (tasks may also be given by name); MissingNormalizationError if a
        state task lacks statistics."""
        if data.get("tokenizer_class", cls.__name__) != cls.__name__:
            raise ValueError(f"{source}: tokenizer_class is {data['tokenizer_class']!r}, expected {cls.__name__!r}")
        missing = [k for k in _CONFIG_KEYS if k not in data]
        if missing:
            raise ValueError(f"{source}: tokenizer config lacks {missing}")
        tasks = [t if isinstance(t, str) else TaskSpec.from_dict(t, source=f"{source} (tasks)") for t in data["tasks"]]
        tokenizer = cls(
            tasks,
            patch_size=data["patch_size"],
            entries_per_patch=data["entries_per_patch"],
            grid_mode=data["grid_mode"],
            max_mission_words=data["max_mission_words"],
            vocabulary=data["vocabulary"],
            normalization=data["normalization"],
        )
        tokenizer.check_normalization()
        return tokenizer

    def save_pretrained(self, save_directory: str | os.PathLike) -> Path:
        """Write `tokenizer_config.json` atomically; refuses (MissingNormalizationError) when a
        state task lacks statistics, so no checkpoint is written that cannot be loaded."""
        self.check_normalization()
        path = Path(save_directory) / CONFIG_NAME
        atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike) -> UnifiedTokenizer:
        """Load what `save_pretrained` wrote (JSON only, never a pickle)."""
        path = Path(directory) / CONFIG_NAME
        if not path.is_file():
            raise FileNotFoundError(f"no {CONFIG_NAME} in {directory}")
        with open(path, encoding="utf-8") as fh:
            return cls.from_dict(json.load(fh), source=str(path))

    @classmethod
    def from_spec(cls, tasks: Iterable[TaskSpec | str], spec: str | os.PathLike = "unified", **overrides: Any) -> UnifiedTokenizer:
        """A tokenizer with the defaults of `tokenizers/<spec>.json` (or a JSON file path);
        keyword arguments override them."""
        path = Path(spec)
        if not path.is_file():
            path = spec_dir("tokenizers") / f"{spec}.json"
        if not path.is_file():
            known = sorted(p.stem for p in spec_dir("tokenizers").glob("*.json"))
            raise UnknownNameError(f"unknown tokenizer spec {str(spec)!r}; files in tokenizers/: {', '.join(known)}")
        with open(path, encoding="utf-8") as fh:
            settings = json.load(fh)
        settings.pop("description", None)
        if "vocabulary" in settings:
            settings["vocabulary"] = _load_vocabulary(path.parent / settings["vocabulary"])
        settings.update(overrides)
        return cls(tasks, **settings)


def trim_unused_words(observations: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Drop the mission word slots that no mission of this batch uses (BabyAI only).

    Missions are padded to `max_mission_words` (32) but BabyAI's are 4 to 14 words long, so up to
    half of each grid observation's perceiving tokens would be padding. The model masks padded
    words, so the result is the same, only cheaper. This runs where the batch is made (the
    collator, the rollout), on the host, so the model's forward pass has no data-dependent shape.
    """
    if "mission_mask" not in observations:
        return dict(observations)
    used = observations["mission_mask"].reshape(-1, observations["mission_mask"].shape[-1]).any(0)
    n_words = int(used.nonzero().max()) + 1 if bool(used.any()) else 0
    return {**observations, "mission": observations["mission"][..., :n_words],
            "mission_mask": observations["mission_mask"][..., :n_words]}


def _load_vocabulary(path: Path) -> list[str]:
    with open(path, encoding="utf-8") as fh:
        return list(json.load(fh)["words"])
