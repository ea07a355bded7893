"""Batched, stateless action selection over N environments of one task, with the perceiver cache.

`act(model, task, observations, state, rewards)` takes one raw observation per environment (the
batched dicts of docs/architecture.md) and the `RolloutState` of the last K steps, and returns one
action per environment and the next state. Every environment is at its own point of its own
episode: its own timestep, return-to-go and history; `reset` starts new episodes for some of them.
`ModelPolicy` is this engine behind the project's one policy interface (`generalist.policy.Policy`),
and `Agent` that policy for one environment.

Return-to-go: it starts at the target return and every reward received is subtracted from it, raw
(the model divides by the task's return scale). The reward passed to `act` is the one the previous
action earned, so it is ignored for an environment that has just been reset: with gymnasium's
same-step autoreset (the mode `generalist.envs.make_vec_env` uses) the step that ends an episode
returns the first observation of the next one, and its reward belongs to the episode that ended.
In that mode every action sent to `step` is really taken, so no step has to be masked out.

The perceiver cache (docs/evaluation.md, "The rollout engine"): in every variant except `no_decider` and `gato`, a
timestep's perception (every layer's integration token through its map W_l) depends on its own observation only,
so the state keeps the perception of the last K observations, only the newest one is perceived,
and the decider runs over the window. `use_cache=False` keeps the tokenized observations instead
and recomputes the whole window through `model.forward`, the only way for the two variants that
perceive the window as one sequence, and the reference the cache is tested against.

The window is left-padded (`mask` False) until an environment has K steps of history, the same
layout as training windows at an episode start; padded slots hold finite filler (never read,
since the attention mask hides them, but NaN filler would still poison a masked matmul).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from .checks import finite_rewards
from .model_inputs import action_bounds
from .modeling_pdit import PDiTForMultiTask
from .policy import batch_of_one
from .precision import autocast, check_precision
from .tasks import ActionSpec, get_task
from .tokenization import trim_unused_words


@dataclasses.dataclass(frozen=True)
class RolloutState:
    """The last K steps of N environments, oldest first; every tensor has leading dims [N, K].

    perception: the cached perception [N, K, L', Dd] (`use_cache`), else None.
    observations: the tokenized observations `{key: [N, K, ...]}` (without the cache), else None.
    actions: the actions taken, int64 [N, K] or float32 [N, K, A].
    returns_to_go / timesteps / mask: the window [N, K] of what each observation was conditioned
        on, its episode step, and True on real (not padded) steps.
    current_return_to_go: [N] one value per environment, not a window: the target right after
        `reset`, afterwards what the newest observation was conditioned on (the next reward is
        subtracted from it).
    steps: [N] actions taken in each environment's current episode.
    use_cache: which of the two paths (see the module docstring) this state belongs to.
    precision: `fp32` or `bf16` (generalist.precision): the maths of every model call; a cached
        and a recomputed rollout choose the same actions within one precision.
    """

    perception: Tensor | None
    observations: dict[str, Tensor] | None
    actions: Tensor
    returns_to_go: Tensor
    timesteps: Tensor
    mask: Tensor
    current_return_to_go: Tensor
    steps: Tensor
    use_cache: bool
    precision: str = "fp32"

    @property
    def num_envs(self) -> int:
        return self.mask.shape[0]


def _device(model: PDiTForMultiTask) -> torch.device:
    return next(model.parameters()).device


def _action_filler(action: ActionSpec, shape: tuple[int, ...], device: torch.device) -> Tensor:
    """Actions for slots not yet taken: id 0, or the middle of the box (always inside the bounds)."""
    if action.kind == "discrete":
        return torch.zeros(shape, dtype=torch.int64, device=device)
    low, high = action_bounds(action, device)
    return ((low + high) / 2).expand(shape + (action.dim,)).clone()


def initial_state(model: PDiTForMultiTask, task: str, num_envs: int, target_return: float | Sequence[float],
                  use_cache: bool = True, precision: str = "fp32") -> RolloutState:
    """An empty history for `num_envs` environments about to start an episode.

    `use_cache=True` on a variant that cannot cache (`no_decider`, `gato`) is an error rather than
    a silent fallback, so a benchmark never reports the uncached path as the cached one.
    """
    if use_cache and not model.supports_perception_cache:
        raise ValueError(f"variant {model.config.variant!r} cannot cache perception; use use_cache=False")
    check_precision(precision)  # here, not at the first act()
    device, K = _device(model), model.config.context_length
    return RolloutState(
        perception=None,
        observations=None,
        actions=_action_filler(model.task_entry(task).action, (num_envs, K), device),
        returns_to_go=torch.zeros(num_envs, K, device=device),
        timesteps=torch.zeros(num_envs, K, dtype=torch.int64, device=device),
        mask=torch.zeros(num_envs, K, dtype=torch.bool, device=device),
        current_return_to_go=_per_env(target_return, num_envs, device),
        steps=torch.zeros(num_envs, dtype=torch.int64, device=device),
        use_cache=use_cache,
        precision=precision,
    )


def _per_env(values: float | Sequence[float] | np.ndarray | Tensor, n: int, device: torch.device) -> Tensor:
    out = torch.as_tensor(np.asarray(values, dtype=np.float32), device=device)
    return out.expand(n).clone() if out.ndim == 0 else out


def _env_mask(env_indices: Sequence[int] | np.ndarray | Tensor, n: int, device: torch.device) -> Tensor:
    """A bool [N] mask from indices or from a bool mask."""
    index = torch.as_tensor(np.asarray(env_indices), device=device)
    if index.dtype == torch.bool:
        return index
    mask = torch.zeros(n, dtype=torch.bool, device=device)
    mask[index.long()] = True
    return mask


def reset(state: RolloutState, env_indices: Sequence[int] | np.ndarray | Tensor,
          target_return: float | Sequence[float]) -> RolloutState:
    """Forget the history of the environments `env_indices` (indices or a bool mask [N]), whose
    next observation starts an episode conditioned on `target_return` (one value, or one per
    selected environment)."""
    selected = _env_mask(env_indices, state.num_envs, state.mask.device)
    current = state.current_return_to_go.clone()
    current[selected] = _per_env(target_return, int(selected.sum()), state.mask.device)
    return dataclasses.replace(
        state,
        mask=state.mask & ~selected[:, None],
        current_return_to_go=current,
        steps=state.steps.masked_fill(selected, 0),
    )


def _push(window: Tensor | None, new: Tensor, K: int) -> Tensor:
    """Append one step `new` [N, ...] to the window [N, K, ...] and drop the oldest; a missing
    window is created zero-filled (finite filler for the padded slots)."""
    if window is None:
        window = new.new_zeros((new.shape[0], K) + new.shape[1:])
    return torch.cat([window[:, 1:], new[:, None]], dim=1)


def _choose(logits_or_actions: Tensor, discrete: bool, temperature: float, generator: torch.Generator | None) -> Tensor:
    if not discrete:
        if temperature > 0:
            raise ValueError("continuous heads predict one action (MSE), there is nothing to sample: use temperature=0")
        return logits_or_actions.float()
    if temperature <= 0:
        return logits_or_actions.argmax(dim=-1)
    probs = torch.softmax(logits_or_actions.float() / temperature, dim=-1)
    return torch.multinomial(probs, 1, generator=generator).squeeze(-1)


def act(model: PDiTForMultiTask, task: str, observations: Mapping[str, Any], state: RolloutState,
        rewards: np.ndarray | Sequence[float] | Tensor | None = None, temperature: float = 0.0,
        generator: torch.Generator | None = None) -> tuple[np.ndarray, RolloutState]:
    """One action per environment for the newest raw `observations` (leading dim N).

    `rewards` [N] are what the previous actions earned (None on the first call); they are
    subtracted from each environment's return-to-go except where `reset` was just called.
    `temperature` 0 is greedy; above 0, discrete actions are sampled from softmax(logits / T)
    with `generator`. Returns int64 [N] ids or float32 [N, A] actions inside the task's bounds,
    as numpy arrays ready for a gymnasium vector env.
    """
    if model.training:
        raise ValueError("act() needs the model in eval mode (dropout would perturb every action): call model.eval()")
    if model.tokenizer is None:
        raise ValueError("the model has no tokenizer attached (load it with from_pretrained or build_model)")
    action = model.task_entry(task).action
    K = model.config.context_length
    device = state.mask.device
    with torch.no_grad(), autocast(state.precision, device):
        tokens = {k: v.to(device) for k, v in model.tokenizer.tokenize(task, observations).items()}
        current = state.current_return_to_go
        if rewards is not None:
            received = torch.as_tensor(finite_rewards(rewards), device=device)
            current = torch.where(state.steps > 0, current - received, current)
        n = state.num_envs
        window = dict(
            actions=_push(state.actions, _action_filler(action, (n,), device), K),
            returns_to_go=_push(state.returns_to_go, current, K),
            timesteps=_push(state.timesteps, state.steps, K),
            attention_mask=_push(state.mask, torch.ones(n, dtype=torch.bool, device=device), K),
        )
        perception = observations_window = None
        if state.use_cache:
            new = model.perceive(task, trim_unused_words({k: v[:, None] for k, v in tokens.items()}))[:, 0]
            perception = _push(state.perception, new, K)
            predictions = model.predict_from_perception(task, perception, **window)
        else:
            previous = state.observations or {}
            observations_window = {k: _push(previous.get(k), v, K) for k, v in tokens.items()}
            batch = {task: {"observations": observations_window, **window}}
            predictions = model(batch, return_loss=False).predictions[task]
        chosen = _choose(predictions[:, -1], action.kind == "discrete", temperature, generator)
        if action.kind == "continuous":  # tanh squashing bounds them already; this guards float rounding
            chosen = torch.clamp(chosen, *action_bounds(action, device))
        window["actions"][:, -1] = chosen
    next_state = RolloutState(
        perception=perception,
        observations=observations_window,
        actions=window["actions"],
        returns_to_go=window["returns_to_go"],
        timesteps=window["timesteps"],
        mask=window["attention_mask"],
        current_return_to_go=current,
        steps=state.steps + 1,
        use_cache=state.use_cache,
        precision=state.precision,
    )
    return chosen.cpu().numpy(), next_state


def set_last_actions(state: RolloutState, actions: np.ndarray | Sequence[Any] | Tensor) -> RolloutState:
    """Record `actions` [N] instead of the ones `act` just chose, as the actions actually taken
    (teacher forcing on a dataset's actions, or an exploration policy's)."""
    taken = torch.as_tensor(np.asarray(actions), device=state.actions.device).to(state.actions.dtype)
    window = state.actions.clone()
    window[:, -1] = taken
    return dataclasses.replace(state, actions=window)


class ModelPolicy:
    """A model behind the `generalist.policy.Policy` interface, over N environments of one task
    (perceiver cache where the variant allows); the harness's policy for a checkpoint.

    `temperature` above 0 samples discrete actions with a generator seeded `seed` (None: torch's
    global generator).
    """

    def __init__(self, model: PDiTForMultiTask, task: str, num_envs: int, use_cache: bool | None = None,
                 temperature: float = 0.0, seed: int | None = 0, precision: str = "fp32") -> None:
        self.model, self.task, self.temperature = model, task, temperature
        use_cache = model.supports_perception_cache if use_cache is None else use_cache
        self.state = initial_state(model, task, num_envs, 0.0, use_cache, precision)
        device = self.state.mask.device
        self.generator = torch.Generator(device).manual_seed(seed) if temperature > 0 and seed is not None else None

    def reset(self, envs: np.ndarray, targets: Sequence[float | None], seeds: Sequence[int | None]) -> None:
        self.state = reset(self.state, envs, list(targets))

    def act(self, observations: Mapping[str, Any], rewards: np.ndarray | None) -> np.ndarray:
        actions, self.state = act(self.model, self.task, observations, self.state, rewards,
                                  self.temperature, self.generator)
        return actions


class Agent:
    """`ModelPolicy` for one (non-vector) environment: the batch-of-one case of the policy interface.

    Usage: `agent.reset()` at each episode start, then `action = agent.act(obs, reward)` with the
    reward of the previous step (None or any finite number on the first step: it is ignored there).
    """

    def __init__(self, model: PDiTForMultiTask, task: str, target_return: float | None = None,
                 use_cache: bool | None = None, temperature: float = 0.0, seed: int | None = None) -> None:
        self.model, self.task, self.temperature = model, task, temperature
        self.use_cache = model.supports_perception_cache if use_cache is None else use_cache
        self.target_return = get_task(task).evaluation.target_returns[0] if target_return is None else target_return
        self.policy = ModelPolicy(model, task, 1, self.use_cache, temperature, seed)
        self.reset()

    @property
    def state(self) -> RolloutState:
        return self.policy.state

    def reset(self, target_return: float | None = None) -> None:
        """Start a new episode (conditioned on `target_return`, default the agent's target)."""
        target = self.target_return if target_return is None else target_return
        self.policy.reset(np.ones(1, dtype=bool), [target], [None])

    def act(self, observation: Mapping[str, Any], reward: float | None = None) -> Any:
        """The action for `observation`: an int (discrete) or a float32 array [A] (continuous)."""
        actions = self.policy.act(batch_of_one(observation), None if reward is None else [reward])
        return actions[0].item() if actions.ndim == 1 else actions[0]
