"""generalist: one PDiT agent for Atari, MuJoCo and BabyAI, in Hugging Face format.

Importing the package makes `AutoModel.from_pretrained(dir)` work on any saved generalist
checkpoint: PDiT is registered with transformers' Auto classes as soon as transformers is
imported (at once if it already is). The package itself imports neither transformers nor the
model, so an environment, collection or data worker that never builds a model does not pay for
them at start-up (docs/performance.md measures it); `generalist.PDiTForMultiTask` and friends
load on first use.
"""
from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
from typing import Any

__all__ = ["PDiTConfig", "PDiTForMultiTask", "PDiTOutput"]
__version__ = "0.1.0"

_LAZY = {"PDiTConfig": "configuration_pdit", "PDiTForMultiTask": "modeling_pdit", "PDiTOutput": "modeling_pdit"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class _RegisterWhenTransformersLoads(importlib.abc.MetaPathFinder):
    """Finds nothing itself: when `transformers` is about to load, wraps its loader so that the
    model module (which registers the Auto classes when it loads) is imported right after."""

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        if fullname != "transformers":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is not None and spec.loader is not None:
            run = spec.loader.exec_module

            def exec_module(module: Any) -> None:
                run(module)
                if "generalist.configuration_pdit" not in sys.modules:  # else that import registers
                    importlib.import_module("generalist.modeling_pdit")

            spec.loader.exec_module = exec_module
        return spec


if "transformers" in sys.modules:
    importlib.import_module("generalist.modeling_pdit")  # registers the Auto classes
elif not any(isinstance(f, _RegisterWhenTransformersLoads) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWhenTransformersLoads())
