"""Throughput measured alternately (A B A B ...), shared by the RL benchmarks: on a shared machine a
change of load then hits every contender, and the median of each is reported with its runs."""
from __future__ import annotations

import statistics
from collections.abc import Callable
from typing import Any


def measure_alternately(rows: list[dict[str, Any]], what: str, unit: str, measures: dict[str, Callable[[], float]],
                        repeats: int) -> None:
    """Call each of `measures` in turn, `repeats` rounds; append one row per contender (its name
    under `network`) with the median and every run."""
    values: dict[str, list[float]] = {name: [] for name in measures}
    for _ in range(repeats):
        for name, measure in measures.items():
            values[name].append(measure())
    for name, runs in values.items():
        rows.append({"what": what, "network": name, "unit": unit, "value": statistics.median(runs), "runs": runs})


def rows_markdown(rows: list[dict[str, Any]], contender: str) -> str:
    """The rows as a Markdown table whose second column is headed `contender`."""
    lines = [f"| measurement | {contender} | throughput (median) | runs |", "|---|---|---|---|"]
    lines += [f"| {r['what']} | {r['network']} | {r['value']:.1f} {r['unit']} | "
              f"{', '.join(f'{v:.1f}' for v in r['runs'])} |" for r in rows]
    return "\n".join(lines) + "\n"
