"""The resumable harness: every task in turn, each record written as soon as it is finished.

A finished task is skipped on a rerun with the same `Settings`; a task that raises is recorded as
failed and the others go on.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import time
import traceback
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..data.sampler import heldout_split
from ..errors import UnknownNameError
from ..io import atomic_write_text
from ..modeling_pdit import PDiTForMultiTask
from ..tasks import get_task, list_tasks
from .episode_loop import DEFAULT_NUM_ENVS, evaluate_task
from .offline import offline_action_metrics
from .reports import json_text
from .videos import record_video

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Settings:
    """Everything a task's results depend on; a finished task is skipped on a rerun only when its
    recorded settings equal these. (Throughput options such as num_envs or the cache are not here:
    they do not change the episodes.)"""

    policy: str = "model"
    model: str | None = None
    weights: str | None = None
    episodes: int | None = None
    target_returns: tuple[float, ...] | None = None
    max_steps: int | None = None
    temperature: float = 0.0
    precision: str = "fp32"
    seed_offset: int = 0
    dataset_quality: str | None = None
    heldout_fraction: float = 0.1

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["target_returns"] = None if self.target_returns is None else list(self.target_returns)
        return out


def task_result_path(out_dir: str | Path, task: str) -> Path:
    """Where a task's record lives: `<out>/tasks/<domain>/<name>.json`."""
    return Path(out_dir) / "tasks" / f"{get_task(task).name}.json"


def _finished(path: Path, settings: Settings) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    record = json.loads(path.read_text(encoding="utf-8"))
    return record if record.get("status") == "done" and record.get("settings") == settings.to_dict() else None


def finished_records(out_dir: str | Path, model: str | None = None, weights: str | None = None) -> dict[str, dict[str, Any]]:
    """{task: record} of the finished tasks under `out_dir/tasks/`; with `model` / `weights`, only
    those of that checkpoint (its resolved path and weights digest, as `Settings` records them)."""
    found = {}
    for path in sorted((Path(out_dir) / "tasks").glob("*/*.json")):
        record = json.loads(path.read_text(encoding="utf-8"))
        same = all(value is None or record.get("settings", {}).get(key) == value
                   for key, value in (("model", model), ("weights", weights)))
        if record.get("status") == "done" and same:
            found[record["task"]] = record
    return found


def weights_digest(model_dir: str | Path) -> str:
    """SHA-256 of a checkpoint's safetensors files: results of overwritten weights are not reused."""
    digest = hashlib.sha256()
    for path in sorted(Path(model_dir).glob("*.safetensors")):
        with open(path, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


def check_tasks(tasks: Sequence[str], model: PDiTForMultiTask | None = None) -> None:
    """Refuse, before any episode, every task name that is unknown (all of them, in one message)
    or that `model` has no head for."""
    unknown = [t for t in tasks if t not in list_tasks()]
    if unknown:
        raise UnknownNameError(f"unknown task(s) {', '.join(map(repr, unknown))}; known tasks: {', '.join(list_tasks())}")
    if model is not None:
        absent = [t for t in tasks if t not in model.config.task_names]
        if absent:
            raise UnknownNameError(f"the model has no task {', '.join(map(repr, absent))}; its tasks: "
                                   f"{', '.join(model.config.task_names)}")


def run_evaluation(tasks: Sequence[str], out_dir: str | Path, settings: Settings, *,
                   model: PDiTForMultiTask | None = None, num_envs: int = DEFAULT_NUM_ENVS, vectorization: str | None = None,
                   use_cache: bool | None = None, videos: bool = False) -> dict[str, dict[str, Any]]:
    """Evaluate every task in turn, writing each task's record as soon as it is finished; a task
    that raises is recorded as failed and the others go on. Returns `{task: record}`."""
    if (model is None) != (settings.policy == "random"):
        raise ValueError("pass a model for policy 'model', and none for policy 'random'")
    check_tasks(tasks, model)
    results: dict[str, dict[str, Any]] = {}
    for task in tasks:
        path = task_result_path(out_dir, task)
        previous = _finished(path, settings)
        if previous is not None:
            logger.info("%s: finished in an earlier run with these settings, skipped", task)
            results[task] = previous
            continue
        begin = time.perf_counter()
        record: dict[str, Any] = {"task": task, "settings": settings.to_dict()}
        try:
            record.update(evaluate_task(task, model, episodes=settings.episodes, target_returns=settings.target_returns,
                                        num_envs=num_envs, vectorization=vectorization, max_steps=settings.max_steps,
                                        temperature=settings.temperature, use_cache=use_cache,
                                        precision=settings.precision, seed_offset=settings.seed_offset))
            if settings.dataset_quality is not None:
                record["offline"] = _offline(model, task, settings, num_envs, use_cache)
            record["status"] = "done"
            if videos:
                record["video"] = _video(out_dir, task, model, record["episodes"][0], settings.max_steps)
            summary = record["summary"]
            logger.info("%s: %d episodes, return %.3g ± %.3g, normalised %.3g (%.1f s)", task, summary["episodes"],
                        summary["mean_return"], summary["std_return"], summary["normalized_score"],
                        time.perf_counter() - begin)
        except Exception:  # one task's crash must not lose the others' results
            record.update(status="failed", error=traceback.format_exc())
            logger.error("%s failed:\n%s", task, record["error"])
        record["seconds"] = time.perf_counter() - begin
        atomic_write_text(path, json_text(record))
        results[task] = record
    return results


def _video(out_dir: str | Path, task: str, model: PDiTForMultiTask | None, episode: Mapping[str, Any],
           max_steps: int | None) -> str:
    """The GIF's path, or why there is none: a video is an illustration, never worth a task's results."""
    try:
        path = Path(out_dir) / "videos" / f"{get_task(task).name}.gif"
        return str(record_video(task, model, path, episode["seed"], episode["target"], max_steps))
    except Exception as error:
        logger.warning("%s: no video (%s)", task, error)
        return f"failed: {error!r}"


def _offline(model: PDiTForMultiTask | None, task: str, settings: Settings, num_envs: int,
             use_cache: bool | None) -> dict[str, Any]:
    from ..data import load_episodes

    if model is None:
        raise ValueError("offline action metrics need a model")
    table = load_episodes(task, settings.dataset_quality)
    _, heldout = heldout_split(table.num_episodes, settings.heldout_fraction)
    metrics = offline_action_metrics(model, task, table, heldout, num_envs, use_cache, settings.precision)
    return {"quality": settings.dataset_quality, "heldout_fraction": settings.heldout_fraction, **metrics}
