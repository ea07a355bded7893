"""`import generalist` is light for workers, and still registers PDiT with the Auto classes."""
from __future__ import annotations

import subprocess
import sys

import pytest


def run(code: str) -> str:
    """Run `code` in a fresh interpreter (the test process has imported everything already)."""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_environment_workers_import_neither_transformers_nor_torch():
    loaded = run("import sys, generalist.envs, generalist.tasks; print(sorted(m for m in ('transformers', 'torch') "
                 "if m in sys.modules))")
    assert loaded == "[]"


@pytest.mark.parametrize("order", [
    "import generalist; from transformers import AutoConfig",      # transformers after generalist
    "from transformers import AutoConfig; import generalist",      # transformers first
    "from generalist import PDiTConfig; from transformers import AutoConfig",  # through the config
    "from generalist.modeling_pdit import PDiTForMultiTask; from transformers import AutoConfig",
])
def test_auto_classes_know_pdit_whatever_the_import_order(order):
    found = run(f"{order}\nfrom transformers import AutoModel\n"
                "config = AutoConfig.for_model('pdit', tasks=[])\n"
                "print(type(config).__name__, AutoModel._model_mapping[type(config)].__name__)")
    assert found == "PDiTConfig PDiTForMultiTask"
