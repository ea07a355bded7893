"""Locate the data folders `tasks/`, `tokenizers/` and `pretrained/` (shipped weights).

They are data, not Python packages (a top-level `tokenizers` package would shadow Hugging Face's
`tokenizers`). In a checkout they sit beside the package; in a built wheel they are copied into
`generalist/_specs/` (see pyproject's force-include). This module is the one place that knows both.
"""
from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


def spec_dir(name: str) -> Path:
    """Return the folder holding the `name` specs ("tasks", "tokenizers" or "pretrained")."""
    if name not in ("tasks", "tokenizers", "pretrained"):
        raise ValueError(f"unknown spec folder {name!r}; expected 'tasks', 'tokenizers' or 'pretrained'")
    for candidate in (_PACKAGE_DIR / "_specs" / name, _PACKAGE_DIR.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(
        f"cannot find the {name}/ spec folder next to the generalist package ({_PACKAGE_DIR}); "
        "reinstall generalist or run from a checkout"
    )
