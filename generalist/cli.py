"""The `generalist` console command: one entry point, one sub-command per job.

Each sub-command hands its remaining arguments to the `main(argv)` of the module that does the
work, so `generalist train ...` and `python scripts/train.py ...` are the same program.

A user error (`generalist.errors.UserError`: an unknown task, a bad recipe key, a missing dataset
or checkpoint) prints one line, `generalist <cmd>: error: <message>`, and exits with status 2, as
argparse does for a bad flag. `--debug` (anywhere on the line) or `GENERALIST_DEBUG=1` shows the
traceback instead. Every other exception is a bug and always shows its traceback.
"""
from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Sequence

from .errors import UserError

COMMANDS = {
    "quickstart": ("generalist.quickstart", "the end-to-end job: data, multi-task training, evaluation, checkpoint"),
    "collect": ("generalist.data.collect", "collect offline datasets (BabyAI bot, SAC/PPO behaviour policies, random)"),
    "train": ("generalist.training", "train one model over a mixture of tasks"),
    "evaluate": ("generalist.evaluation", "evaluate a checkpoint (or a random policy) in the real environments"),
    "compare": ("generalist.evaluation.comparison", "a model's score as a fraction of a reference's, per task, with an interval"),
    "merge": ("generalist.merging", "average the weights of checkpoints of one network (WiSE-FT, model soups)"),
    "study": ("generalist.studies", "run a study (variants x seeds on identical data) and render its tables from results/"),
    "benchmark": ("generalist.benchmarks", "measure throughput: training, sampler, rollout, rl, sac"),
    "viz": ("generalist.viz", "attention maps and Grad-CAM pictures"),
    "ppo": ("generalist.integrations.ppo", "online PPO (stable-baselines3) with the PDiT trunk as features extractor"),
    "cql": ("generalist.integrations.cql", "offline CQL (TorchRL) with a PDiT actor on MuJoCo datasets"),
}


def _usage() -> str:
    width = max(map(len, COMMANDS))
    rows = "\n".join(f"  {name:<{width}}  {text}" for name, (_, text) in COMMANDS.items())
    return (f"usage: generalist [--debug] COMMAND [ARGS...]\n\ncommands:\n{rows}\n\n"
            "--debug (or GENERALIST_DEBUG=1): show the traceback of a user error\n")


def debug_requested(argv: Sequence[str]) -> bool:
    """True when `--debug` is on the command line or GENERALIST_DEBUG is set to a true value."""
    flag = os.environ.get("GENERALIST_DEBUG", "").strip().lower() not in ("", "0", "false", "no")
    return flag or "--debug" in argv


def run_command(command: str, entry: Callable[[list[str]], int | None], argv: Sequence[str]) -> int:
    """Run `entry(argv)` (without `--debug`), turning a UserError into one line on stderr and status 2."""
    debug = debug_requested(argv)
    try:
        return int(entry([a for a in argv if a != "--debug"]) or 0)
    except UserError as error:
        if debug:
            raise
        print(f"generalist {command}: error: {error}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    command, rest = argv[0], argv[1:]
    if command == "--debug" and rest:  # `generalist --debug COMMAND ...`
        return main([*rest, "--debug"])
    if command not in COMMANDS:
        print(f"generalist: unknown command {command!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[command][0])
    return run_command(command, module.main, rest)


if __name__ == "__main__":
    sys.exit(main())
