"""PPO environment steps/s and CQL gradient steps/s, PDiT vs the default networks, in one run.

`generalist benchmark rl --out docs/rl_benchmark.json` (also `python scripts/benchmark_rl.py`); needs the
`rl` extra.

Every measurement trains for real (PPO: rollouts and updates with the paper's settings, so env
steps/s includes both; CQL: full gradient steps of all losses) in this one process, on the same
data and seeds. The networks of a row are measured alternately `--repeats` times and the median
is reported, so a change of load on a shared machine does not favour one of them. The first PPO
rollout and update and the first CQL steps (warm-up) are outside the timed part.
"""
from __future__ import annotations

import argparse
import functools
import json
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import torch

from generalist.benchmarks.alternate import measure_alternately, rows_markdown
from generalist.integrations.cql import CQLSettings, build_agent, load_transitions
from generalist.integrations.ppo import PPOSettings, build_ppo
from generalist.io import atomic_write_text
from generalist.precision import cpu_name
from generalist.tasks import get_task


def ppo_steps_per_second(settings: PPOSettings) -> float:
    """Env steps/s of `settings.steps` PPO steps after one untimed warm-up rollout and update."""
    algorithm = build_ppo(settings)
    warmup = settings.n_envs * settings.n_steps
    algorithm.learn(warmup)
    start = time.perf_counter()
    algorithm.learn(settings.steps, reset_num_timesteps=False)
    return (algorithm.num_timesteps - warmup) / (time.perf_counter() - start)


def cql_steps_per_second(settings: CQLSettings, data: Any, tokenizer: Any, warmup: int = 3) -> float:
    """Gradient steps/s of `settings.steps` CQL updates after `warmup` untimed ones."""
    agent = build_agent(settings, get_task(settings.task), tokenizer, data["observation"].shape[-1])
    generator = torch.Generator().manual_seed(settings.seed)
    batches = [data[torch.randint(len(data), (settings.batch_size,), generator=generator)]
               for _ in range(warmup + settings.steps)]
    for batch in batches[:warmup]:
        agent.update(batch)
    start = time.perf_counter()
    for batch in batches[warmup:]:
        agent.update(batch)
    return settings.steps / (time.perf_counter() - start)


def run(atari_task: str, ppo_steps: int, cartpole_steps: int, cql_quality: str, cql_steps: int,
        preset: str, patch_size: int, repeats: int = 3) -> dict[str, Any]:
    rows: list[dict[str, Any]] = []
    atari = PPOSettings(task=atari_task, steps=ppo_steps, preset=preset, patch_size=patch_size)
    measure_alternately(rows, f"PPO {atari_task}", "env steps/s", {
        e: functools.partial(ppo_steps_per_second, replace(atari, extractor=e)) for e in ("nature-cnn", "pdit")}, repeats)
    cartpole = PPOSettings(task="CartPole-v1", steps=cartpole_steps, preset=preset)
    measure_alternately(rows, "PPO CartPole-v1", "env steps/s", {
        e: functools.partial(ppo_steps_per_second, replace(cartpole, extractor=e)) for e in ("mlp", "pdit")}, repeats)
    cql = CQLSettings(quality=cql_quality, steps=cql_steps, preset=preset)
    data, tokenizer = load_transitions(cql.task, cql.quality)
    measure_alternately(rows, f"CQL {cql.task} {cql_quality} (batch {cql.batch_size})", "gradient steps/s", {
        f"{a} actor": functools.partial(cql_steps_per_second, replace(cql, actor=a), data, tokenizer)
        for a in ("mlp", "pdit")}, repeats)
    return {"rows": rows, "settings": {"atari_task": atari_task, "ppo_steps": ppo_steps, "cartpole_steps": cartpole_steps,
                                       "cql_quality": cql_quality, "cql_steps": cql_steps, "preset": preset,
                                       "patch_size": patch_size, "repeats": repeats,
                                       "torch_threads": torch.get_num_threads(),
                                       "machine": cpu_name()}}


def markdown(result: dict[str, Any]) -> str:
    return rows_markdown(result["rows"], "network")


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="generalist benchmark rl", description=__doc__.split("\n\n")[0])
    p.add_argument("--atari-task", default="atari/pong")
    p.add_argument("--ppo-steps", type=int, default=2048, help="timed PPO env steps per Atari row")
    p.add_argument("--cartpole-steps", type=int, default=4096, help="timed PPO env steps per CartPole row")
    p.add_argument("--cql-quality", default="medium", help="Hopper dataset quality for the CQL rows")
    p.add_argument("--cql-steps", type=int, default=50, help="timed CQL gradient steps per row")
    p.add_argument("--preset", default="tiny")
    p.add_argument("--patch-size", type=int, default=12)
    p.add_argument("--repeats", type=int, default=3, help="alternating measurements per row (median reported)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", help="write the JSON here (the Markdown table goes to stdout)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    result = run(args.atari_task, args.ppo_steps, args.cartpole_steps, args.cql_quality, args.cql_steps,
                 args.preset, args.patch_size, args.repeats)
    if args.out:
        atomic_write_text(args.out, json.dumps(result, indent=1) + "\n")
    print(markdown(result), end="")
    return 0
