"""The PDiT model: every variant and layout on real observations of all three domains."""
from __future__ import annotations

import copy
import json

import pytest
import torch
from minigrid.core.constants import OBJECT_TO_IDX
from transformers import AutoConfig, AutoModel

from generalist import PDiTConfig, PDiTForMultiTask
from generalist.configuration_pdit import LAYOUTS, VARIANT_RECORDS, VARIANTS
from generalist.factory import build_model
from generalist.tokenization import GRID_CHANNEL_SIZES, UnifiedTokenizer

from conftest import DOMAIN_TASKS, make_tokenizer, mixed_batch, task_batch

K = 4
CACHEABLE_VARIANTS = [name for name, record in VARIANT_RECORDS.items() if record.cacheable]


def tiny(tokenizer, variant="pdit", **overrides) -> PDiTForMultiTask:
    overrides.setdefault("context_length", K)
    return build_model(list(DOMAIN_TASKS), preset="tiny", tokenizer=tokenizer, variant=variant, **overrides).eval()


def clone(batch: dict) -> dict:
    return copy.deepcopy(batch)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("variant", VARIANTS)
def test_forward_backward_mixed_batch(tokenizer, variant, layout):
    model = tiny(tokenizer, variant, layout=layout).train()
    batch = mixed_batch(tokenizer, b=2, K=K)
    out = model(batch)
    assert set(out.predictions) == set(DOMAIN_TASKS)
    assert out.predictions["babyai/goto-redball"].shape == (2, K, 7)
    assert out.predictions["atari/pong"].shape == (2, K, 6)
    hopper = out.predictions["mujoco/hopper"]
    assert hopper.shape == (2, K, 3) and hopper.abs().max() <= 1.0  # inside hopper's bounds [-1, 1]
    assert torch.isfinite(out.loss) and set(out.task_losses) == set(DOMAIN_TASKS)
    out.loss.backward()
    unused = {n.split(".")[0] + "." + n.split(".")[1] for n, p in model.named_parameters() if p.grad is None}
    if variant == "no_dense" and layout == "obs":
        # Every slot is refilled at every layer and only the last layer is read, so the first
        # L-1 deciding blocks (and their W_l) cannot influence the action: the maths, documented.
        # W_1 runs in perception, stacked with the maps that are read, so its gradient is zero.
        assert unused == {"decider.0"}
        assert not model.integration_maps[0].weight.grad.any()
    else:
        assert not unused, f"parameters that get no gradient (would break DDP): {unused}"


@pytest.mark.parametrize("variant", VARIANTS)
def test_causality_no_peeking_at_future_timesteps(tokenizer, variant):
    model = tiny(tokenizer, variant)
    batch = mixed_batch(tokenizer, b=2, K=K)
    reference = model(batch, return_loss=False).predictions
    for k in range(K - 1):
        changed = clone(batch)
        for sub in changed.values():
            for value in sub["observations"].values():
                future = value[:, k + 1:]
                future.copy_(future.flip(0) if value.dtype == torch.bool else torch.roll(future, 1, dims=0) + (
                    0 if not value.is_floating_point() else 0.5))
            sub["returns_to_go"][:, k + 1:] += 7.0
            acts = sub["actions"]
            acts[:, k:] = (acts[:, k:] + 1) % 3 if not acts.is_floating_point() else -acts[:, k:]
        predictions = model(changed, return_loss=False).predictions
        for task in DOMAIN_TASKS:
            torch.testing.assert_close(predictions[task][:, : k + 1], reference[task][:, : k + 1],
                                       msg=f"{variant}: {task} at timestep <= {k} saw the future")
        assert any(not torch.allclose(predictions[t][:, k + 1:], reference[t][:, k + 1:]) for t in DOMAIN_TASKS)


def _capture_inputs(modules) -> list:
    captured = []
    for module in modules:
        module.register_forward_hook(lambda m, args, out: captured.append((args[0].detach(), out[0].detach())))
    return captured


@pytest.mark.parametrize("carry", ["refill", "reinject"])
@pytest.mark.parametrize("layout", ["rtg-obs-act", "obs"])
@pytest.mark.parametrize("variant", [name for name, record in VARIANT_RECORDS.items() if record.interleaved])
def test_decider_slots_refilled_from_the_same_layer(tokenizer, variant, layout, carry):
    """What `interleaved` means: every deciding layer's observation slots come from W_l and the
    same layer's perceiver."""
    model = tiny(tokenizer, variant, layout=layout, carry=carry, n_layers=3)
    sub = task_batch(tokenizer, "atari/pong", b=2, K=K)
    perceived = _capture_inputs(model.perceiver)
    decided = _capture_inputs(model.decider)
    model({"atari/pong": sub}, return_loss=False)
    time = model.timestep_embedding(sub["timesteps"])
    n_slots = {"rtg-obs-act": 3, "obs": 1}[layout]
    obs_slot = {"rtg-obs-act": 1, "obs": 0}[layout]
    layer0_inputs = decided[0][0].view(2, K, n_slots, -1)
    for layer in range(3):
        z_l = perceived[layer][1][:, 0].view(2, K, -1)  # the integration token after perceiving block l
        expected = model.integration_maps[layer](z_l) + time
        y_in = decided[layer][0].view(2, K, n_slots, -1)
        torch.testing.assert_close(y_in[:, :, obs_slot], expected)
        if layer > 0:  # would fail if the observation slots came from layer l-1's perceiver
            wrong = model.integration_maps[layer](perceived[layer - 1][1][:, 0].view(2, K, -1)) + time
            assert not torch.allclose(y_in[:, :, obs_slot], wrong, atol=1e-4)
            for slot in set(range(n_slots)) - {obs_slot}:
                carried = decided[layer - 1][1].view(2, K, n_slots, -1)[:, :, slot]
                torch.testing.assert_close(y_in[:, :, slot], carried if carry == "refill" else layer0_inputs[:, :, slot])


@pytest.mark.parametrize("variant", [name for name, record in VARIANT_RECORDS.items()
                                     if record.sequence == "perceive_then_decide"])
def test_readout_reads_the_deciding_layers_the_record_says(tokenizer, variant):
    """What `dense_readout` means: the readout sees [y_1; ...; y_L] at the obs slot, else y_L."""
    model = tiny(tokenizer, variant, layout="obs", n_layers=3)  # obs layout: one slot per timestep
    sub = task_batch(tokenizer, "atari/pong", b=2, K=K)
    decided = _capture_inputs(model.decider)
    read = []
    model.readout.register_forward_hook(lambda m, args, out: read.append(args[0].detach()))
    model({"atari/pong": sub}, return_loss=False)
    layers = [out.view(2, K, -1) for _, out in decided]
    expected = torch.cat(layers, dim=-1) if VARIANT_RECORDS[variant].dense_readout else layers[-1]
    torch.testing.assert_close(read[0], expected)


def test_perceiver_is_shared_across_timesteps(tokenizer):
    model = tiny(tokenizer, "pdit")
    sub = task_batch(tokenizer, "babyai/goto-redball", b=1, K=K, pad_first=0)
    obs = {k: v.clone() for k, v in sub["observations"].items()}
    for value in obs.values():
        value[:, 2] = value[:, 0]  # timestep 2 sees the very observation of timestep 0
    perception = model.perceive("babyai/goto-redball", obs)
    assert perception.shape == (1, K, model.config.n_layers, model.config.decider_width)  # after W_l
    torch.testing.assert_close(perception[:, 2], perception[:, 0])
    n_perceiver = sum(p.numel() for p in model.perceiver.parameters())
    longer = tiny(tokenizer, "pdit", context_length=2 * K)
    assert sum(p.numel() for p in longer.perceiver.parameters()) == n_perceiver  # no per-timestep weights


@pytest.mark.parametrize("variant", ["pdit", "dt"])
def test_onehot_grid_tokens_map_each_channels_one_hot_plane_linearly(tmp_path, variant):
    """In onehot mode a channel's token is W_c @ one_hot(plane_c): an id is a category, and where
    it lies matters; the embedding survives a save/load round trip."""
    task = "babyai/goto-redball"
    tokenizer = make_tokenizer((task,), grid_mode="onehot")
    model = build_model([task], preset="tiny", tokenizer=tokenizer, variant=variant, context_length=K).eval()
    sub = task_batch(tokenizer, task, b=2, K=K)
    embedding = model.observation_embedding if variant == "pdit" else model.flat_encoder.tokens
    grid = embedding.observation_tokens(model.task_entry(task), sub["observations"])[0][0]
    assert grid.shape == (2, K, 3, model.config.perceiver_width)
    cells, weight, start = sub["observations"]["cells"], embedding.cell_values.weight, 0
    for c, size in enumerate(GRID_CHANNEL_SIZES):
        one_hot = torch.nn.functional.one_hot(cells[..., c], size).flatten(-2).float()  # [b, K, 49 * size]
        rows = weight[start:start + one_hot.shape[-1]]
        torch.testing.assert_close(grid[..., c, :], one_hot @ rows)
        start += one_hot.shape[-1]
    assert start == weight.shape[0]
    model.save_pretrained(tmp_path / "ckpt")
    loaded = AutoModel.from_pretrained(tmp_path / "ckpt").eval()
    assert loaded.tokenizer.grid_mode == "onehot"
    ours, theirs = model({task: sub}, return_loss=False), loaded({task: sub}, return_loss=False)
    assert torch.equal(ours.predictions[task], theirs.predictions[task])


@pytest.mark.parametrize("variant", ["pdit", "dt"])
def test_joint_grid_token_sums_one_embedding_per_cell_and_its_whole_code(tmp_path, variant):
    """In joint mode the view is one token, the sum over cells of one row per (cell, object,
    colour, state): the same object in another colour is another row (type and colour are bound
    before the perceiver pools), and a save/load round trip keeps it."""
    task = "babyai/goto-redball"
    tokenizer = make_tokenizer((task,), grid_mode="joint")
    assert tokenizer.token_spec(task)["n_grid_tokens"] == 1
    model = build_model([task], preset="tiny", tokenizer=tokenizer, variant=variant, context_length=K).eval()
    sub = task_batch(tokenizer, task, b=2, K=K)
    embedding = model.observation_embedding if variant == "pdit" else model.flat_encoder.tokens
    tokens = lambda obs: embedding.observation_tokens(model.task_entry(task), obs)[0][0]  # noqa: E731
    grid = tokens(sub["observations"])
    assert grid.shape == (2, K, 1, model.config.perceiver_width)
    cells, weight = sub["observations"]["cells"], embedding.cell_values.weight
    n_object, n_color, n_state = GRID_CHANNEL_SIZES
    codes = (cells[..., 0] * n_color + cells[..., 1]) * n_state + cells[..., 2]  # [b, K, 49]
    one_hot = torch.nn.functional.one_hot(codes, n_object * n_color * n_state).flatten(-2).float()
    assert one_hot.shape[-1] == weight.shape[0]
    torch.testing.assert_close(grid[..., 0, :], one_hot @ weight)
    b, k, i = (int(x) for x in torch.nonzero(cells[..., 0] == OBJECT_TO_IDX["ball"])[0])  # a ball in view
    ball, colour, state = cells[b, k, i].tolist()
    other = 0 if colour else 1
    recoloured = clone(sub["observations"])
    recoloured["cells"][b, k, i, 1] = other  # the same ball in another colour: another row
    cell_rows = i * n_object * n_color * n_state
    was, now = ((ball * n_color + c) * n_state + state for c in (colour, other))
    torch.testing.assert_close(tokens(recoloured)[b, k, 0] - grid[b, k, 0],
                               weight[cell_rows + now] - weight[cell_rows + was])
    model.save_pretrained(tmp_path / "ckpt")
    loaded = AutoModel.from_pretrained(tmp_path / "ckpt").eval()
    assert loaded.tokenizer.grid_mode == "joint"
    ours, theirs = model({task: sub}, return_loss=False), loaded({task: sub}, return_loss=False)
    assert torch.equal(ours.predictions[task], theirs.predictions[task])


def test_a_state_token_of_several_entries_is_embedded_by_its_own_bodys_map():
    """One-entry MuJoCo tokens share a scalar map (their meaning is their per-task position's);
    a token of several entries mixes entries that mean different things per body, so each body
    has its own map: Walker2d's state changes nothing about HalfCheetah's tokens."""
    bodies = ("mujoco/halfcheetah", "mujoco/walker2d")
    for entries, keys in ((1, {"state1"}), (17, {"state_task0", "state_task1"})):
        tokenizer = make_tokenizer(bodies, entries_per_patch=entries)
        model = build_model(list(bodies), preset="tiny", tokenizer=tokenizer, variant="pdit", context_length=K)
        assert set(model.observation_embedding.value) == keys
    halfcheetah = task_batch(tokenizer, "mujoco/halfcheetah", b=1, K=K)["observations"]
    before = model.perceive("mujoco/halfcheetah", halfcheetah)
    torch.nn.init.normal_(model.observation_embedding.value["state_task1"].weight)
    torch.testing.assert_close(model.perceive("mujoco/halfcheetah", halfcheetah), before)


@pytest.mark.parametrize("variant", CACHEABLE_VARIANTS)
def test_perceive_then_decide_equals_forward(tokenizer, variant):
    model = tiny(tokenizer, variant)
    batch = mixed_batch(tokenizer, b=2, K=K)
    full = model(batch, return_loss=False).predictions
    for task, sub in batch.items():
        perception = model.perceive(task, sub["observations"])
        split = model.predict_from_perception(task, perception, actions=sub["actions"],
                                              returns_to_go=sub["returns_to_go"], timesteps=sub["timesteps"],
                                              attention_mask=sub["attention_mask"])
        torch.testing.assert_close(split, full[task])


@pytest.mark.parametrize("variant", VARIANTS)
def test_each_variant_builds_and_perceives_as_its_record_says(tokenizer, variant):
    """The record is the variant's whole definition: its modules follow it, and a `cacheable`
    variant's perception of timestep k depends on observation k alone (the rollout cache's premise;
    tests/test_rollout.py checks whole cached episodes against recomputation)."""
    record, model = VARIANT_RECORDS[variant], tiny(tokenizer, variant, n_layers=3)
    width = model.config.decider_width
    assert (model.perceiver is not None) == record.perceiving_blocks
    assert (model.decider is not None) == record.deciding_blocks
    assert (model.flat_encoder is not None) == (record.flat_encoder is not None)
    assert (model.window_position is not None) == (record.sequence == "stacked_window")
    assert len(model.integration_maps) == record.n_integration_maps(3)
    if record.deciding_blocks:
        assert model.readout[1].in_features == (3 * width if record.dense_readout else width)
    assert model.supports_perception_cache == record.cacheable
    sub = task_batch(tokenizer, "babyai/goto-redball", b=2, K=K, pad_first=0)
    if not record.cacheable:
        with pytest.raises(ValueError, match="cannot be cached"):
            model.perceive("babyai/goto-redball", sub["observations"])
        return
    perception = model.perceive("babyai/goto-redball", sub["observations"])
    assert perception.shape[2] == (3 if record.interleaved else 1)
    others = {key: value.clone() for key, value in sub["observations"].items()}
    for value in others.values():
        value[:, 1:] = value[:, :1]  # every timestep but the first now sees the first observation
    changed = model.perceive("babyai/goto-redball", others)
    torch.testing.assert_close(changed[:, 0], perception[:, 0])
    torch.testing.assert_close(changed[:, 1], changed[:, 0])


@pytest.mark.parametrize("gated", [False, True])
def test_observation_shortcut_adds_the_flat_map_to_every_layers_observation_slot(tokenizer, tmp_path, gated):
    """`observation_shortcut` (beyond the paper): every deciding layer's observation slot gets
    W_l z_l + V flat(E(o)) + time (with the gate, W_l z_l + tanh(g_l) V flat(E(o)) + time), with
    padded and trimmed mission words zeroed in flat(E(o)); the rollout's split path, the
    causality and a save/load round trip hold with it."""
    from generalist.tokenization import trim_unused_words

    task = "babyai/goto-redball"
    model = tiny(tokenizer, "pdit", layout="obs", n_layers=3, observation_shortcut=True,
                 observation_shortcut_gate=gated)
    gates = torch.ones(3)
    if gated:
        with torch.no_grad():
            model.observation_shortcut.gate.copy_(torch.tensor([0.3, -0.5, 1.2]))
        gates = torch.tanh(model.observation_shortcut.gate.detach())
    sub = task_batch(tokenizer, task, b=2, K=K, trim=False)
    sub["observations"] = trim_unused_words(sub["observations"])
    embedded = []
    model.observation_embedding.register_forward_hook(lambda m, args, out: embedded.append(out))
    perceived, decided = _capture_inputs(model.perceiver), _capture_inputs(model.decider)
    full = model({task: sub}, return_loss=False).predictions[task]
    tokens, valid = embedded[0]
    words = tokens[:, :, 1:] * valid[:, :, 1:, None]
    n_tokens = model.config.tasks[model.config.task_index(task)]["tokens"]
    n_tokens = n_tokens["n_grid_tokens"] + 1 + n_tokens["n_words"]
    flat = torch.nn.functional.pad(words, (0, 0, 0, n_tokens - words.shape[2])).flatten(-2)
    shortcut = model.observation_shortcut.linear[model.config.task_index(task)](flat)
    time = model.timestep_embedding(sub["timesteps"])
    for layer in range(3):
        z_l = perceived[layer][1][:, 0].view(2, K, -1)
        expected = model.integration_maps[layer](z_l) + gates[layer] * shortcut + time
        torch.testing.assert_close(decided[layer][0].view(2, K, -1), expected)
    perception = model.perceive(task, sub["observations"])
    split = model.predict_from_perception(task, perception, attention_mask=sub["attention_mask"],
                                          timesteps=sub["timesteps"])
    torch.testing.assert_close(split, full)
    later = clone(sub)
    direction = later["observations"]["direction"]
    direction[:, -1] = (direction[:, -1] + 1) % 4  # the last timestep's observation changes
    changed = model({task: later}, return_loss=False).predictions[task]
    torch.testing.assert_close(changed[:, :-1], full[:, :-1])
    assert not torch.allclose(changed[:, -1], full[:, -1])
    model.save_pretrained(tmp_path / "ckpt")
    loaded = AutoModel.from_pretrained(tmp_path / "ckpt").eval()
    assert loaded.config.observation_shortcut and loaded.config.observation_shortcut_gate == gated
    assert torch.equal(loaded({task: sub}, return_loss=False).predictions[task], full)


def test_observation_shortcut_gate_starts_closed_and_opens_by_its_own_gradient(tokenizer):
    """At initialisation the gated shortcut adds nothing and its map gets no gradient (the
    perceiver's path trains first); the gates themselves get one, so they can open."""
    task = "babyai/goto-redball"
    gated = tiny(tokenizer, "pdit", observation_shortcut=True, observation_shortcut_gate=True)
    plain = tiny(tokenizer, "pdit")
    plain.load_state_dict({k: v for k, v in gated.state_dict().items() if "observation_shortcut" not in k})
    sub = task_batch(tokenizer, task, b=2, K=K)
    torch.testing.assert_close(gated({task: sub}, return_loss=False).predictions[task],
                               plain({task: sub}, return_loss=False).predictions[task])
    n_layers = gated.config.n_layers
    assert torch.equal(gated.observation_shortcut.gate, torch.zeros(n_layers))
    gated({task: sub}).loss.backward()
    shortcut = gated.observation_shortcut
    assert torch.count_nonzero(shortcut.linear[gated.config.task_index(task)].weight.grad) == 0
    assert torch.count_nonzero(shortcut.gate.grad) == n_layers


@pytest.mark.parametrize("variant", ["dt", "no_perceiver", "no_decider", "gato"])
def test_observation_shortcut_needs_a_perceiving_variant(tokenizer, variant):
    with pytest.raises(ValueError, match=f"observation_shortcut.*{variant}"):
        tiny(tokenizer, variant, observation_shortcut=True)


def test_observation_shortcut_gate_needs_the_shortcut(tokenizer):
    with pytest.raises(ValueError, match="observation_shortcut_gate=True.*needs observation_shortcut=True"):
        tiny(tokenizer, "pdit", observation_shortcut_gate=True)


def test_action_change_weight_weighs_the_steps_whose_action_changes(tokenizer):
    """The keyframe weighting: a discrete task's loss is the cross-entropy averaged with weight w
    on each valid step whose action differs from the previous valid step in its window, 1 on the
    others (a window's first valid step included); continuous tasks keep their plain loss."""
    batch = mixed_batch(tokenizer, b=2, K=K)
    task = "atari/pong"
    batch[task]["actions"] = torch.tensor([[0, 3, 3, 2], [2, 2, 0, 0]])  # window 0's step 0 is padding
    plain = tiny(tokenizer)
    weighted = tiny(tokenizer, action_change_weight=5.0)
    weighted.load_state_dict(plain.state_dict())
    with torch.no_grad():
        base, out = plain(clone(batch)), weighted(clone(batch))
    logits = out.predictions[task]
    torch.testing.assert_close(logits, base.predictions[task])
    steps = torch.nn.functional.cross_entropy(logits.reshape(-1, 6), batch[task]["actions"].reshape(-1),
                                              reduction="none").view(2, K)
    # valid: window 0 steps 1-3 (step 1 starts it: weight 1; 3 -> 3 no change; 3 -> 2 a change),
    # window 1 steps 0-3 (2 -> 2 none, 2 -> 0 a change, 0 -> 0 none)
    weights = torch.tensor([[0.0, 1.0, 1.0, 5.0], [1.0, 1.0, 5.0, 1.0]])
    torch.testing.assert_close(out.task_losses[task], (weights * steps).sum() / weights.sum())
    assert not torch.allclose(out.task_losses[task], base.task_losses[task])
    torch.testing.assert_close(out.task_losses["mujoco/hopper"], base.task_losses["mujoco/hopper"])


def test_action_balance_divides_each_step_by_its_actions_count(tokenizer):
    """The rare-action weighting: each valid step of a discrete task also weighs n_a ** -beta,
    n_a the count of the micro-batch's valid steps with its action, on top of the keyframe weight;
    continuous tasks keep their plain loss."""
    batch = mixed_batch(tokenizer, b=2, K=K)
    task = "atari/pong"
    batch[task]["actions"] = torch.tensor([[0, 3, 3, 2], [2, 2, 0, 0]])  # window 0's step 0 is padding
    plain = tiny(tokenizer)
    balanced = tiny(tokenizer, action_change_weight=5.0, action_balance=0.5)
    balanced.load_state_dict(plain.state_dict())
    with torch.no_grad():
        base, out = plain(clone(batch)), balanced(clone(batch))
    logits = out.predictions[task]
    steps = torch.nn.functional.cross_entropy(logits.reshape(-1, 6), batch[task]["actions"].reshape(-1),
                                              reduction="none").view(2, K)
    # valid actions: 3 3 2 | 2 2 0 0, so action 0 is counted 2 times, 2 three times, 3 two times
    counts = torch.tensor([[1.0, 2.0, 2.0, 3.0], [3.0, 3.0, 2.0, 2.0]])
    change = torch.tensor([[0.0, 1.0, 1.0, 5.0], [1.0, 1.0, 5.0, 1.0]])
    weights = change * counts ** -0.5
    torch.testing.assert_close(out.task_losses[task], (weights * steps).sum() / weights.sum())
    assert not torch.allclose(out.task_losses[task], base.task_losses[task])
    torch.testing.assert_close(out.task_losses["mujoco/hopper"], base.task_losses["mujoco/hopper"])
    with pytest.raises(ValueError, match="action_balance"):
        tiny(tokenizer, action_balance=1.5)


def test_action_change_weight_needs_a_previous_step_in_the_window(tokenizer):
    with pytest.raises(ValueError, match="action_change_weight=5.0.*context_length=1"):
        tiny(tokenizer, action_change_weight=5.0, context_length=1)
    with pytest.raises(ValueError, match="action_change_weight"):
        tiny(tokenizer, action_change_weight=-1.0)


def test_config_refuses_a_per_task_layout(tokenizer):
    """One layout serves every task; a task entry asking for its own would otherwise be ignored."""
    tasks = tiny(tokenizer).config.tasks
    with pytest.raises(ValueError, match="sets a layout"):
        PDiTConfig(tasks=[{**tasks[0], "layout": "obs"}, *tasks[1:]])


def test_dense_connection_reads_every_layer(tokenizer):
    dense, last = tiny(tokenizer, "pdit", n_layers=3), tiny(tokenizer, "no_dense", n_layers=3)
    width = dense.config.decider_width
    assert dense.readout[1].in_features == 3 * width and last.readout[1].in_features == width


def test_attention_weights_on_request(tokenizer):
    model = tiny(tokenizer, "pdit")
    batch = {"babyai/goto-redball": task_batch(tokenizer, "babyai/goto-redball", b=2, K=K)}
    out = model(batch, output_attentions=True, return_loss=False)
    assert len(out.perceiver_attentions) == len(out.decider_attentions) == model.config.n_layers
    for weights in out.perceiver_attentions + out.decider_attentions:
        torch.testing.assert_close(weights.sum(-1), torch.ones(weights.shape[:-1]))
    decider = out.decider_attentions[0]
    assert torch.all(decider.triu(diagonal=1) == 0)  # causal
    plain = model(batch, return_loss=False).predictions["babyai/goto-redball"]
    torch.testing.assert_close(out.predictions["babyai/goto-redball"], plain)


@pytest.mark.parametrize("variant", ["pdit", "dt", "gato"])
def test_save_load_round_trip_through_automodel(tokenizer, tmp_path, variant):
    model = tiny(tokenizer, variant, task_embedding=True)
    model.save_pretrained(tmp_path / "ckpt")
    assert {"config.json", "model.safetensors", "tokenizer_config.json", "README.md"} <= {
        p.name for p in (tmp_path / "ckpt").iterdir()}
    assert isinstance(AutoConfig.from_pretrained(tmp_path / "ckpt"), PDiTConfig)
    loaded = AutoModel.from_pretrained(tmp_path / "ckpt").eval()
    assert isinstance(loaded, PDiTForMultiTask) and loaded.tokenizer is not None
    batch = mixed_batch(loaded.tokenizer, b=2, K=K)
    reference = mixed_batch(model.tokenizer, b=2, K=K)
    for task in DOMAIN_TASKS:
        for key, value in batch[task]["observations"].items():
            torch.testing.assert_close(value, reference[task]["observations"][key])  # statistics came back
    ours, theirs = model(reference, return_loss=False), loaded(batch, return_loss=False)
    for task in DOMAIN_TASKS:
        assert torch.equal(ours.predictions[task], theirs.predictions[task])


def test_checkpoints_with_the_former_action_dialect_still_load(tokenizer, tmp_path):
    """config.json once spelled the action space `kind`; it is now the task card's `type`
    (tasks.ActionSpec.to_dict), and a checkpoint written the old way loads and acts the same."""
    model = tiny(tokenizer)
    model.save_pretrained(tmp_path / "ckpt")
    config_path = tmp_path / "ckpt" / "config.json"
    saved = json.loads(config_path.read_text())
    assert all("type" in t["action"] and "kind" not in t["action"] for t in saved["tasks"])
    for task in saved["tasks"]:
        task["action"]["kind"] = task["action"].pop("type")
    config_path.write_text(json.dumps(saved))
    loaded = PDiTForMultiTask.from_pretrained(tmp_path / "ckpt").eval()
    assert [t.action for t in loaded.task_table] == [t.action for t in model.task_table]
    batch = mixed_batch(tokenizer, b=2, K=K)
    ours, theirs = model(batch, return_loss=False), loaded(batch, return_loss=False)
    for task in DOMAIN_TASKS:
        assert torch.equal(ours.predictions[task], theirs.predictions[task])


def test_statistics_missing_fails_loudly_on_save_and_load(tokenizer, tmp_path):
    model = tiny(tokenizer)
    model.tokenizer = UnifiedTokenizer.from_spec(list(DOMAIN_TASKS))  # no MuJoCo statistics fitted
    with pytest.raises(ValueError, match="mujoco/hopper"):
        model.save_pretrained(tmp_path / "refused")
    assert not (tmp_path / "refused").exists()  # atomic: nothing half-written is left behind
    model.tokenizer = tokenizer
    model.save_pretrained(tmp_path / "ckpt")
    config_path = tmp_path / "ckpt" / "tokenizer_config.json"
    saved = json.loads(config_path.read_text())
    del saved["normalization"]["mujoco/hopper"]
    config_path.write_text(json.dumps(saved))
    with pytest.raises(ValueError, match="mujoco/hopper"):
        PDiTForMultiTask.from_pretrained(tmp_path / "ckpt")


def test_load_rejects_a_tokenizer_that_does_not_match(tokenizer, tmp_path):
    model = tiny(tokenizer)
    model.tokenizer = UnifiedTokenizer.from_spec(list(DOMAIN_TASKS), patch_size=6)
    model.tokenizer.fit_normalization("mujoco/hopper", torch.randn(16, 11).numpy())
    model.save_pretrained(tmp_path / "ckpt")
    with pytest.raises(ValueError, match="atari/pong.*tokenized as"):
        PDiTForMultiTask.from_pretrained(tmp_path / "ckpt")


def test_bad_input_errors_name_task_and_field(tokenizer):
    model = tiny(tokenizer)
    good = mixed_batch(tokenizer, b=2, K=K)
    with pytest.raises(KeyError, match="atari/unknown"):
        model({"atari/unknown": good["atari/pong"]})
    cases = [
        ("atari/pong", lambda s: s["observations"].__setitem__("patches", s["observations"]["patches"][..., :10]),
         r"atari/pong.*'patches'.*shape"),
        ("babyai/goto-redball", lambda s: s["observations"].__setitem__("cells", s["observations"]["cells"].float()),
         r"babyai/goto-redball.*'cells'.*dtype"),
        ("atari/pong", lambda s: s["actions"].__setitem__((1, 0), 6), r"atari/pong.*'actions'.*outside \[0, 6\)"),
        ("mujoco/hopper", lambda s: s["actions"].__setitem__((1, 0, 0), 1.5), r"mujoco/hopper.*'actions'.*bounds"),
        ("mujoco/hopper", lambda s: s["observations"]["state_tokens"].__setitem__((1, 0, 0, 0), float("nan")),
         r"mujoco/hopper.*'state_tokens'.*NaN"),
        ("mujoco/hopper", lambda s: s.pop("returns_to_go"), r"mujoco/hopper.*'returns_to_go'"),
        ("atari/pong", lambda s: s.__setitem__("attention_mask", s["attention_mask"].long()), r"atari/pong.*'attention_mask'"),
    ]
    for task, corrupt, message in cases:
        batch = clone(good)
        corrupt(batch[task])
        with pytest.raises(ValueError, match=message):
            model(batch)


def test_padded_action_ids_are_not_checked(tokenizer):
    """Left padding may hold any filler action; only real timesteps are validated."""
    model = tiny(tokenizer)
    sub = task_batch(tokenizer, "atari/pong", b=2, K=K, pad_first=2)
    sub["actions"][0, :2] = -1
    model({"atari/pong": sub})


def test_config_rejects_bad_fields():
    with pytest.raises(ValueError, match="variant"):
        PDiTConfig(variant="nope")
    with pytest.raises(ValueError, match="divisible"):
        PDiTConfig(perceiver_width=30, perceiver_heads=4)
    with pytest.raises(ValueError, match="empty"):
        PDiTForMultiTask(PDiTConfig(tasks=[]))


@pytest.mark.parametrize("variant", ["pdit", "no_decider", "dt", "gato"])
def test_trimmed_mission_slots_give_the_same_predictions(tokenizer, variant):
    """The collator drops word slots no mission uses (tokenization.trim_unused_words); with
    missions of two lengths in one batch the key-padding mask must hide the shorter one's pads."""
    from generalist.tokenization import trim_unused_words

    model = tiny(tokenizer, variant)
    sub = task_batch(tokenizer, "babyai/goto-redball", b=2, K=K, trim=False)
    obs = sub["observations"]
    length = int(obs["mission_mask"][0, 0].sum())
    obs["mission"][1, :, length - 1] = 0  # row 1's mission is one word shorter
    obs["mission_mask"][1, :, length - 1] = False
    full = model({"babyai/goto-redball": sub}, return_loss=False).predictions["babyai/goto-redball"]
    trimmed_obs = trim_unused_words(obs)
    assert trimmed_obs["mission"].shape[-1] == length < obs["mission"].shape[-1]
    trimmed = model({"babyai/goto-redball": {**sub, "observations": trimmed_obs}},
                    return_loss=False).predictions["babyai/goto-redball"]
    torch.testing.assert_close(trimmed, full)


def test_bf16_autocast_trains_and_predicts_like_fp32(tokenizer):
    model = tiny(tokenizer).train()
    batch = mixed_batch(tokenizer, b=2, K=K)
    model.eval()
    reference = model(batch).predictions
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(batch)
    for task in DOMAIN_TASKS:
        assert out.predictions[task].dtype == torch.float32  # heads return fp32 under autocast
        assert not torch.equal(out.predictions[task], reference[task])  # bf16 maths really ran
        torch.testing.assert_close(out.predictions[task], reference[task], atol=0.05, rtol=0.05)
    model.train()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss = model(batch).loss
    loss.backward()
    assert torch.isfinite(loss) and all(p.grad.dtype == torch.float32 for p in model.parameters() if p.grad is not None)


def test_deciding_from_perception_needs_only_what_the_layout_reads(tokenizer):
    """The `obs` layout with window timesteps decides from the mask alone (the RL trunk's call);
    a layout that reads returns names the missing field instead of using made-up values."""
    sub = task_batch(tokenizer, "atari/pong", b=2, K=K)
    trunk_like = tiny(tokenizer, layout="obs", timestep_encoding="window")
    perception = trunk_like.perceive("atari/pong", sub["observations"])
    features = trunk_like.features_from_perception("atari/pong", perception, attention_mask=sub["attention_mask"])
    full = trunk_like.features_from_perception("atari/pong", perception, **{k: sub[k] for k in (
        "attention_mask", "actions", "returns_to_go", "timesteps")})
    torch.testing.assert_close(features, full)
    model = tiny(tokenizer)
    with pytest.raises(ValueError, match=r"atari/pong.*'returns_to_go', which was not given"):
        model.features_from_perception("atari/pong", model.perceive("atari/pong", sub["observations"]),
                                       attention_mask=sub["attention_mask"], actions=sub["actions"],
                                       timesteps=sub["timesteps"])


def test_labels_are_the_discrete_targets_and_ignore_index_takes_no_loss(tokenizer):
    """A sub-batch's `labels` (the counterfactual windows' targets) replace its actions as the
    cross-entropy's targets, steps labelled IGNORE_INDEX and padding take no loss, and the action
    inputs still feed the model: the predictions do not change with the labels."""
    from generalist.model_inputs import IGNORE_INDEX

    batch = mixed_batch(tokenizer, b=2, K=K)
    task = "atari/pong"
    batch[task]["actions"] = torch.tensor([[0, 3, 3, 2], [2, 2, 0, 0]])  # window 0's step 0 is padding
    model = tiny(tokenizer)
    labelled = clone(batch)
    labelled[task]["labels"] = torch.tensor([[5, 1, IGNORE_INDEX, 4], [IGNORE_INDEX, 0, 5, 0]])
    same = clone(batch)
    same[task]["labels"] = batch[task]["actions"].clone()
    with torch.no_grad():
        base, out, unchanged = model(clone(batch)), model(labelled), model(same)
    logits = out.predictions[task]
    torch.testing.assert_close(logits, base.predictions[task])
    steps = torch.nn.functional.cross_entropy(logits.reshape(-1, 6), labelled[task]["labels"].clamp(min=0).reshape(-1),
                                              reduction="none").view(2, K)
    counted = torch.tensor([[False, True, False, True], [False, True, True, True]])
    torch.testing.assert_close(out.task_losses[task], steps[counted].mean())
    torch.testing.assert_close(unchanged.task_losses[task], base.task_losses[task])
    ignored = clone(batch)
    ignored[task]["labels"] = torch.full((2, K), IGNORE_INDEX)
    loss = model(ignored).task_losses[task]
    assert loss.item() == 0.0 and loss.requires_grad


def test_bad_labels_are_refused_naming_the_task_and_field(tokenizer):
    batch = mixed_batch(tokenizer, b=2, K=K)
    model = tiny(tokenizer)
    batch["atari/pong"]["labels"] = torch.full((2, K), 6)
    with pytest.raises(ValueError, match="task 'atari/pong': field 'labels' holds 6; expected ids in \\[0, 6\\) or -100"):
        model(clone(batch))
    batch["atari/pong"].pop("labels")
    batch["mujoco/hopper"]["labels"] = torch.zeros(2, K, dtype=torch.long)
    with pytest.raises(ValueError, match="task 'mujoco/hopper': field 'labels' is for discrete tasks"):
        model(clone(batch))
