"""Training-step throughput on this machine's matrix units, beside transformers' Decision Transformer.

    generalist benchmark training                      # presets small and paper, K from the preset, batch 64
    generalist benchmark training --presets paper --steps 3 --out step.json
    generalist benchmark training --variants           # every variant and baseline on Hopper, DT's size

The step table: for each preset and each task's batches (BabyAI bot windows, Pong, Hopper, read
through the real sampler and collator), seconds per optimiser step (forward, backward, AdamW) of

- `fp32 + attention dropout`: the former default (attention-weight dropout at the model's dropout
  forces SDPA onto its unfused maths, and torch's `nn.Dropout` on the residual branches, as every
  step did before docs/performance.md's changes);
- `fp32`: attention-weight dropout off (`attention_dropout: 0`, the default), the project's
  residual dropout (`generalist.dropout`, a cheaper mask);
- `bf16, torch dropout`: bf16 autocast with torch's `nn.Dropout` back on the residual branches;
- `bf16`: bf16 autocast and the project's dropout (the training default where the CPU has bf16
  matrix units; on one without them bf16 is emulated at about 1 GFLOP/s, so the bf16 rows are
  skipped there and the run says so),

then the speed-up over the former default, achieved FLOP/s against the matmul peak *of the
precision used* (both peaks measured in this run), and the share of the step's CPU time spent in
matrix products (torch.profiler, self time of mm / addmm / bmm and the fused attention kernels).
The configurations are timed step by step in turn (A, B, C, A, B, C, ...), so load from other
processes slows all alike and the ratios stay honest on shared cores. FLOPs come from
`torch.utils.flop_counter` on one real step; transformers' `DecisionTransformerModel` runs on the
Hopper windows at each preset's width and depth.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch.profiler import ProfilerActivity, profile
from torch.utils.flop_counter import FlopCounterMode
from transformers import DecisionTransformerConfig, DecisionTransformerModel

from ..configuration_pdit import PRESETS, VARIANT_RECORDS, VARIANTS
from ..data import WindowCollator, WindowSampler, load_episodes
from ..dropout import Dropout
from ..factory import build_model
from ..precision import autocast, native_bf16
from ..tokenization import UnifiedTokenizer

MUJOCO_TASK = "mujoco/hopper"
MIXED_TASKS = ("babyai/goto-redball", "mujoco/hopper", "atari/pong")
#: Ops whose self time is matrix-product work (the fused attention kernels do little else).
MATMUL_OPS = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm",
              "aten::_scaled_dot_product_flash_attention_for_cpu",
              "aten::_scaled_dot_product_flash_attention_for_cpu_backward", "aten::mkldnn_convolution",
              "aten::convolution_backward")
#: Step configurations of the step table: (name, precision, attention-weight dropout as the
#: model's dropout, torch's nn.Dropout on the residual branches instead of generalist.dropout).
STEP_CONFIGS = (("fp32 + attention dropout", "fp32", True, True), ("fp32", "fp32", False, False),
                ("bf16, torch dropout", "bf16", False, True), ("bf16", "bf16", False, False))


def with_torch_dropout(model: torch.nn.Module) -> torch.nn.Module:
    """`model` with torch's nn.Dropout (same p) in place of every generalist.dropout.Dropout: the
    residual dropout as it ran before."""
    for module in list(model.modules()):
        for name, child in module.named_children():
            if isinstance(child, Dropout):
                setattr(module, name, torch.nn.Dropout(child.p))
    return model


def matmul_peak(dtype: torch.dtype = torch.float32, size: int = 2048, repeats: int = 10) -> float:
    """Achieved FLOP/s of a square matrix multiply in `dtype`: this machine's practical peak."""
    a, b = torch.randn(size, size, dtype=dtype), torch.randn(size, size, dtype=dtype)
    a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * size**3 * repeats / (time.perf_counter() - start)


def step_flops(step: Callable[[], torch.Tensor]) -> int:
    """FLOPs of one forward + backward."""
    counter = FlopCounterMode(display=False)
    with counter:
        step().backward()
    return counter.get_total_flops()


def optimiser_step(model: torch.nn.Module, loss: Callable[[], torch.Tensor], precision: str = "fp32") -> Callable[[], None]:
    """One training step as the trainer takes it: forward under `precision`, backward, AdamW."""
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)
    model.train()

    def one() -> None:
        optimizer.zero_grad(set_to_none=True)
        with autocast(precision, "cpu"):
            value = loss()
        value.backward()
        optimizer.step()

    return one


def time_interleaved(steps: dict[str, Callable[[], None]], repeats: int, warmup: int = 2) -> dict[str, float]:
    """Median seconds per call of each step function, called in turn (A, B, C, A, B, C, ...)."""
    for _ in range(warmup):
        for one in steps.values():
            one()
    times: dict[str, list[float]] = {name: [] for name in steps}
    for _ in range(repeats):
        for name, one in steps.items():
            start = time.perf_counter()
            one()
            times[name].append(time.perf_counter() - start)
    return {name: statistics.median(values) for name, values in times.items()}


def profile_step(one: Callable[[], None]) -> Any:
    """torch.profiler's per-op averages of one step."""
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        one()
    return prof.key_averages()


def matmul_share(events: Any) -> float:
    """Share of a profiled step's CPU self time spent in matrix products."""
    total = sum(e.self_cpu_time_total for e in events)
    return sum(e.self_cpu_time_total for e in events if e.key in MATMUL_OPS) / total


def top_ops(events: Any, rows: int = 10) -> str:
    """The profile's top rows by self CPU time, as a Markdown table."""
    total = sum(e.self_cpu_time_total for e in events)
    lines = ["| op | self CPU % | calls |", "|---|---|---|"]
    for e in sorted(events, key=lambda e: -e.self_cpu_time_total)[:rows]:
        lines.append(f"| `{e.key}` | {100 * e.self_cpu_time_total / total:.1f} | {e.count} |")
    return "\n".join(lines)


def ensure_data(tasks: tuple[str, ...]) -> dict[str, str]:
    """Quality per task for the benchmark's windows, collecting small datasets if none exist."""
    from ..data.collect import collect

    qualities = {}
    for task in tasks:
        for quality in ("medium", "expert", "random"):
            try:
                load_episodes(task, quality, validate_data=False)
                qualities[task] = quality
                break
            except FileNotFoundError:
                continue
        else:
            collect(task, "expert" if task.startswith("babyai") else "random", episodes=20, seed=0)
            qualities[task] = "expert" if task.startswith("babyai") else "random"
    return qualities


def load_tables(tasks: tuple[str, ...]) -> dict[str, Any]:
    """One dataset per task (collected first when there is none)."""
    return {t: load_episodes(t, q) for t, q in ensure_data(tasks).items()}


def load_batches(tables: dict[str, Any], context: int, batch_size: int) -> tuple[UnifiedTokenizer, dict[str, dict]]:
    """The tokenizer (MuJoCo statistics fitted) and one collated single-task batch per task."""
    tokenizer = UnifiedTokenizer.from_spec(list(tables))
    for task, table in tables.items():
        if task.startswith("mujoco/"):
            tokenizer.fit_normalization(task, table.steps("state").to_numpy())
    collate = WindowCollator(tokenizer)
    return tokenizer, {t: collate(WindowSampler({t: table}, context, batch_size, seed=0).batch(0))
                       for t, table in tables.items()}


def hf_decision_transformer(width: int, layers: int, heads: int, context: int, state_dim: int, act_dim: int) -> DecisionTransformerModel:
    config = DecisionTransformerConfig(state_dim=state_dim, act_dim=act_dim, hidden_size=width, n_layer=layers,
                                       n_head=heads, n_inner=4 * width, max_ep_len=1000, n_positions=3 * context,
                                       resid_pdrop=0.1, embd_pdrop=0.1, attn_pdrop=0.1, action_tanh=True)
    return DecisionTransformerModel(config)


def hf_dt_loss(model: DecisionTransformerModel, sub: dict[str, Any]) -> Callable[[], torch.Tensor]:
    """The Decision Transformer's training loss on the same windows as ours."""
    states = sub["observations"]["state_tokens"].flatten(-2)
    actions = sub["actions"]
    mask = sub["attention_mask"]

    def loss() -> torch.Tensor:
        out = model(states=states, actions=actions, returns_to_go=sub["returns_to_go"][..., None] / 1000.0,
                    timesteps=sub["timesteps"].clamp(max=999), attention_mask=mask.long())
        return torch.nn.functional.mse_loss(out.action_preds[mask], actions[mask])

    return loss


def step_table(presets: list[str], tasks: tuple[str, ...], batch_size: int, steps: int,
               peaks: dict[str, float], show_profiles: bool = False,
               configs: tuple[tuple[str, str, bool, bool], ...] = STEP_CONFIGS) -> list[dict[str, Any]]:
    """The step table's rows: one per (preset, task batch, configuration of `configs`), plus DT
    per preset. With `show_profiles`, each configuration's top ops are printed as they are measured."""
    rows, tables = [], load_tables(tasks)
    for preset in presets:
        sizes = PRESETS[preset]
        context = sizes["context_length"]
        tokenizer, batches = load_batches(tables, context, batch_size)
        for task in tasks:
            batch = batches[task]
            steps_by_config, flops = {}, None
            for name, precision, attention_dropout, torch_dropout in configs:
                torch.manual_seed(0)
                model = build_model([task], preset=preset, tokenizer=tokenizer,
                                    attention_dropout=sizes["dropout"] if attention_dropout else 0.0)
                model = with_torch_dropout(model) if torch_dropout else model
                loss = lambda m=model, b=batch: m(b).loss  # noqa: E731
                flops = flops or step_flops(loss)
                steps_by_config[name] = optimiser_step(model, loss, precision)
            seconds = time_interleaved(steps_by_config, steps)
            reference = seconds[configs[0][0]]
            for name, precision, *_ in configs:
                events = profile_step(steps_by_config[name])
                if show_profiles:
                    print(f"\n{preset}, {task}, {name}: top ops of one step\n{top_ops(events)}", flush=True)
                rows.append({"preset": preset, "batch": task, "config": name, "precision": precision,
                             "seconds_per_step": seconds[name], "speedup": reference / seconds[name],
                             "gflop_per_step": flops / 1e9, "flop_per_s": flops / seconds[name],
                             "peak_share": flops / seconds[name] / peaks[precision],
                             "matmul_share": matmul_share(events)})
        if MUJOCO_TASK in batches:
            hopper = batches[MUJOCO_TASK][MUJOCO_TASK]
            dt = hf_decision_transformer(sizes["decider_width"], sizes["n_layers"], sizes["decider_heads"], context,
                                         hopper["observations"]["state_tokens"].shape[-2], 3)
            loss = hf_dt_loss(dt, hopper)
            flops = step_flops(loss)
            one = optimiser_step(dt, loss)
            seconds = time_interleaved({"dt": one}, steps)["dt"]
            rows.append({"preset": preset, "batch": MUJOCO_TASK, "config": "transformers DecisionTransformerModel, fp32",
                         "precision": "fp32", "seconds_per_step": seconds, "speedup": None,
                         "gflop_per_step": flops / 1e9, "flop_per_s": flops / seconds,
                         "peak_share": flops / seconds / peaks["fp32"], "matmul_share": matmul_share(profile_step(one))})
    return rows


def format_step_table(rows: list[dict[str, Any]]) -> str:
    lines = ["| preset | batch | step | s/step | x former default | GFLOP/step | GFLOP/s | % of its precision's peak | matmul share |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        speedup = "-" if r["speedup"] is None else f"{r['speedup']:.2f}"
        lines.append(f"| {r['preset']} | {r['batch']} | {r['config']} | {r['seconds_per_step']:.3f} | {speedup} | "
                     f"{r['gflop_per_step']:.1f} | {r['flop_per_s'] / 1e9:.1f} | {100 * r['peak_share']:.1f} | "
                     f"{100 * r['matmul_share']:.0f}% |")
    return "\n".join(lines)


def variant_table(width: int, layers: int, heads: int, context: int, batch_size: int, steps: int) -> list[dict[str, Any]]:
    """Every variant and baseline on Hopper windows at one size (fp32), then one 3-task model on
    each task's single-task batches and on mixed batches."""
    tables = load_tables(MIXED_TASKS)
    tokenizer, batches = load_batches(tables, context, batch_size)
    mixed = WindowCollator(tokenizer)(WindowSampler(tables, context, batch_size, mixed=True, seed=0).batch(0))
    single = batches[MUJOCO_TASK]
    n_state = single[MUJOCO_TASK]["observations"]["state_tokens"].shape[-2]
    sizes = dict(perceiver_width=width, decider_width=width, n_layers=layers, perceiver_heads=heads,
                 decider_heads=heads, context_length=context, dropout=0.1)
    rows = []

    def measure(name: str, model: torch.nn.Module, loss: Callable[[], torch.Tensor], tokens: int | None) -> None:
        flops = step_flops(loss)
        seconds = time_interleaved({name: optimiser_step(model, loss)}, steps)[name]
        rows.append({"model": name, "params": sum(p.numel() for p in model.parameters()),
                     "samples_per_s": batch_size / seconds, "tokens_per_s": None if tokens is None else tokens / seconds,
                     "flops_per_sample": flops / batch_size, "flop_per_s": flops / seconds})

    hf = hf_decision_transformer(width, layers, heads, context, n_state, 3)
    measure("transformers DecisionTransformerModel", hf, hf_dt_loss(hf, single[MUJOCO_TASK]), batch_size * 3 * context)
    for variant in VARIANTS:
        model = build_model([MUJOCO_TASK], preset="tiny", tokenizer=tokenizer, variant=variant, **sizes)
        record, n_perceived = VARIANT_RECORDS[variant], n_state + 1
        deciding = {"perceive_then_decide": 3, "stacked_window": 0, "one_sequence": 2 + n_perceived}[record.sequence]
        tokens = (n_perceived * record.perceiving_blocks + deciding) * context * batch_size
        measure(f"generalist {variant}", model, lambda m=model: m(single).loss, tokens)
    # Multi-task: one model over three tasks, fed single-task micro-batches (the default) or mixed ones.
    multi = build_model(list(MIXED_TASKS), preset="tiny", tokenizer=tokenizer, variant="pdit", **sizes)
    for task in MIXED_TASKS:
        measure(f"generalist pdit, 3-task model, {task} batch", multi, lambda b=batches[task]: multi(b).loss, None)
    measure("generalist pdit, 3-task model, mixed batch", multi, lambda: multi(mixed).loss, None)
    return rows


def format_variant_table(rows: list[dict[str, Any]], peak: float) -> str:
    reference = rows[0]
    lines = ["| model | params | samples/s | x DT | tokens/s | MFLOP/sample | GFLOP/s | % of fp32 matmul peak |",
             "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        tokens = "-" if row["tokens_per_s"] is None else f"{row['tokens_per_s']:.0f}"
        lines.append(f"| {row['model']} | {row['params'] / 1e6:.2f}M | {row['samples_per_s']:.0f} | "
                     f"{row['samples_per_s'] / reference['samples_per_s']:.2f} | {tokens} | "
                     f"{row['flops_per_sample'] / 1e6:.1f} | {row['flop_per_s'] / 1e9:.2f} | "
                     f"{100 * row['flop_per_s'] / peak:.1f} |")
    return "\n".join(lines)


def print_variant_table(args: argparse.Namespace, peak: float) -> int:
    rows = variant_table(args.width, args.layers, args.heads, args.context, args.batch_size, args.steps)
    print(f"width {args.width}, {args.layers} layers, {args.heads} head(s), K={args.context}, batch {args.batch_size}, fp32")
    print(format_variant_table(rows, peak))
    single_task, mixed = rows[-4:-1], rows[-1]
    seconds_per_sample = sum(1 / r["samples_per_s"] for r in single_task) / len(single_task)
    hopper_alone = next(r for r in rows if r["model"] == "generalist pdit")
    hopper_in_mixture = next(r for r in single_task if MUJOCO_TASK in r["model"])
    print(f"3-task model on Hopper batches vs the Hopper-only model, time per sample: "
          f"{hopper_alone['samples_per_s'] / hopper_in_mixture['samples_per_s']:.2f}x")
    print(f"mixed batches vs single-task micro-batches (equal task weights), time per sample: "
          f"{1 / mixed['samples_per_s'] / seconds_per_sample:.2f}x")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="generalist benchmark training", description=__doc__.split("\n\n")[0])
    parser.add_argument("--presets", nargs="+", default=["small", "paper"], choices=sorted(PRESETS))
    parser.add_argument("--task", dest="tasks", nargs="+", default=list(MIXED_TASKS), choices=MIXED_TASKS)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--steps", type=int, default=3, help="timed optimiser steps per configuration")
    parser.add_argument("--out", help="also write the rows as JSON here")
    parser.add_argument("--profiles", action="store_true", help="print each configuration's top ops (torch.profiler)")
    parser.add_argument("--variants", action="store_true",
                        help="the variant table instead: every PDiT variant and baseline on Hopper windows")
    parser.add_argument("--width", type=int, default=128, help="--variants: model width")
    parser.add_argument("--layers", type=int, default=3, help="--variants: layers")
    parser.add_argument("--heads", type=int, default=1, help="--variants: heads (DT's MuJoCo setting is one)")
    parser.add_argument("--context", type=int, default=20, help="--variants: K")
    parser.add_argument("--data-home", default=None, help="GENERALIST_HOME to read (and if needed collect) data in")
    args = parser.parse_args(argv)
    if args.data_home:
        os.environ["GENERALIST_HOME"] = args.data_home
    elif "GENERALIST_HOME" not in os.environ:
        os.environ["GENERALIST_HOME"] = os.path.join(tempfile.gettempdir(), "generalist-benchmark")
    torch.manual_seed(0)
    native = native_bf16("cpu")
    # emulated bf16 runs near 1 GFLOP/s: a 512^2 product once shows it without a minutes-long wait
    peaks = {"fp32": matmul_peak(torch.float32),
             "bf16": matmul_peak(torch.bfloat16) if native else matmul_peak(torch.bfloat16, size=512, repeats=1)}
    print(f"{torch.get_num_threads()} threads; matmul peak: fp32 {peaks['fp32'] / 1e9:.0f} GFLOP/s, "
          f"bf16 {peaks['bf16'] / 1e9:.0f} GFLOP/s ({peaks['bf16'] / peaks['fp32']:.2g}x)")
    configs = STEP_CONFIGS if native else tuple(c for c in STEP_CONFIGS if c[1] == "fp32")
    if not native:
        print("this CPU has no bf16 matrix units (neither AMX nor AVX-512 bf16): torch emulates bf16, so its steps are "
              "not timed, and training's `auto` precision is fp32 here")
    if args.variants:
        return print_variant_table(args, peaks["fp32"])
    rows = step_table(args.presets, tuple(args.tasks), args.batch_size, args.steps, peaks, args.profiles, configs)
    print(format_step_table(rows))
    if args.out:
        Path(args.out).write_text(json.dumps({"peaks": peaks, "threads": torch.get_num_threads(), "rows": rows}, indent=1))
    return 0
