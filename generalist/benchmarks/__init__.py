"""Benchmarks, one module each, behind `generalist benchmark NAME [ARGS...]`.

Every benchmark prints ratios measured in one run (the machines here are shared and noisy):
`training` (PDiT, its variants and baselines beside transformers' Decision Transformer),
`sampler` (the data loader against a training step, and memory on a dataset larger than RAM),
`rollout` (the perceiver cache, evaluation throughput), `rl` (PPO and CQL with PDiT) and `sac`
(the behaviour policies' SAC against sbx's JAX SAC).
"""
from __future__ import annotations

import importlib
import sys

BENCHMARKS = {
    "training": "generalist.benchmarks.training",
    "sampler": "generalist.benchmarks.sampler",
    "rollout": "generalist.benchmarks.rollout",
    "rl": "generalist.benchmarks.rl",
    "sac": "generalist.benchmarks.sac",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in BENCHMARKS:
        print(f"usage: generalist benchmark {{{','.join(BENCHMARKS)}}} [ARGS...]", file=sys.stderr)
        return 0 if argv[:1] in (["-h"], ["--help"]) else 2
    return int(importlib.import_module(BENCHMARKS[argv[0]]).main(argv[1:]) or 0)
