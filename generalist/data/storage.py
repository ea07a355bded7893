"""Where datasets live, how they are written (atomically) and how they are read (memory-mapped).

Layout under the data directory (`GENERALIST_HOME`, default `~/.cache/generalist`):

    datasets/<domain>/<task>/<quality>/   `Dataset.save_to_disk` output, plus data_card.json
    policies/<domain>/<task>/             behaviour policies that regenerate the data

Reading goes through `EpisodeTable`, which exposes every per-step column as flat numpy views of
the memory-mapped Arrow buffers: a window of K frames touches K frames' pages, never a whole
episode, and nothing is copied into the process's heap. That is what lets an Atari dataset
larger than RAM train (the kernel pages the file in and out).

Integrity: the data card records each Arrow shard's size and SHA-256 and the dataset's task,
quality, episode and step counts. Loading checks the card against the directory and the table
(task, quality, counts, shard names and sizes: no data read) and, with `validate_data=True` (the
default), the shards' checksums and the schema's value checks. The checksum reads every byte
once (SHA-256 ran at 190-280 MB/s on this shared 2-core machine, so a 5 GB Atari dataset costs
~20 s), so a verified shard's size, mtime and inode are remembered in `.verified.json` beside
it and later loads re-hash only a shard whose file has changed since (an edit that forges the
mtime escapes that; delete `.verified.json` to force a full check). `validate_data=False` skips
the checksums and the value checks. A card written before checksums were recorded loads with a
logged warning.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import platform
import tempfile
import time
import uuid
from collections.abc import Iterable, Iterator, Mapping
from functools import cached_property
from importlib import metadata
from pathlib import Path
from typing import Any

import datasets
import numpy as np
import pyarrow as pa

from generalist.data.schema import OBSERVATION_COLUMNS, DatasetValidationError, Episode, features, validate
from generalist.errors import MissingFileError
from generalist.io import atomic_directory, atomic_write_text, explain_disk_full
from generalist.tasks import TaskSpec, get_task

logger = logging.getLogger(__name__)

DATA_CARD = "data_card.json"
#: Shards whose checksum was verified, by file identity (see the module docstring).
VERIFIED = ".verified.json"
#: Episodes the generator buffers before writing; small because one Atari episode is tens of MB.
_WRITER_BATCH_EPISODES = 8


def home() -> Path:
    """The data directory: `$GENERALIST_HOME`, default `~/.cache/generalist`."""
    return Path(os.environ.get("GENERALIST_HOME") or "~/.cache/generalist").expanduser()


def dataset_dir(task: str | TaskSpec, quality: str) -> Path:
    """`<home>/datasets/<task name>/<quality>` (the task name's `/` makes the domain a folder)."""
    return home() / "datasets" / get_task(task).name / quality


def policy_dir(task: str | TaskSpec) -> Path:
    """`<home>/policies/<task name>`: the behaviour policies a task's datasets were collected with."""
    return home() / "policies" / get_task(task).name


def dataset_name(task: str | TaskSpec, quality: str) -> str:
    """The name errors and cards use for a dataset: `<task name>/<quality>`."""
    return f"{get_task(task).name}/{quality}"


class StepColumn:
    """One per-step column of a dataset as flat numpy arrays, one per Arrow chunk (zero-copy).

    Steps of all episodes are numbered consecutively (episode order, then step order); `offsets[e]`
    is the number of episode e's first step. A gather (`take`) reads only the steps it asks for.
    """

    def __init__(self, chunks: list[np.ndarray], offsets: np.ndarray) -> None:
        self._chunks = chunks
        self._starts = np.cumsum([0] + [len(c) for c in chunks])
        self.offsets = offsets

    def __len__(self) -> int:
        return int(self._starts[-1])

    @property
    def dtype(self) -> np.dtype:
        return self._chunks[0].dtype

    @property
    def step_shape(self) -> tuple[int, ...]:
        return self._chunks[0].shape[1:]

    def chunks(self) -> Iterator[tuple[int, np.ndarray]]:
        """(number of the chunk's first step, the chunk's steps) for each chunk."""
        yield from zip(self._starts.tolist(), self._chunks)

    def to_numpy(self) -> np.ndarray:
        """Every step in one array (a copy: for small columns such as rewards or MuJoCo states)."""
        return np.concatenate(self._chunks)

    def take(self, index: np.ndarray) -> np.ndarray:
        """The steps numbered `index` (any shape), stacked: `[*index.shape, *step_shape]`."""
        index = np.asarray(index)
        if len(self._chunks) == 1:
            return self._chunks[0][index]
        which = np.searchsorted(self._starts, index, side="right") - 1
        out = np.empty(index.shape + self.step_shape, self.dtype)
        for chunk in np.unique(which):
            rows = which == chunk
            out[rows] = self._chunks[chunk][index[rows] - self._starts[chunk]]
        return out

    def episode(self, episode: int) -> np.ndarray:
        """All steps of one episode."""
        return self.take(np.arange(self.offsets[episode], self.offsets[episode + 1]))

    def locate(self, step: int) -> tuple[int, int]:
        """(episode, step within the episode) of the step numbered `step`."""
        episode = int(np.searchsorted(self.offsets, step, side="right") - 1)
        return episode, int(step - self.offsets[episode])


def _list_chunk_values(chunk: pa.Array, step_shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(offsets relative to the chunk, values [steps, *step_shape]) of one list-of-steps chunk.

    `flatten()` honours slicing and nesting without copying; `to_numpy(zero_copy_only=True)` makes
    sure the frames stay in the memory map.
    """
    lists = chunk.storage if isinstance(chunk, pa.ExtensionArray) else chunk
    offsets = lists.offsets.to_numpy().astype(np.int64)
    values = lists.flatten()
    for _ in step_shape:
        values = values.flatten()
    flat = values.to_numpy(zero_copy_only=True)
    return offsets - offsets[0], flat.reshape(-1, *step_shape)


class EpisodeTable:
    """A one-row-per-episode dataset, read through zero-copy per-step views.

    Args:
        dataset: a `datasets.Dataset` in the schema of generalist.data.schema (usually memory-mapped).
        name: the dataset's name in error messages (`<task>/<quality>`).
    """

    def __init__(self, dataset: datasets.Dataset, name: str) -> None:
        self.dataset, self.name = dataset, name
        self._table: pa.Table = dataset.data.table
        self._steps: dict[str, StepColumn] = {}

    def __reduce__(self) -> tuple[type, tuple[datasets.Dataset, str]]:
        # Pickle the dataset (by file reference for a memory-mapped one), never the numpy views.
        return EpisodeTable, (self.dataset, self.name)

    @property
    def num_episodes(self) -> int:
        return self._table.num_rows

    @property
    def column_names(self) -> list[str]:
        return self._table.column_names

    @property
    def features(self) -> datasets.Features:
        return self.dataset.features

    @cached_property
    def observation_columns(self) -> tuple[str, ...]:
        """The per-step observation columns present (T + 1 values per episode)."""
        return tuple(c for cols in OBSERVATION_COLUMNS.values() for c in cols if c in self.column_names)

    def null_episodes(self, column: str) -> np.ndarray:
        """Indices of episodes whose `column` is null (missing)."""
        nulls = self._table.column(column).is_null()
        return np.flatnonzero(nulls.to_numpy(zero_copy_only=False))

    def lengths(self, column: str) -> np.ndarray:
        """Steps per episode of a per-step column, from the list offsets (no data read)."""
        return np.diff(self.steps(column).offsets)

    def steps(self, column: str) -> StepColumn:
        """The per-step column `column` as a StepColumn (built once, cached)."""
        if column not in self._steps:
            feature = self.features[column]
            step_shape = tuple(feature.shape[1:]) if hasattr(feature, "shape") else ()
            chunks, offsets, start = [], [np.zeros(1, np.int64)], 0
            for chunk in self._table.column(column).chunks:
                local_offsets, values = _list_chunk_values(chunk, step_shape)
                chunks.append(values)
                offsets.append(start + local_offsets[1:])
                start += len(values)
            self._steps[column] = StepColumn(chunks, np.concatenate(offsets))
        return self._steps[column]

    def episode_values(self, column: str) -> list[Any]:
        """An episode-level column (`mission`, `terminated`, `truncated`, `seed`) as a Python list."""
        return self._table.column(column).to_pylist()

    def episode(self, index: int) -> Episode:
        """One episode as a dict of numpy arrays and scalars (for inspection and tests)."""
        row = {}
        for column in self.column_names:
            if isinstance(self._table.column(column).type, (pa.ListType, pa.ExtensionType)):
                row[column] = self.steps(column).episode(index)
            else:
                row[column] = self._table.column(column)[index].as_py()
        return row


class _ReturnStats:
    """Streams episodes through while counting steps and returns for the data card."""

    def __init__(self) -> None:
        self.returns: list[float] = []
        self.steps = self.terminated = 0

    def watch(self, episodes: Iterable[Episode]) -> Iterator[Episode]:
        for episode in episodes:
            self.returns.append(float(np.sum(episode["rewards"], dtype=np.float64)))
            self.steps += len(episode["actions"])
            self.terminated += bool(episode["terminated"])
            yield episode

    def card(self) -> dict[str, Any]:
        r = np.asarray(self.returns)
        return {
            "episodes": len(r),
            "steps": self.steps,
            "terminated_episodes": self.terminated,
            "return": {"mean": float(r.mean()), "std": float(r.std()), "min": float(r.min()), "max": float(r.max())},
        }


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for package in ("generalist", "gymnasium", "ale-py", "mujoco", "minigrid", "stable-baselines3", "torch", "datasets"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            continue
    return out


def save_episodes(task: str | TaskSpec, quality: str, episodes: Iterable[Episode], card: Mapping[str, Any],
                  counterfactual: bool = False) -> Path:
    """Write `episodes` as the (task, quality) dataset with its data card; returns its directory.

    Episodes are streamed to disk (never all held in memory), the result is validated like any
    load, and the directory appears atomically: a crash or a bad episode leaves any previous
    dataset in place. `card` adds the collector's facts (source policy, seed, command, sizes) to
    the counts and return statistics computed here.
    """
    task = get_task(task)
    stats = _ReturnStats()
    target = dataset_dir(task, quality)
    target.parent.mkdir(parents=True, exist_ok=True)
    with explain_disk_full(f"dataset {dataset_name(task, quality)}", target), atomic_directory(target) as staging, \
            tempfile.TemporaryDirectory(prefix=".cache-", dir=target.parent) as cache:
        generated = datasets.Dataset.from_generator(
            lambda: stats.watch(episodes), features=features(task, counterfactual), cache_dir=cache,
            fingerprint=uuid.uuid4().hex, writer_batch_size=_WRITER_BATCH_EPISODES)
        if not stats.returns:
            raise ValueError(f"dataset {dataset_name(task, quality)!r}: no episodes to save")
        generated.save_to_disk(str(staging))
        del generated
        validate(EpisodeTable(datasets.load_from_disk(str(staging)), dataset_name(task, quality)), task)
        full_card = {"task": task.name, "quality": quality, **card, **stats.card(), "shards": shard_checksums(staging),
                     "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "versions": _versions()}
        (staging / DATA_CARD).write_text(json.dumps(full_card, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return target


def load_episodes(task: str | TaskSpec, quality: str, validate_data: bool = True) -> EpisodeTable:
    """The (task, quality) dataset, memory-mapped and checked against its data card; with
    `validate_data` also its shard checksums and every value (DatasetValidationError if bad)."""
    task = get_task(task)
    directory = dataset_dir(task, quality)
    if not (directory / DATA_CARD).is_file():
        raise MissingFileError(
            f"no dataset {dataset_name(task, quality)!r} at {directory}; create it with "
            f"`generalist collect --task {task.name} --quality {quality}` (GENERALIST_HOME={home()})")
    card = load_card(task, quality)
    name = dataset_name(task, quality)
    check_shards(directory, card, name, checksums=validate_data)
    table = EpisodeTable(datasets.load_from_disk(str(directory)), name)
    if validate_data:
        validate(table, task)  # first: the card's step count needs a well-formed actions column
    check_card(table, card, task, quality)
    return table


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()


def shard_checksums(directory: Path) -> dict[str, dict[str, Any]]:
    """`{shard file name: {"bytes", "sha256"}}` of a saved dataset's Arrow shards."""
    return {p.name: {"bytes": p.stat().st_size, "sha256": _sha256(p)} for p in sorted(directory.glob("*.arrow"))}


def check_shards(directory: Path, card: Mapping[str, Any], name: str, checksums: bool = True) -> None:
    """The shards on disk are those of the card, with its sizes and (when `checksums`) its SHA-256."""
    recorded = card.get("shards")
    if recorded is None:
        logger.warning("dataset %r: its data card records no shard checksums (written before they were); "
                       "its shards are not verified. Collect it again to add them.", name)
        return
    present = sorted(p.name for p in directory.glob("*.arrow"))
    if present != sorted(recorded):
        raise DatasetValidationError(name, None, "shards", f"the directory holds {present}, the data card lists "
                                     f"{sorted(recorded)}")
    verified = _read_verified(directory)
    stamps = {}
    for shard, facts in recorded.items():
        path = directory / shard
        stat = path.stat()
        if stat.st_size != facts["bytes"]:
            raise DatasetValidationError(name, None, "shards", f"{shard} has {stat.st_size} bytes, the data "
                                         f"card says {facts['bytes']}: the file was changed or truncated")
        stamps[shard] = [facts["sha256"], stat.st_size, stat.st_mtime_ns, stat.st_ino]
        if checksums and verified.get(shard) != stamps[shard] and _sha256(path) != facts["sha256"]:
            raise DatasetValidationError(name, None, "shards", f"{shard} does not match the SHA-256 in the data card: "
                                         "the file was changed after collection")
    if checksums and stamps != verified:
        try:
            atomic_write_text(directory / VERIFIED, json.dumps(stamps))
        except OSError as error:  # a read-only dataset is verified on every load instead
            logger.info("dataset %r: cannot remember its verified checksums (%s)", name, error)


def _read_verified(directory: Path) -> dict[str, Any]:
    try:
        return json.loads((directory / VERIFIED).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def check_card(table: EpisodeTable, card: Mapping[str, Any], task: TaskSpec, quality: str) -> None:
    """The card's task, quality, episode and step counts are those of the directory and the table."""
    steps = int(table.steps("actions").offsets[-1])
    facts = {"task": task.name, "quality": quality, "episodes": table.num_episodes, "steps": steps}
    for key, actual in facts.items():
        if card.get(key) != actual:
            raise DatasetValidationError(table.name, None, f"{DATA_CARD}:{key}",
                                         f"the card says {card.get(key)!r}, the dataset holds {actual!r}")


def load_dataset(task: str | TaskSpec, quality: str, validate_data: bool = True) -> datasets.Dataset:
    """The (task, quality) dataset as a memory-mapped `datasets.Dataset`, validated on load."""
    return load_episodes(task, quality, validate_data).dataset


def load_card(task: str | TaskSpec, quality: str) -> dict[str, Any]:
    """The data card written beside the (task, quality) dataset."""
    with open(dataset_dir(task, quality) / DATA_CARD, encoding="utf-8") as handle:
        return json.load(handle)


__all__ = ["DATA_CARD", "EpisodeTable", "StepColumn", "dataset_dir", "dataset_name", "home", "load_card",
           "load_dataset", "load_episodes", "policy_dir", "save_episodes"]
