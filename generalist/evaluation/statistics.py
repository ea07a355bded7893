"""Statistics of evaluation episodes: per-target summaries, IQM and stratified bootstrap CIs.

Aggregates follow rliable (Agarwal et al. 2021); the choices are in the package docstring.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from ..tasks import TaskSpec

BOOTSTRAP_SAMPLES = 2000
BOOTSTRAP_SEED = 0
CONFIDENCE = 0.95


def interquartile_mean(values: Sequence[float] | np.ndarray) -> float:
    """Mean of the middle 50%: drop floor(n/4) values at each end (scipy's trim_mean(x, 0.25),
    as rliable computes it)."""
    x = np.sort(np.asarray(values, dtype=np.float64).ravel())
    if x.size == 0:
        raise ValueError("the IQM of no values is undefined")
    cut = int(0.25 * x.size)
    return float(x[cut:x.size - cut].mean())


def _iqm_rows(samples: np.ndarray) -> np.ndarray:
    """IQM of each row of [B, n]."""
    x = np.sort(samples, axis=1)
    cut = int(0.25 * x.shape[1])
    return x[:, cut:x.shape[1] - cut].mean(axis=1)


def bootstrap_ci(strata: Sequence[np.ndarray], statistic: Callable[[list[np.ndarray]], np.ndarray],
                 samples: int = BOOTSTRAP_SAMPLES, seed: int = BOOTSTRAP_SEED,
                 confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Percentile bootstrap CI of `statistic`, resampling within each stratum (task) with
    replacement. `statistic` maps the resampled strata, each [samples, n_i], to [samples] values."""
    rng = np.random.default_rng(seed)
    resampled = [np.asarray(s, np.float64)[rng.integers(0, len(s), size=(samples, len(s)))] for s in strata]
    return _percentile_interval(statistic(resampled), confidence)


def _percentile_interval(values: np.ndarray, confidence: float) -> tuple[float, float]:
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(values, [tail, 100 - tail])
    return float(low), float(high)


def aggregate(scores: Mapping[str, Sequence[float] | np.ndarray], samples: int = BOOTSTRAP_SAMPLES,
              seed: int = BOOTSTRAP_SEED) -> dict[str, Any]:
    """Mean (of task means) and IQM (of pooled episodes) of per-episode normalised scores
    `{task: scores}`, each with a stratified-bootstrap 95% CI."""
    strata = [np.asarray(s, np.float64) for s in scores.values()]
    if not strata or any(s.size == 0 for s in strata):
        raise ValueError("aggregate needs at least one score for every task")
    return {
        "tasks": list(scores),
        "mean": float(np.mean([s.mean() for s in strata])),
        "mean_ci": list(bootstrap_ci(strata, lambda r: np.mean([x.mean(axis=1) for x in r], axis=0), samples, seed)),
        "iqm": interquartile_mean(np.concatenate(strata)),
        "iqm_ci": list(bootstrap_ci(strata, lambda r: _iqm_rows(np.concatenate(r, axis=1)), samples, seed)),
    }


def recipe_means(runs: Sequence[Sequence[float] | np.ndarray], rng: np.random.Generator,
                 samples: int = BOOTSTRAP_SAMPLES, picks: np.ndarray | None = None) -> np.ndarray:
    """[samples] bootstrap replicates of a recipe's mean score from its runs' per-episode scores
    (one array per training seed): the seeds drawn with replacement, then, independently for each
    draw, that seed's episodes. The estimate is the mean of the seed means, so the interval holds
    both the seeds' spread and the episodes' (a hierarchical bootstrap); one run is its episodes.
    `picks` ([samples, runs] run indices) fixes the seed draws instead, so that two recipes paired
    by seed draw the same seeds (`ratio_interval(paired=True)`)."""
    arrays = [np.asarray(r, np.float64) for r in runs]
    if not arrays or any(a.size == 0 for a in arrays):
        raise ValueError("a recipe's mean needs at least one run, each with at least one episode")
    if picks is None:
        picks = rng.integers(0, len(arrays), size=(samples, len(arrays)))
    elif picks.shape != (samples, len(arrays)):
        raise ValueError(f"picks must be [samples, runs] = [{samples}, {len(arrays)}], got {list(picks.shape)}")
    total = np.zeros(samples)
    for slot in range(len(arrays)):
        means = np.stack([a[rng.integers(0, a.size, size=(samples, a.size))].mean(axis=1) for a in arrays], axis=1)
        total += means[np.arange(samples), picks[:, slot]]
    return total / len(arrays)


def recipe_interval(runs: Sequence[Sequence[float] | np.ndarray], samples: int = BOOTSTRAP_SAMPLES,
                    seed: int = BOOTSTRAP_SEED, confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """A recipe's mean score (the mean of its runs' means) and its percentile interval from
    `recipe_means`."""
    mean = float(np.mean([np.mean(r) for r in runs]))
    return (mean, *_percentile_interval(recipe_means(runs, np.random.default_rng(seed), samples), confidence))


def ratio_interval(candidate: Sequence[Sequence[float] | np.ndarray], reference: Sequence[Sequence[float] | np.ndarray],
                   samples: int = BOOTSTRAP_SAMPLES, seed: int = BOOTSTRAP_SEED, confidence: float = CONFIDENCE,
                   paired: bool = False) -> tuple[float, float, float]:
    """The ratio of two recipes' mean scores (candidate over reference: "90% of its single-task
    reference"), each the mean of its runs' means, with a percentile bootstrap interval drawing
    both recipes independently (`recipe_means`). Meaningful only for a reference clearly above
    zero (the random policy): near zero the ratio has no finite interval.

    `paired`: the recipes trained on the same seeds, `candidate[i]` and `reference[i]` being one
    training seed's runs, and each replicate draws the seeds once for both (their episodes still
    independently). Where the seed sets a large share of both scores (the same data order), that
    share cancels in the ratio instead of widening its interval; where it does not, the interval
    is about the unpaired one."""
    if paired and len(candidate) != len(reference):
        raise ValueError(f"a paired ratio needs one candidate run per reference run, got {len(candidate)} and {len(reference)}")
    rng = np.random.default_rng(seed)
    ratio = np.mean([np.mean(r) for r in candidate]) / np.mean([np.mean(r) for r in reference])
    picks = rng.integers(0, len(reference), size=(samples, len(reference))) if paired else None
    values = recipe_means(candidate, rng, samples, picks) / recipe_means(reference, rng, samples, picks)
    return (float(ratio), *_percentile_interval(values, confidence))


def success(task: TaskSpec, episode_return: float) -> bool | None:
    """Whether an episode succeeded: BabyAI rewards only completion (return > 0); the other
    domains' cards define no success (None)."""
    return bool(episode_return > 0) if task.domain == "babyai" else None


def summarize(task: TaskSpec, episodes: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per-target statistics of episode records, and the first target's as the headline."""
    targets = list(dict.fromkeys(e["target"] for e in episodes))
    per_target = {}
    for target in targets:
        group = [e for e in episodes if e["target"] == target]
        returns = np.asarray([e["return"] for e in group], np.float64)
        normalized = np.asarray(task.normalized_score(returns), np.float64)
        successes = [e["success"] for e in group]
        per_target[str(target)] = {
            "target": target,
            "episodes": len(group),
            "mean_return": float(returns.mean()),
            "std_return": float(returns.std()),
            "normalized_score": float(normalized.mean()),
            "normalized_score_ci": list(bootstrap_ci([normalized], lambda r: r[0].mean(axis=1))),
            "success_rate": None if successes[0] is None else float(np.mean(successes)),
            "mean_length": float(np.mean([e["length"] for e in group])),
        }
        if "action_counts" in group[0]:  # discrete tasks: the share of each action over the target's steps
            counts = np.sum([e["action_counts"] for e in group], axis=0, dtype=np.float64)
            per_target[str(target)]["action_share"] = [round(float(c), 4) for c in counts / counts.sum()]
    return {**per_target[str(targets[0])], "targets": per_target}
