"""Train one PDiT model over a mixture of tasks with Accelerate (RvS / behaviour cloning).

Readable top to bottom: `train(recipe)` loads the datasets, builds (or resumes) the model, and
runs the loop; the helpers below it do one thing each. Run it as

    python scripts/train.py --recipe quickstart --set training.steps=200
    accelerate launch --multi_gpu --num_processes 2 scripts/train.py --recipe ...   (2 CPU ranks)
    torchrun --nproc_per_node 2 scripts/train.py --recipe ...

Exact resume comes from three facts: the sampler's batch i is a pure function of (seed, rank, i),
so the data position is just the step; Accelerate's state holds the weights, optimiser, scheduler
and every process's RNG (and `ema.safetensors` the weight average, with `training.ema_decay`); and
checkpoints are written atomically, so the last one is whole.

A resumed run must be the run that was started: its recipe is compared with the saved
recipe.yaml, and any difference is refused (`ChangedRecipeError`, listing each changed key) unless
`allow_recipe_change` / `--allow-recipe-change` is given; then the changes are logged, applied
(optimiser settings included: the checkpoint's lr, betas and weight decay are replaced), appended
to recipe_changes.jsonl and recipe.yaml is rewritten. Changes to `model`, `tokenizer` or the
mixture's task set are refused even then: the checkpoint's weights cannot take them.

Fine-tuning is a new run started from a saved model (`training.init_from`): its weights and
tokenizer (with the MuJoCo normalisation statistics it was fitted with) replace the random
initialisation and the tokenizer fit; the optimiser, schedule and step count start afresh. A
fine-tune may add the observation shortcut (`copy_initial_weights`), starting with no effect.
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import logging
import math
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from accelerate import Accelerator, DistributedDataParallelKwargs
from accelerate.state import AcceleratorState
from accelerate.utils import set_seed
from tqdm.auto import tqdm

from .data import (
    EpisodeTable,
    WindowCollator,
    WindowDataset,
    WindowSampler,
    batch_to_device,
    heldout_split,
    load_episodes,
)
from .ema import EMA_FILE, WeightEMA
from .errors import ChangedRecipeError, MissingFileError
from .factory import build_model
from .io import atomic_directory, atomic_write_text, explain_disk_full
from .modeling_pdit import PDiTForMultiTask
from .precision import resolve_mixed_precision
from .recipes import dataset_quality, load_recipe, mixture_weights, recipe_changes, structural_changes, validate_recipe
from .tasks import get_task
from .tokenization import UnifiedTokenizer

CHECKPOINT_PREFIX = "step-"
logger = logging.getLogger(__name__)


def train(recipe: dict[str, Any], allow_recipe_change: bool = False) -> Path:
    """Run (or resume) the recipe; returns the directory of the final Hugging Face checkpoint.

    Resuming with a recipe other than the saved one raises ChangedRecipeError unless
    `allow_recipe_change` (see the module docstring)."""
    validate_recipe(recipe)
    opt, run = recipe["optimizer"], recipe["training"]
    out = Path(recipe["output_dir"])
    changes = check_resumed_recipe(out, recipe, allow_recipe_change)
    if run["threads"]:
        torch.set_num_threads(int(run["threads"]))
    on_cpu = bool(run["cpu"]) or not torch.cuda.is_available()
    precision = resolve_mixed_precision(run["mixed_precision"], "cpu" if on_cpu else "cuda")
    # Accelerate keeps one process-wide AcceleratorState and refuses a second Accelerator with
    # another precision; a study (or a test session) trains many recipes in one process, so each
    # training starts from a fresh one. The process group (PartialState) is kept.
    AcceleratorState._reset_state(reset_partial_state=False)
    accelerator = Accelerator(
        cpu=on_cpu,
        gradient_accumulation_steps=run["grad_accum"],
        mixed_precision="no" if precision == "fp32" else precision,
        log_with=recipe["logging"]["tracker"] or None,
        project_dir=str(out),
        kwargs_handlers=[DistributedDataParallelKwargs(find_unused_parameters=True)],  # absent tasks' heads
    )
    accelerator.print(f"mixed precision: {precision} (training.mixed_precision: {run['mixed_precision']})")
    weights = mixture_weights(recipe)
    tables = load_training_data(recipe, weights)  # fails here, before any training, on a missing dataset
    resume_from = latest_checkpoint(out)

    set_seed(run["seed"])  # the same initial weights on every rank
    # a fine-tune's start; a resumed fine-tune takes its weights and tokenizer from its checkpoint
    initial = load_initial_model(run["init_from"], list(weights)) if run["init_from"] and resume_from is None else None
    if resume_from is not None:
        tokenizer = UnifiedTokenizer.from_pretrained(resume_from / "model")
    elif initial is not None:
        tokenizer = initial.tokenizer
    else:
        tokenizer = fit_tokenizer(recipe, tables)
    model_args = dict(recipe["model"])
    preset = model_args.pop("preset")
    model = build_model(list(weights), preset=preset, tokenizer=tokenizer,
                        task_loss_weights=recipe["loss_weights"], **model_args)
    if initial is not None:
        copy_initial_weights(model, initial, run["init_from"])
    optimizer = make_optimizer(model, opt)
    scheduler = make_scheduler(optimizer, opt, run["steps"])
    model, optimizer, scheduler = accelerator.prepare(model, optimizer, scheduler)
    unwrapped = accelerator.unwrap_model(model)
    ema = WeightEMA(unwrapped, run["ema_decay"]) if run["ema_decay"] else None

    start_step, best_score, clock = 0, -math.inf, TrainingClock(0.0, 1)
    if resume_from is not None:
        accelerator.load_state(str(resume_from / "accelerate"))
        if ema is not None:
            ema.load(resume_from / EMA_FILE)
        state = json.loads((resume_from / "trainer_state.json").read_text())
        start_step = state["step"]
        best_score = -math.inf if state["best_score"] is None else state["best_score"]
        clock = TrainingClock.resumed(state)
        accelerator.print(f"resumed from {resume_from} at step {start_step}")
        if changes:
            apply_optimizer_settings(optimizer, scheduler, opt)
            if accelerator.is_main_process:
                record_recipe_change(out, recipe, changes, start_step)
    elif accelerator.is_main_process:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "recipe.yaml", yaml.safe_dump(recipe, sort_keys=False))
    if accelerator.is_main_process and recipe["logging"]["tracker"]:
        accelerator.init_trackers("tensorboard", config=_flat(recipe))

    config = unwrapped.config
    fraction = recipe["heldout_fraction"]
    training_episodes = {t: heldout_split(table.num_episodes, fraction)[0] for t, table in tables.items()} if fraction else None
    sampler = WindowSampler(tables, config.context_length, run["batch_size"], weights=weights,
                            temperature=recipe["temperature"], mixed=run["batching"] == "mixed",
                            seed=run["seed"], rank=accelerator.process_index, world_size=accelerator.num_processes,
                            episodes=training_episodes, counterfactual_fractions=recipe["counterfactual_fractions"])
    batches = iter(torch.utils.data.DataLoader(
        WindowDataset(sampler, WindowCollator(tokenizer), start=start_step * run["grad_accum"],
                      stop=run["steps"] * run["grad_accum"]),
        batch_size=None, num_workers=run["num_workers"]))

    model.train()
    first_digest = None
    progress = tqdm(range(start_step, run["steps"]), initial=start_step, total=run["steps"],
                    disable=not accelerator.is_main_process, desc="train")
    tick, samples = time.perf_counter(), 0
    for step in progress:
        task_losses: dict[str, list[float]] = {}
        for _ in range(run["grad_accum"]):
            batch = next(batches)
            unwrapped.check_batch(batch)  # on the host, once: the forward pass then skips it
            batch = batch_to_device(batch, accelerator.device)
            first_digest = first_digest or tensor_digest(batch)
            with accelerator.accumulate(model):
                output = model(batch, check_inputs=False)
                accelerator.backward(output.loss)
                if accelerator.sync_gradients:
                    accelerator.clip_grad_norm_(model.parameters(), opt["grad_clip"])
                optimizer.step()
                scheduler.step()
                optimizer.zero_grad(set_to_none=True)
            if ema is not None and accelerator.sync_gradients:
                ema.update(unwrapped)
            for task, loss in output.task_losses.items():
                task_losses.setdefault(task, []).append(loss.item())
            samples += sum(sub["attention_mask"].shape[0] for sub in batch.values())
        done = step + 1
        if done % recipe["logging"]["every"] == 0 or done == run["steps"]:
            elapsed = time.perf_counter() - tick
            row = {"step": done, "loss": float(np.mean([np.mean(v) for v in task_losses.values()])),
                   **{f"loss/{t}": float(np.mean(v)) for t, v in task_losses.items()},
                   "lr": scheduler.get_last_lr()[0], "samples_per_s": samples * accelerator.num_processes / elapsed}
            log_metrics(accelerator, out, row)
            progress.set_postfix(loss=f"{row['loss']:.4f}", samples_s=f"{row['samples_per_s']:.0f}")
            tick, samples = time.perf_counter(), 0
        ev = recipe["evaluation"]
        evaluate_now = ev["every"] and ev["episodes"] and done % ev["every"] == 0
        score = None
        if evaluate_now:
            with weights_to_release(ema, unwrapped):
                score = periodic_evaluation(accelerator, model, recipe, done)
        if done % recipe["checkpoint"]["every"] == 0 or done == run["steps"] or score is not None:
            is_best = score is not None and score > best_score
            best_score = score if is_best else best_score
            save_checkpoint(accelerator, model, out, done, best_score, recipe["checkpoint"]["keep_last"], is_best,
                            clock.state(), ema)

    final = out / "model"
    results = None
    with weights_to_release(ema, unwrapped):
        if recipe["evaluation"]["episodes"]:
            results = evaluate_for_card(accelerator, model, recipe)
        if accelerator.is_main_process:
            with explain_disk_full("the final model", final):
                unwrapped.save_pretrained(final, evaluation_results=results)
    write_rank_record(accelerator, model, out, first_digest, precision)
    accelerator.end_training()
    return final


# ----------------------------------------------------------------------------------------------
# Data and tokenizer
# ----------------------------------------------------------------------------------------------


def load_training_data(recipe: dict[str, Any], weights: dict[str, float]) -> dict[str, EpisodeTable]:
    """Every dataset the recipe names, loaded and validated (a clear error if one is missing)."""
    tables, missing = {}, []
    for task in weights:
        try:
            tables[task] = load_episodes(task, dataset_quality(recipe, task))
        except FileNotFoundError as error:
            missing.append(str(error))
    if missing:
        raise MissingFileError("the recipe needs datasets that do not exist:\n  " + "\n  ".join(missing))
    return tables


def fit_tokenizer(recipe: dict[str, Any], tables: dict[str, EpisodeTable]) -> UnifiedTokenizer:
    """The recipe's tokenizer with MuJoCo normalisation statistics fitted on the training data."""
    tokenizer = UnifiedTokenizer.from_spec(list(tables), **recipe["tokenizer"])
    for task, table in tables.items():
        if get_task(task).modality == "state":
            states = np.concatenate([chunk for _, chunk in table.steps("state").chunks()])
            tokenizer.fit_normalization(task, states)
    return tokenizer


def tensor_digest(tree: Any) -> str:
    """A short hash of the tensors in a nested dict (a batch, a state dict): tells two ranks'
    data shards apart, and checks that their weights agree, in the run record."""
    digest = hashlib.sha1()

    def feed(value: Any) -> None:
        if isinstance(value, dict):
            for key in sorted(value):
                digest.update(key.encode())
                feed(value[key])
        elif isinstance(value, torch.Tensor):
            digest.update(value.detach().cpu().float().contiguous().numpy().tobytes())

    feed(tree)
    return digest.hexdigest()[:16]


# ----------------------------------------------------------------------------------------------
# Optimiser and schedule
# ----------------------------------------------------------------------------------------------


def make_optimizer(model: torch.nn.Module, opt: dict[str, Any]) -> torch.optim.Optimizer:
    """AdamW; weight decay on matrices only (not on biases, norms, embeddings' positions)."""
    decay, no_decay = [], []
    for name, parameter in model.named_parameters():
        (decay if parameter.dim() >= 2 and "positions" not in name else no_decay).append(parameter)
    groups = [{"params": decay, "weight_decay": opt["weight_decay"]}, {"params": no_decay, "weight_decay": 0.0}]
    return torch.optim.AdamW(groups, lr=opt["lr"], betas=tuple(opt["betas"]))


def make_scheduler(optimizer: torch.optim.Optimizer, opt: dict[str, Any], steps: int) -> torch.optim.lr_scheduler.LambdaLR:
    """Linear warm-up, then cosine decay to 10% (`schedule: cosine`) or constant (`constant`)."""
    warmup, schedule = max(int(opt["warmup_steps"]), 0), opt["schedule"]
    if schedule not in ("cosine", "constant"):
        raise ValueError(f"recipe optimizer.schedule={schedule!r}; expected 'cosine' or 'constant'")

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        if schedule == "constant":
            return 1.0
        progress = min((step - warmup) / max(steps - warmup, 1), 1.0)
        return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * progress))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


# ----------------------------------------------------------------------------------------------
# Logging, evaluation, checkpoints
# ----------------------------------------------------------------------------------------------


def log_metrics(accelerator: Accelerator, out: Path, row: dict[str, Any]) -> None:
    """To the tracker (TensorBoard) and to metrics.jsonl (one JSON row per logged step)."""
    accelerator.log({k: v for k, v in row.items() if k != "step"}, step=row["step"])
    if accelerator.is_main_process:
        with open(out / "metrics.jsonl", "a", encoding="utf-8") as handle:
            handle.write(json.dumps(row) + "\n")


def _evaluate(accelerator: Accelerator, model: torch.nn.Module, recipe: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per-task summaries (mean return, normalised score, ...) from the evaluation harness."""
    from .evaluation import evaluate_task

    ev = recipe["evaluation"]
    unwrapped = accelerator.unwrap_model(model)
    unwrapped.eval()
    try:
        return {task: evaluate_task(task, unwrapped, episodes=ev["episodes"], num_envs=ev["num_envs"],
                                    max_steps=ev["max_steps"])["summary"]
                for task in mixture_weights(recipe)}
    finally:
        unwrapped.train()


def periodic_evaluation(accelerator: Accelerator, model: torch.nn.Module, recipe: dict[str, Any], step: int) -> float | None:
    """Evaluate on the main process; the mean normalised score (chooses the best checkpoint)."""
    score = None
    if accelerator.is_main_process:
        summaries = _evaluate(accelerator, model, recipe)
        scores = [s["normalized_score"] for s in summaries.values() if s.get("normalized_score") is not None]
        score = float(np.mean(scores)) if scores else None
        log_metrics(accelerator, Path(recipe["output_dir"]),
                    {"step": step, **{f"eval/{t}": s["mean_return"] for t, s in summaries.items()},
                     **({"eval/mean_normalized_score": score} if score is not None else {})})
    return _broadcast(accelerator, score)


def _broadcast(accelerator: Accelerator, value: float | None) -> float | None:
    """Rank 0's value on every rank (every rank must agree on which checkpoint is best)."""
    from accelerate.utils import broadcast_object_list

    box = [value]
    if accelerator.num_processes > 1:
        broadcast_object_list(box, from_process=0)
    return box[0]


def evaluate_for_card(accelerator: Accelerator, model: torch.nn.Module, recipe: dict[str, Any]) -> dict | None:
    """Final evaluation whose summary goes into the model card (main process only)."""
    return _evaluate(accelerator, model, recipe) if accelerator.is_main_process else None


def load_initial_model(init_from: str, tasks: list[str]) -> PDiTForMultiTask:
    """The model a fine-tuning run starts from, once its task set is known to be the mixture's."""
    from .factory import load_model

    initial = load_model(init_from, device="cpu")
    if list(initial.config.task_names) != list(tasks):
        raise ChangedRecipeError(f"training.init_from {init_from!r} has heads for {list(initial.config.task_names)}, "
                                 f"but the mixture's tasks are {list(tasks)}: a fine-tune keeps the task set")
    return initial


def _addable_modules(model: PDiTForMultiTask) -> dict[str, list[torch.nn.Linear]]:
    """What a fine-tune may add to a loaded model: weight-name prefix -> the linear maps to zero
    so that the addition starts with no effect."""
    shortcut = model.observation_shortcut
    film = model.observation_embedding.mission_film if model.observation_embedding is not None else None
    return {
        # The gated shortcut starts closed instead, with its maps random (zero maps behind closed
        # gates would get no gradient).
        "observation_shortcut.": list(shortcut.linear) if shortcut is not None and shortcut.gate is None else [],
        "observation_embedding.mission_film.": [film.output] if film is not None else [],
    }


def copy_initial_weights(model: PDiTForMultiTask, initial: PDiTForMultiTask, init_from: str) -> None:
    """Every weight of `initial` into `model`, which must have the same parameters and shapes
    (the recipe's model settings must be those the initial model was built with).

    Two additions are allowed, on a model trained without them: `model.observation_shortcut`
    and `model.mission_film`. The fine-tune then starts as the function of `initial`: the
    ungated shortcut's maps and FiLM's output map start at zero (they still get gradients, from
    their inputs); the gated shortcut's gates start at 0 and its maps keep their random
    initialisation."""
    mine, theirs = model.state_dict(), initial.state_dict()
    added = sorted(set(mine) - set(theirs))
    addable = _addable_modules(model)
    additions = [prefix for prefix in addable if not any(name.startswith(prefix) for name in theirs)]
    wrong = [name for name in added if not any(name.startswith(prefix) for prefix in additions)] + sorted(
        set(theirs) - set(mine)) + sorted(k for k in set(mine) & set(theirs) if mine[k].shape != theirs[k].shape)
    if wrong:
        raise ChangedRecipeError(f"training.init_from {init_from!r} was built with other model settings than the "
                                 f"recipe's: {len(wrong)} weights differ in name or shape (first: {wrong[:3]})")
    model.load_state_dict(theirs, strict=not added)
    with torch.no_grad():
        for prefix in additions:
            for linear in addable[prefix]:
                linear.weight.zero_()
                linear.bias.zero_()


def check_resumed_recipe(out: Path, recipe: dict[str, Any], allow_change: bool) -> dict[str, tuple[Any, Any]]:
    """The differences between `recipe` and the recipe.yaml of the run to be resumed in `out`
    (none when there is nothing to resume); refused unless `allow_change`, and always for `model`,
    `tokenizer` and the task set, which the checkpoint's weights fix."""
    saved_path = out / "recipe.yaml"
    if latest_checkpoint(out) is None or not saved_path.is_file():
        return {}
    saved = yaml.safe_load(saved_path.read_text(encoding="utf-8")) or {}
    changes = recipe_changes(saved, recipe)
    if not changes:
        return changes
    listing = "\n  ".join(f"{key}: {old!r} -> {new!r}" for key, (old, new) in changes.items())
    fixed = structural_changes(changes)
    if fixed:
        raise ChangedRecipeError(
            f"cannot resume {out}: its checkpoint was trained with another {', '.join(fixed)} (the weights and "
            f"tokenizer fix them); use a new output directory. Changes:\n  {listing}")
    if not allow_change:
        raise ChangedRecipeError(
            f"cannot resume {out} with a changed recipe (saved in {saved_path}); pass --allow-recipe-change "
            f"(train(..., allow_recipe_change=True)) to resume with the new values, or use a new output "
            f"directory. Changes:\n  {listing}")
    logger.warning("resuming %s with a changed recipe:\n  %s", out, listing)
    return changes


def record_recipe_change(out: Path, recipe: dict[str, Any], changes: dict[str, tuple[Any, Any]], step: int) -> None:
    """Append the accepted changes to recipe_changes.jsonl and make recipe.yaml the recipe now in use."""
    row = {"step": step, "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
           "changes": {key: {"saved": old, "new": new} for key, (old, new) in changes.items()}}
    with open(out / "recipe_changes.jsonl", "a", encoding="utf-8") as handle:
        handle.write(json.dumps(row, default=str) + "\n")
    atomic_write_text(out / "recipe.yaml", yaml.safe_dump(recipe, sort_keys=False))


def apply_optimizer_settings(optimizer: torch.optim.Optimizer, scheduler: Any, opt: dict[str, Any]) -> None:
    """Put the recipe's lr, betas and weight decay into an optimiser and schedule just loaded from a
    checkpoint (which carry the old ones); the schedule's shape (warm-up, cosine) comes from the
    recipe already, since its factor function is rebuilt, not loaded."""
    inner = getattr(scheduler, "scheduler", scheduler)  # Accelerate wraps the LambdaLR
    groups = optimizer.param_groups
    inner.base_lrs = [float(opt["lr"])] * len(groups)
    for index, (group, factor) in enumerate(zip(groups, inner.lr_lambdas)):
        group["initial_lr"] = float(opt["lr"])
        group["lr"] = float(opt["lr"]) * factor(inner.last_epoch)
        group["betas"] = tuple(opt["betas"])
        if index == 0:  # the decayed group (make_optimizer)
            group["weight_decay"] = opt["weight_decay"]
    inner._last_lr = [group["lr"] for group in groups]


class TrainingClock:
    """The training's wall time (the loop and its setup) summed over the pieces of a run, and how
    many pieces wrote a checkpoint, kept in each checkpoint's trainer_state.json. A piece that is killed (a session's
    end, a full disk) counts up to its last checkpoint: the steps after it are redone, and the
    redoing piece counts them. A resumed checkpoint written before this record existed makes both
    unknown (None) rather than undercounted."""

    def __init__(self, seconds_before: float | None, piece: int | None) -> None:
        self.seconds_before, self.piece, self.began = seconds_before, piece, time.perf_counter()

    @classmethod
    def resumed(cls, state: dict[str, Any]) -> TrainingClock:
        if state.get("train_seconds") is None or state.get("pieces") is None:
            return cls(None, None)
        return cls(float(state["train_seconds"]), int(state["pieces"]) + 1)

    def state(self) -> dict[str, Any]:
        # milliseconds: a short piece (a test's few steps on a fast CPU) must not round to zero
        seconds = None if self.seconds_before is None else round(self.seconds_before + time.perf_counter() - self.began, 3)
        return {"train_seconds": seconds, "pieces": self.piece}


def training_time(out: Path) -> dict[str, Any]:
    """`{"train_seconds", "pieces"}` of the run in `out`, from its newest checkpoint (see
    `TrainingClock`); a run without checkpoints has neither."""
    latest = latest_checkpoint(out)
    state = json.loads((latest / "trainer_state.json").read_text()) if latest else {}
    return {"train_seconds": state.get("train_seconds"), "pieces": state.get("pieces")}


def weights_to_release(ema: WeightEMA | None, model: torch.nn.Module) -> contextlib.AbstractContextManager:
    """The weights a run saves and evaluates: the average's with `training.ema_decay`, else the model's own."""
    return ema.applied(model) if ema is not None else contextlib.nullcontext(model)


def latest_checkpoint(out: Path) -> Path | None:
    """The newest complete checkpoint under out/checkpoints (incomplete ones never get a name)."""
    found = sorted((out / "checkpoints").glob(f"{CHECKPOINT_PREFIX}*")) if (out / "checkpoints").is_dir() else []
    return found[-1] if found else None


def save_checkpoint(accelerator: Accelerator, model: torch.nn.Module, out: Path, step: int, best_score: float,
                    keep_last: int, is_best: bool, timing: dict[str, Any], ema: WeightEMA | None = None) -> None:
    """out/checkpoints/step-N/{model/ (HF format: the weight average's with `ema`), accelerate/
    (resume state), trainer_state.json (the step, the best score and `TrainingClock.state()`'s
    `timing`), ema.safetensors (with `ema`)}, written into a staging directory every rank shares,
    then renamed into place.

    If writing fails (a full disk most often), the staging directory is removed, so the failure
    leaves no debris on the full disk, and the last complete checkpoint stays the one a rerun
    resumes from; a full disk is reported as DiskFullError saying so."""
    path = out / "checkpoints" / f"{CHECKPOINT_PREFIX}{step:08d}"
    staging = path.with_name(f".{path.name}.staging")
    try:
        with explain_disk_full(f"checkpoint {path.name} (the last complete one is kept for resuming)", path.parent):
            state = {"step": step, "best_score": best_score if math.isfinite(best_score) else None, **timing}
            _write_checkpoint(accelerator, model, out, path, staging, state, is_best, ema)
    except BaseException:
        if accelerator.is_main_process:
            shutil.rmtree(staging, ignore_errors=True)
        raise
    if accelerator.is_main_process:
        for old in sorted((out / "checkpoints").glob(f"{CHECKPOINT_PREFIX}*"))[:-keep_last]:
            shutil.rmtree(old, ignore_errors=True)
    accelerator.wait_for_everyone()


def _write_checkpoint(accelerator: Accelerator, model: torch.nn.Module, out: Path, path: Path, staging: Path,
                      state: dict[str, Any], is_best: bool, ema: WeightEMA | None) -> None:
    if accelerator.is_main_process:
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
    accelerator.wait_for_everyone()
    accelerator.save_state(str(staging / "accelerate"))  # every rank writes its RNG state
    accelerator.wait_for_everyone()
    if accelerator.is_main_process:
        with atomic_directory(path, staging=staging) as target:
            unwrapped: PDiTForMultiTask = accelerator.unwrap_model(model)
            with weights_to_release(ema, unwrapped):
                unwrapped.save_pretrained(target / "model")
            if ema is not None:
                ema.save(target / EMA_FILE)
            atomic_write_text(target / "trainer_state.json", json.dumps(state))
        if is_best:
            with atomic_directory(out / "best") as best:
                shutil.copytree(path / "model", best, dirs_exist_ok=True)


def write_rank_record(accelerator: Accelerator, model: torch.nn.Module, out: Path, first_digest: str | None,
                      precision: str) -> None:
    """out/ranks/rank-R.json: which data this rank saw first and a digest of its final weights, so
    a multi-process run can be checked (different shards, identical weights), and the precision
    it trained in (`resolve_mixed_precision`'s name)."""
    record = {"rank": accelerator.process_index, "world_size": accelerator.num_processes,
              "mixed_precision": precision,
              "first_batch_digest": first_digest,
              "weights_digest": tensor_digest(dict(accelerator.unwrap_model(model).state_dict()))}
    atomic_write_text(out / "ranks" / f"rank-{accelerator.process_index}.json", json.dumps(record))


def _flat(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested recipe -> flat scalar hparams for the tracker."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flat(value, name + "."))
        else:
            flat[name] = value if isinstance(value, (int, float, str, bool)) else str(value)
    return flat


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="generalist train", description=__doc__.split("\n\n")[0])
    parser.add_argument("--recipe", default=None, help="a recipe name under tasks/recipes/ or a YAML path")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a recipe value, e.g. --set training.steps=200 (repeatable)")
    parser.add_argument("--out", default=None, help="where checkpoints and logs go (recipe output_dir)")
    parser.add_argument("--allow-recipe-change", action="store_true",
                        help="resume a run whose recipe differs from its saved recipe.yaml (logged and recorded)")
    args = parser.parse_args(argv)
    overrides = args.overrides + ([f"output_dir={args.out}"] if args.out else [])
    final = train(load_recipe(args.recipe, overrides), allow_recipe_change=args.allow_recipe_change)
    print(f"final checkpoint: {final}")
    return 0
