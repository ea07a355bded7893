"""The episode schema of every offline dataset, and its validation on load.

One row per episode (docs/data.md, "Episode schema"). An episode of T steps stores **T + 1 observations**
(the last one is the observation after the final action, as Minari stores it, so offline RL can
bootstrap from it) and T actions and rewards. `terminated` / `truncated` say how the episode
ended; only its last step can end it. `seed` is the `reset` seed that produced the episode (-1
when unknown, e.g. episodes cut from a replay buffer), so single episodes can be regenerated.
`first_step` is the environment's step count at the row's first observation: 0 for a row
recorded from its reset, k for a handover row whose bot took over at step k, so the timesteps a
model is trained on are the ones the harness shows it. Datasets written before the column existed
lack it, and their rows read as starting at 0 (`first_steps`).

BabyAI's `counterfactual` datasets add two columns (`generalist.data.counterfactual`): the episode
column `counterfactual_mission` (str), another mission of the layout, and the per-step
`counterfactual_actions` (int64 [T]), the bot's action at each step's state for that mission (-1
where the bot cannot plan for it there, e.g. its object is being carried). Other datasets lack them.

| domain | observation columns (T + 1 rows)          | episode columns |
|--------|-------------------------------------------|-----------------|
| atari  | `frame` uint8 [84, 84]                     |                 |
| mujoco | `state` float32 [D]                        |                 |
| babyai | `image` uint8 [7, 7, 3], `direction` int64 | `mission` str   |

plus `actions` (int64 [T] or float32 [T, A]), `rewards` float32 [T] and the episode columns
`terminated`, `truncated` (bool), `seed` and `first_step` (int64) in every domain. BabyAI's
mission is fixed for an episode, so it is stored once instead of T + 1 times.

Validation never drops, clips or repairs anything: a bad episode is a bug in a collector, and
training on silently altered data would hide it. Every error names the dataset, the episode and
the field.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import datasets
import numpy as np

from generalist.errors import UserError
from generalist.tasks import TaskSpec
from generalist.tokenization import GRID_CHANNEL_NAMES, GRID_CHANNEL_SIZES, N_DIRECTIONS

if TYPE_CHECKING:
    from generalist.data.storage import EpisodeTable

#: Per-step observation columns of each domain (T + 1 values per episode).
OBSERVATION_COLUMNS: dict[str, tuple[str, ...]] = {
    "atari": ("frame",),
    "mujoco": ("state",),
    "babyai": ("image", "direction"),
}
#: Observation fields that are constant over an episode and stored once per row.
EPISODE_OBSERVATION_COLUMNS: dict[str, tuple[str, ...]] = {"atari": (), "mujoco": (), "babyai": ("mission",)}
#: Per-step columns with one value per action (T values per episode).
TRANSITION_COLUMNS: tuple[str, ...] = ("actions", "rewards")
#: Scalar columns describing the episode as a whole.
EPISODE_COLUMNS: tuple[str, ...] = ("terminated", "truncated", "seed")
#: The episode column newer datasets add (module docstring); its absence means every row starts at 0.
FIRST_STEP = "first_step"
#: The counterfactual columns (module docstring): an episode's other mission, its per-step actions.
COUNTERFACTUAL_MISSION, COUNTERFACTUAL_ACTIONS = "counterfactual_mission", "counterfactual_actions"
#: The counterfactual action of a step whose state the bot cannot plan from for the other mission.
NO_COUNTERFACTUAL = -1

#: An episode as collectors build it and `save_episodes` writes it: column name -> value.
Episode = dict[str, Any]


class DatasetValidationError(UserError, ValueError):
    """A dataset breaks the schema; `dataset`, `episode` (None: every episode) and `field` say where."""

    def __init__(self, dataset: str, episode: int | None, field: str, problem: str) -> None:
        where = "every episode" if episode is None else f"episode {episode}"
        super().__init__(f"dataset {dataset!r}, {where}, field {field!r}: {problem}")
        self.dataset, self.episode, self.field = dataset, episode, field


def columns(domain: str) -> tuple[str, ...]:
    """Every column a dataset of `domain` must have."""
    return OBSERVATION_COLUMNS[domain] + EPISODE_OBSERVATION_COLUMNS[domain] + TRANSITION_COLUMNS + EPISODE_COLUMNS


def _step_feature(step_shape: tuple[int, ...], dtype: str) -> datasets.features.FeatureType:
    """A variable-length sequence of fixed-shape steps; ArrayXD keeps it one contiguous buffer."""
    if not step_shape:
        return datasets.List(datasets.Value(dtype))
    array_type = {1: datasets.Array2D, 2: datasets.Array3D, 3: datasets.Array4D, 4: datasets.Array5D}[len(step_shape)]
    return array_type(shape=(None, *step_shape), dtype=dtype)


def features(task: TaskSpec, counterfactual: bool = False) -> datasets.Features:
    """The Hugging Face features of `task`'s datasets, from its card (shapes, action space);
    `counterfactual` adds the counterfactual columns (BabyAI only)."""
    spec = task.raw_observation_spec()
    out: dict[str, datasets.features.FeatureType] = {}
    for name in OBSERVATION_COLUMNS[task.domain]:
        shape, dtype = spec[name]
        out[name] = _step_feature(shape, dtype)
    for name in EPISODE_OBSERVATION_COLUMNS[task.domain]:
        out[name] = datasets.Value("string")
    action = task.action_space
    out["actions"] = _step_feature((), "int64") if action.kind == "discrete" else _step_feature((action.dim,), "float32")
    out["rewards"] = _step_feature((), "float32")
    out["terminated"] = datasets.Value("bool")
    out["truncated"] = datasets.Value("bool")
    out["seed"] = datasets.Value("int64")
    out[FIRST_STEP] = datasets.Value("int64")
    if counterfactual:
        if task.domain != "babyai":
            raise ValueError(f"{task.name}: counterfactual columns exist for babyai tasks only")
        out[COUNTERFACTUAL_MISSION] = datasets.Value("string")
        out[COUNTERFACTUAL_ACTIONS] = _step_feature((), "int64")
    return datasets.Features(out)


def make_episode(task: TaskSpec, observations: list[Mapping[str, Any]], actions: list[Any], rewards: list[float],
                 terminated: bool, truncated: bool, seed: int, first_step: int = 0) -> Episode:
    """Stack a rollout's raw observation dicts (T + 1 of them) and T actions/rewards into an
    Episode whose first observation was seen at the environment's step `first_step`."""
    spec = task.raw_observation_spec()
    episode: Episode = {}
    for name in OBSERVATION_COLUMNS[task.domain]:
        episode[name] = np.stack([np.asarray(o[name]) for o in observations]).astype(spec[name][1], copy=False)
    for name in EPISODE_OBSERVATION_COLUMNS[task.domain]:
        episode[name] = str(observations[0][name])
    action_dtype = np.int64 if task.action_space.kind == "discrete" else np.float32
    episode["actions"] = np.asarray(actions, dtype=action_dtype)
    episode["rewards"] = np.asarray(rewards, dtype=np.float32)
    episode.update(terminated=bool(terminated), truncated=bool(truncated), seed=int(seed), first_step=int(first_step))
    return episode


def first_steps(table: EpisodeTable) -> np.ndarray:
    """Each episode's `first_step` (int64 [episodes]); zeros for a dataset older than the column."""
    if FIRST_STEP not in table.column_names:
        return np.zeros(table.num_episodes, dtype=np.int64)
    return np.asarray(table.episode_values(FIRST_STEP), dtype=np.int64)


def validate(table: EpisodeTable, task: TaskSpec) -> None:
    """Raise DatasetValidationError unless `table` holds well-formed episodes of `task`.

    Checks, in order: every column present with its dtype and step shape (`first_step` may be
    absent, and is >= 0 where present); no missing values; at least one episode and one step per
    episode; T + 1 observations and T rewards per T actions; finite floats; actions inside the
    task's action space; BabyAI grid ids and directions inside the ranges the tokenizer accepts
    (minigrid's ids), so a bad byte fails here, not mid-run in the sampler. Works on the memory-
    mapped step arrays, so the cost is one pass over the float and grid columns (Atari frames are
    uint8, where every value is valid, and are never read).
    """
    name = table.name
    counterfactual = has_counterfactual(table)
    expected = features(task, counterfactual)
    optional = (FIRST_STEP,) if FIRST_STEP in table.column_names else ()  # datasets older than the column lack it
    if counterfactual:
        optional += (COUNTERFACTUAL_MISSION, COUNTERFACTUAL_ACTIONS)  # both, once either is present
    for column in columns(task.domain) + optional:
        if column not in table.column_names:
            raise DatasetValidationError(name, None, column, f"missing column (columns present: {sorted(table.column_names)})")
        if table.features[column] != expected[column]:
            raise DatasetValidationError(name, None, column, f"has type {table.features[column]}, expected {expected[column]}")
        missing = table.null_episodes(column)
        if missing.size:
            raise DatasetValidationError(name, int(missing[0]), column, "value is missing (null)")
    starts = first_steps(table)
    negative = np.flatnonzero(starts < 0)
    if negative.size:
        raise DatasetValidationError(name, int(negative[0]), FIRST_STEP,
                                     f"{int(starts[negative[0]])}; expected a step count >= 0")
    if table.num_episodes == 0:
        raise DatasetValidationError(name, None, "actions", "the dataset has no episodes")
    n_actions = table.lengths("actions")
    empty = np.flatnonzero(n_actions == 0)
    if empty.size:
        raise DatasetValidationError(name, int(empty[0]), "actions", "episode has no steps")
    lengths_checked = [(c, 1) for c in OBSERVATION_COLUMNS[task.domain]] + [("rewards", 0)]
    for column, extra in lengths_checked + ([(COUNTERFACTUAL_ACTIONS, 0)] if counterfactual else []):
        lengths = table.lengths(column)
        bad = np.flatnonzero(lengths != n_actions + extra)
        if bad.size:
            e = int(bad[0])
            raise DatasetValidationError(
                name, e, column, f"has {lengths[e]} steps, expected {n_actions[e] + extra} ({n_actions[e]} actions"
                + (" + the final observation)" if extra else ")"))
    for column in OBSERVATION_COLUMNS[task.domain] + TRANSITION_COLUMNS:
        if np.issubdtype(table.steps(column).dtype, np.floating):
            _check_finite(table, column)
    _check_actions(table, task)
    if counterfactual:
        _check_counterfactual_actions(table, task)
    if task.domain == "babyai":
        _check_grid(table)


def has_counterfactual(table: EpisodeTable) -> bool:
    """Whether `table` has either counterfactual column (then validation asks for both)."""
    return COUNTERFACTUAL_MISSION in table.column_names or COUNTERFACTUAL_ACTIONS in table.column_names


def _check_counterfactual_actions(table: EpisodeTable, task: TaskSpec) -> None:
    """Every counterfactual action an action of the task, or NO_COUNTERFACTUAL."""
    steps = table.steps(COUNTERFACTUAL_ACTIONS)
    n = task.action_space.n
    for start, values in steps.chunks():
        bad = (values < NO_COUNTERFACTUAL) | (values >= n)
        if bad.any():
            episode, t = steps.locate(start + int(np.argmax(bad)))
            raise DatasetValidationError(table.name, episode, COUNTERFACTUAL_ACTIONS,
                                         f"{int(values[np.argmax(bad)])} at step {t}; expected an action in "
                                         f"[0, {n}) or {NO_COUNTERFACTUAL} (no plan for the other mission)")


def _check_finite(table: EpisodeTable, column: str) -> None:
    steps = table.steps(column)
    for start, values in steps.chunks():
        finite = np.isfinite(values.reshape(len(values), -1)).all(axis=1)
        if not finite.all():
            step = start + int(np.argmin(finite))
            episode, t = steps.locate(step)
            raise DatasetValidationError(table.name, episode, column, f"non-finite value at step {t}")


def _check_grid(table: EpisodeTable) -> None:
    """Every image cell's object / colour / state id below minigrid's counts (GRID_CHANNEL_SIZES,
    the tokenizer's bounds) and every direction in [0, N_DIRECTIONS)."""
    image, direction = table.steps("image"), table.steps("direction")
    for start, values in image.chunks():
        cells = values.reshape(len(values), -1, 3)
        for channel, (size, name) in enumerate(zip(GRID_CHANNEL_SIZES, GRID_CHANNEL_NAMES)):
            if len(cells) and cells[:, :, channel].max() >= size:
                step = start + int(np.argmax(cells[:, :, channel].max(axis=1) >= size))
                episode, t = image.locate(step)
                bad = int(cells[step - start, :, channel].max())
                raise DatasetValidationError(table.name, episode, "image", f"{name} id {bad} at step {t}; minigrid's "
                                             f"{name} ids are < {size}")
    for start, values in direction.chunks():
        outside = (values < 0) | (values >= N_DIRECTIONS)
        if outside.any():
            episode, t = direction.locate(start + int(np.argmax(outside)))
            raise DatasetValidationError(table.name, episode, "direction",
                                         f"{int(values[np.argmax(outside)])} at step {t}; expected [0, {N_DIRECTIONS})")


def _check_actions(table: EpisodeTable, task: TaskSpec) -> None:
    """One vectorised check over all actions; only on failure search for the first bad episode."""
    actions = table.steps("actions")
    try:
        for _, values in actions.chunks():
            task.action_space.validate(values, task.name)
    except ValueError:
        for episode in range(table.num_episodes):
            try:
                task.action_space.validate(actions.episode(episode), task.name)
            except ValueError as error:
                raise DatasetValidationError(table.name, episode, "actions", str(error)) from None
        raise
