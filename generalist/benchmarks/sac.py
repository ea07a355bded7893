"""SAC environment steps/s: stable-baselines3 (the behaviour policies' trainer) against sbx's JAX
SAC with the same hyper-parameters, in one run.

`generalist benchmark sac --task mujoco/halfcheetah` (sbx is optional: `pip install sbx-rl`; its
row says so when it is missing). Why: an `expert` MuJoCo policy is about 1M SAC steps, hours on one
core here, and issue 11 asks whether another implementation makes it much cheaper. Both train for
real on the task's own environment (`generalist.envs.make_env`, the harness's pipeline) with the
project's SAC settings (`SAC_KWARGS`, a 256 x 256 MLP); `--train-freq N` also times N gradient
steps every N environment steps (the same update-to-data ratio, fewer calls into the library).
The first `--warmup` steps (random actions, then the first updates and sbx's JIT compilation) are
untimed, and the implementations are measured alternately `--repeats` times (median reported), so
a change of load on a shared machine hits both.
"""
from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import time
from collections.abc import Sequence
from typing import Any

import torch

from generalist.benchmarks.alternate import measure_alternately, rows_markdown
from generalist.io import atomic_write_text
from generalist.precision import cpu_name

IMPLEMENTATIONS = ("stable-baselines3", "sbx")


def _sac(implementation: str, task: str, seed: int, learning_starts: int, train_freq: int) -> Any:
    from generalist.data.behaviour import new_sac, sac_env

    algorithm = None
    if implementation == "sbx":
        from sbx import SAC as algorithm
    return new_sac(sac_env(task, seed), seed, learning_starts, algorithm, train_freq=train_freq, gradient_steps=train_freq)


def sac_steps_per_second(implementation: str, task: str, steps: int, warmup: int, train_freq: int,
                         seed: int = 0) -> float:
    """Environment steps/s of `steps` SAC steps (acting, stepping, one update per step) after
    `warmup` untimed ones, the first half of them random-action `learning_starts`."""
    model = _sac(implementation, task, seed, warmup // 2, train_freq)
    model.learn(warmup)
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def run(task: str, steps: int, warmup: int, train_freqs: Sequence[int], repeats: int) -> dict[str, Any]:
    available = [i for i in IMPLEMENTATIONS if i != "sbx" or importlib.util.find_spec("sbx") is not None]
    rows: list[dict[str, Any]] = []
    for train_freq in train_freqs:
        measure_alternately(rows, f"SAC {task}, {train_freq} update(s) every {train_freq} step(s)", "env steps/s", {
            i: functools.partial(sac_steps_per_second, i, task, steps, warmup, train_freq) for i in available}, repeats)
    return {"rows": rows, "missing": [i for i in IMPLEMENTATIONS if i not in available],
            "settings": {"task": task, "steps": steps, "warmup": warmup, "train_freqs": list(train_freqs),
                         "repeats": repeats, "torch_threads": torch.get_num_threads(),
                         "cpu": cpu_name()}}


def markdown(result: dict[str, Any]) -> str:
    missing = "".join(f"\n{name}: not installed (`pip install sbx-rl`), not measured\n" for name in result["missing"])
    return rows_markdown(result["rows"], "implementation") + missing


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="generalist benchmark sac", description=__doc__.split("\n\n")[0])
    p.add_argument("--task", default="mujoco/halfcheetah")
    p.add_argument("--steps", type=int, default=3000, help="timed environment steps per measurement")
    p.add_argument("--warmup", type=int, default=1000, help="untimed steps first (half of them random actions)")
    p.add_argument("--train-freq", type=int, nargs="+", default=[1, 8], help="updates per call, every as many steps")
    p.add_argument("--repeats", type=int, default=2, help="alternating measurements per row (median reported)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", help="write the JSON here (the Markdown table goes to stdout)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    result = run(args.task, args.steps, args.warmup, args.train_freq, args.repeats)
    if args.out:
        atomic_write_text(args.out, json.dumps(result, indent=1) + "\n")
    print(markdown(result), end="")
    return 0
