"""What an evaluation writes at the end: summary.json, results.md, a plot per domain, the model card."""
from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..io import atomic_write_text
from ..model_card import render_model_card
from ..modeling_pdit import PDiTForMultiTask
from ..tasks import get_task
from .statistics import aggregate


def headline_scores(record: Mapping[str, Any]) -> np.ndarray:
    """Per-episode normalised scores of a finished task's headline (first) target."""
    card = get_task(record["task"])
    target = record["summary"]["target"]
    returns = [e["return"] for e in record["episodes"] if e["target"] == target]
    return np.atleast_1d(card.normalized_score(np.asarray(returns, np.float64)))


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return ""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v, digits) for v in value) + "]"
    if not isinstance(value, float):
        return str(value)
    return f"{value:.0f}" if abs(value) >= 10 ** digits else f"{value:.{digits}g}"


def markdown_report(results: Mapping[str, Mapping[str, Any]], domains: Mapping[str, Mapping[str, Any]]) -> str:
    """The results as Markdown: one row per (task, target), one per domain, then failures and
    offline metrics where present."""
    lines = ["## Tasks", "", "| task | target | episodes | return (mean ± std) | normalised score [95% CI] | success | "
             "length |", "|---|---|---|---|---|---|---|"]
    done = {t: r for t, r in results.items() if r["status"] == "done"}
    for task, record in done.items():
        for row in record["summary"]["targets"].values():
            lines.append(f"| {task} | {_fmt(row['target'])} | {row['episodes']} | {_fmt(row['mean_return'])} ± "
                         f"{_fmt(row['std_return'])} | {_fmt(row['normalized_score'])} {_fmt(row['normalized_score_ci'])} | "
                         f"{_fmt(row['success_rate'])} | {_fmt(row['mean_length'])} |")
    lines += ["", "## Domains (normalised scores)", "", "| domain | tasks | mean [95% CI] | IQM [95% CI] |", "|---|---|---|---|"]
    for domain, agg in domains.items():
        lines.append(f"| {domain} | {len(agg['tasks'])} | {_fmt(agg['mean'])} {_fmt(agg['mean_ci'])} | "
                     f"{_fmt(agg['iqm'])} {_fmt(agg['iqm_ci'])} |")
    offline = {t: r["offline"] for t, r in done.items() if r.get("offline")}
    if offline:
        lines += ["", "## Offline action metrics (held-out episodes)", "",
                  "| task | dataset | episodes | steps | accuracy | copying's accuracy | the most common action's | "
                  "accuracy where the action changes (the most common action's) | MSE |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for task, row in offline.items():
            changed = (f"{_fmt(row['changed_action_accuracy'])} ({_fmt(row['changed_majority_action_accuracy'])})"
                       if row.get("changed_action_accuracy") is not None else "")
            lines.append(f"| {task} | {row['quality']} | {row['episodes']} | {row['steps']} | "
                         f"{_fmt(row.get('action_accuracy'))} | {_fmt(row.get('action_repeat_rate'))} | "
                         f"{_fmt(row.get('majority_action_accuracy'))} | {changed} | {_fmt(row.get('action_mse'))} |")
    failed = {t: r for t, r in results.items() if r["status"] != "done"}
    if failed:
        lines += ["", "## Failed", ""] + [f"- {t}: {r['error'].strip().splitlines()[-1]}" for t, r in failed.items()]
    return "\n".join(lines) + "\n"


def plot_domain(domain: str, records: Mapping[str, Mapping[str, Any]], aggregate_row: Mapping[str, Any],
                path: str | Path) -> None:
    """Bar plot of one domain's headline normalised scores with their 95% CIs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(records)
    scores = [records[t]["summary"]["normalized_score"] for t in names]
    cis = np.asarray([records[t]["summary"]["normalized_score_ci"] for t in names])
    errors = np.abs(cis.T - np.asarray(scores))
    fig, ax = plt.subplots(figsize=(max(4.0, 1.2 + 1.1 * len(names)), 3.6))
    ax.bar(range(len(names)), scores, yerr=errors, capsize=4, color="tab:blue")
    ax.axhline(aggregate_row["iqm"], color="tab:orange", linestyle="--", label="IQM")
    ax.set_xticks(range(len(names)), [t.split("/", 1)[1] for t in names], rotation=30, ha="right")
    ax.set_ylabel("normalised score")
    low, high = aggregate_row["iqm_ci"]
    ax.set_title(f"{domain}\nIQM {aggregate_row['iqm']:.1f} [{low:.1f}, {high:.1f}] (95% CI)")
    ax.legend(loc="best")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def json_text(data: Any) -> str:
    """Records as JSON: indented, and refusing NaN (a NaN score is a bug to see, not to store)."""
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def write_reports(out_dir: str | Path, results: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """summary.json, results.md and plots/<domain>.png from the task records `results`."""
    out = Path(out_dir)
    done = {t: r for t, r in results.items() if r["status"] == "done"}
    by_domain: dict[str, dict[str, Mapping[str, Any]]] = {}
    for task, record in done.items():
        by_domain.setdefault(get_task(task).domain, {})[task] = record
    domains = {d: aggregate({t: headline_scores(r) for t, r in recs.items()}) for d, recs in sorted(by_domain.items())}
    summary = {
        "tasks": {t: ({"status": "done", **r["summary"], "offline": r.get("offline")} if r["status"] == "done"
                      else {"status": r["status"], "error": r["error"]}) for t, r in results.items()},
        "domains": domains,
    }
    atomic_write_text(out / "summary.json", json_text(summary))
    atomic_write_text(out / "results.md", markdown_report(results, domains))
    for domain, records in by_domain.items():
        plot_domain(domain, records, domains[domain], out / "plots" / f"{domain}.png")
    return summary


def write_model_card(model_dir: str | Path, model: PDiTForMultiTask, results: Mapping[str, Mapping[str, Any]]) -> Path:
    """Put the finished tasks' headline results into the checkpoint's README.md (model-index
    metadata and the evaluation table); the weights are not rewritten."""
    keys = ("mean_return", "std_return", "normalized_score", "success_rate", "episodes")
    rows = {t: {k: r["summary"][k] for k in keys} for t, r in results.items() if r["status"] == "done"}
    path = Path(model_dir) / "README.md"
    atomic_write_text(path, render_model_card(model.config, rows, Path(model_dir).resolve().name))
    return path
