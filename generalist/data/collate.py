"""Collation: the sampler's raw numpy windows -> the model batch of docs/architecture.md.

`{task: {"observations": tokenizer.tokenize(task, raw), "actions", "returns_to_go", "timesteps",
"attention_mask"}}`, plus `"labels"` where the sampler gives them (counterfactual windows); the
task ids of a mixed batch are its keys. A class rather than a function so a DataLoader can pickle
it, tokenizer included, into its worker processes.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from generalist.model_inputs import LABELS
from generalist.tokenization import UnifiedTokenizer, trim_unused_words


class WindowCollator:
    """Tokenizes observations (mission slots no window uses dropped) and converts the rest to
    tensors with the contract's dtypes."""

    def __init__(self, tokenizer: UnifiedTokenizer) -> None:
        self.tokenizer = tokenizer

    def __call__(self, windows: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
        batch = {}
        for task, w in windows.items():
            discrete = self.tokenizer.tasks[task].action_space.kind == "discrete"
            batch[task] = {
                "observations": trim_unused_words(self.tokenizer.tokenize(task, w["observations"])),
                "actions": torch.from_numpy(np.asarray(w["actions"], np.int64 if discrete else np.float32)),
                "returns_to_go": torch.from_numpy(np.asarray(w["returns_to_go"], np.float32)),
                "timesteps": torch.from_numpy(np.asarray(w["timesteps"], np.int64)),
                "attention_mask": torch.from_numpy(np.asarray(w["attention_mask"], bool)),
            }
            if LABELS in w:
                batch[task][LABELS] = torch.from_numpy(np.asarray(w[LABELS], np.int64))
        return batch


def batch_to_device(batch: Any, device: torch.device | str) -> Any:
    """A model batch (nested dicts of tensors) moved to `device`."""
    if isinstance(batch, torch.Tensor):
        return batch.to(device, non_blocking=True)
    if isinstance(batch, Mapping):
        return {k: batch_to_device(v, device) for k, v in batch.items()}
    return batch
