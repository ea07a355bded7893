"""The model card (README.md with Hugging Face metadata) written beside every checkpoint."""
from __future__ import annotations

from typing import Any

import yaml

from .configuration_pdit import PDiTConfig


def _model_index(name: str, results: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Hub `model-index` entries: one result per task, the mean return as the metric."""
    entries = []
    for task, row in results.items():
        entries.append({
            "task": {"type": "reinforcement-learning", "name": "reinforcement-learning"},
            "dataset": {"type": task, "name": task},
            "metrics": [{"type": "mean_reward", "name": "mean_reward",
                         "value": f"{row['mean_return']:.2f} +/- {row['std_return']:.2f}"}],
        })
    return [{"name": name, "results": entries}]


def render_model_card(config: PDiTConfig, results: dict[str, dict[str, Any]] | None = None,
                      name: str = "pdit") -> str:
    """Markdown model card: metadata front matter, the architecture, tasks and results tables.

    `results` maps task name to a summary with at least `mean_return` and `std_return`
    (optionally `normalized_score`, `success_rate`, `episodes`), as the evaluation harness writes.
    """
    meta: dict[str, Any] = {
        "library_name": "generalist",
        "tags": ["reinforcement-learning", "decision-transformer", "pdit", "multi-task"]
                + sorted({t["domain"] for t in config.tasks}),
    }
    if results:
        meta["model-index"] = _model_index(name, results)
    lines = ["---", yaml.safe_dump(meta, sort_keys=False).strip(), "---", "", f"# {name}", "",
             f"A `{config.variant}` model (generalist's PDiT implementation, Mao et al., AAMAS 2024): "
             f"L={config.n_layers} blocks, perceiver width {config.perceiver_width}, decider width "
             f"{config.decider_width}, context K={config.context_length}, layout `{config.layout}`"
             + (", with the observation shortcut (beyond the paper: `observation_shortcut`, docs/architecture.md)"
                if config.observation_shortcut else "")
             + (", gated per deciding layer (`observation_shortcut_gate`)" if config.observation_shortcut_gate else "")
             + (", with the BabyAI view modulated by its mission (beyond the paper: `mission_film`, "
                "docs/architecture.md)" if config.mission_film else "")
             + ".", "",
             "| task | domain | modality | action space | return scale |", "|---|---|---|---|---|"]
    for task in config.task_table():
        space = f"discrete({task.action.n})" if task.discrete else f"box({task.action.dim})"
        lines.append(f"| {task.name} | {task.domain} | {task.token_spec['modality']} | {space} | "
                     f"{task.return_scale} |")
    if results:
        lines += ["", "## Evaluation", "", "| task | episodes | mean return | std | normalised score | success |",
                  "|---|---|---|---|---|---|"]
        for task, row in results.items():
            cells = [_cell(row.get(k)) for k in ("episodes", "mean_return", "std_return", "normalized_score",
                                                   "success_rate")]
            lines.append(f"| {task} | " + " | ".join(cells) + " |")
    lines += ["", "Load it with `generalist.PDiTForMultiTask.from_pretrained(dir)` (or `AutoModel` "
              "after `import generalist`); the tokenizer and its normalisation statistics come with it.", ""]
    return "\n".join(lines)


def _cell(value: Any) -> str:
    """A number of the evaluation table as the card shows it: 3 significant digits, blank if absent."""
    return "" if value is None else f"{value:.3g}" if isinstance(value, float) else str(value)
