"""The per-task evaluation harness: a checkpoint (or a random policy) in the real environments.

`generalist evaluate` (also `scripts/evaluate.py`): argument parsing, then the harness.
"""
from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .. import checks
from ..arguments import add_settings_flags, settings_from_flags
from ..factory import HUB_PREFIX, load_model
from ..precision import PRECISIONS
from .episode_loop import DEFAULT_NUM_ENVS
from .harness import Settings, check_tasks, finished_records, run_evaluation, weights_digest
from .reports import write_model_card, write_reports

logger = logging.getLogger(__name__)


#: Help, choices and checks of the flags `add_settings_flags` derives from `Settings` (its `model`
#: and `weights` come from `--model`: the checkpoint's resolved path and the digest of its weights).
SETTINGS_FLAGS: dict[str, dict[str, Any]] = {
    "policy": {"choices": ("model", "random"),
               "help": "'random': a uniform random policy through the same harness (the random reference)"},
    "episodes": {"type": checks.count(1), "help": "episodes per target return (default: the task card's)"},
    "target_returns": {"help": "for every task (default: the task card's)"},
    "max_steps": {"type": checks.count(1), "help": "cut episodes after this many steps (tests, smoke runs)"},
    "temperature": {"help": "0: greedy; >0: sample discrete actions"},
    "precision": {"choices": PRECISIONS, "help": "the model's maths: fp32, or bf16 autocast (docs/performance.md)"},
    "seed_offset": {"type": checks.count(0),
                    "help": "skip the card's first seeds (episode i: seed_base + offset + i): held-out episodes to confirm a choice"},
    "dataset_quality": {"help": "dataset quality for --offline-metrics, e.g. expert"},
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="generalist evaluate", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--model", help="checkpoint directory (required unless --policy random)")
    parser.add_argument("--task", "--tasks", dest="tasks", nargs="+", required=True,
                        help="one or more task names, e.g. babyai/goto-redball atari/pong")
    add_settings_flags(parser, Settings, skip=("model", "weights"), flags=SETTINGS_FLAGS)
    parser.add_argument("--num-envs", type=checks.count(1), default=DEFAULT_NUM_ENVS)
    parser.add_argument("--vectorization", choices=("sync", "async"), help="default: the measured faster one per domain")
    parser.add_argument("--no-cache", action="store_true", help="recompute the whole window's perception every step")
    parser.add_argument("--device", help="default: cuda when available, else cpu")
    parser.add_argument("--out", help="results directory (default: evaluation/<model dir name> or evaluation/random)")
    parser.add_argument("--videos", action="store_true", help="a GIF of each task's first episode")
    parser.add_argument("--write-model-card", action="store_true",
                        help="write the results of every task this checkpoint finished under --out into its README.md")
    parser.add_argument("--offline-metrics", action="store_true", help="action accuracy / MSE on held-out dataset episodes")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """`generalist evaluate`: exit status 0 when every task finished, 1 when one failed."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.policy == "model" and not args.model:
        parser.error("--model is required (or use --policy random)")
    if args.policy == "random" and (args.write_model_card or args.offline_metrics):
        parser.error("--write-model-card and --offline-metrics need a model, not --policy random")
    if args.offline_metrics != (args.dataset_quality is not None):
        parser.error("--offline-metrics and --dataset-quality go together")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    check_tasks(args.tasks)  # before a model is loaded: a typo costs nothing
    model = load_model(args.model, args.device) if args.policy == "model" else None
    local = model is not None and not args.model.startswith(HUB_PREFIX)  # a hub model has no local files to hash
    name = None if model is None else str(Path(args.model).resolve()) if local else args.model
    settings = settings_from_flags(Settings, args, model=name, weights=weights_digest(args.model) if local else None)
    out = Path(args.out or Path("evaluation") / (Path(args.model).resolve().name if model is not None else "random"))
    results = run_evaluation(args.tasks, out, settings, model=model, num_envs=args.num_envs,
                             vectorization=args.vectorization, use_cache=False if args.no_cache else None,
                             videos=args.videos)
    write_reports(out, results)
    if args.write_model_card:  # every task this checkpoint finished under --out (this command's are written already)
        finished = finished_records(out, settings.model, settings.weights)
        card = {task: finished[task] for task in model.config.task_names if task in finished}  # the model's order
        logger.info("model card: %s", write_model_card(args.model, model, card))
    logger.info("results: %s", out / "results.md")
    return int(any(r["status"] != "done" for r in results.values()))
