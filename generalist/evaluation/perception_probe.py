"""Whether a model's perception sees that a Breakout ball is in play: a linear probe on RAM labels.

The serve diagnostic (`serves.py`) found that the Breakout models press FIRE no more often without
a ball than with one. Either the perception does not encode the ball's absence, or the decision
does not use it. This asks the first question the way AtariARI does (Anand et al. 2019,
"Unsupervised State Representation Learning in Atari"): label frames from the emulator's RAM
(ball y is 0 while no ball is in play, `BreakoutController`'s table) and fit a linear classifier
on the frozen representation. Here the representation is each frame's perception as the decider
receives it (`PDiTForMultiTask.perceive`: the integration tokens of every layer, flattened), the
same features the harness's rollouts decide from.

The frames come from uniformly random games through the harness's episode loop (seeds from
`PROBE_SEED_BASE`, disjoint from the cards' evaluation seeds): random play serves and loses balls
often, so both classes are common, and its states (a wall nearly whole, the paddle anywhere) are
those of the models' stalls. Even-numbered games train the probe, odd-numbered ones test it; the
loss weighs both classes equally and the score is the balanced accuracy. Two baselines on the same
frames bound it: the raw pixels (what a linear readout of the frame itself achieves) and the same
architecture untrained (what the architecture gives before any learning).

    python scripts/atari_perception_probe.py --task atari/breakout --models runs/<study>/<run>/model
"""
from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from ..data.scripted_atari import BreakoutController
from ..envs import make_vec_env
from ..errors import InvalidValueError
from ..modeling_pdit import PDiTForMultiTask
from ..policy import Policy, RandomPolicy
from ..tasks import get_task
from .diagnostics import breakout_card, diagnostic_main
from .episode_loop import run_episodes

#: First seed of the probe's random games, far from every card's evaluation seeds.
PROBE_SEED_BASE = 900_000
#: Random games per probe by default (about 20,000 frames).
DEFAULT_GAMES = 100


class _FrameRecorder:
    """A `Policy` around another over one environment: keeps every frame it is shown with the
    RAM's ball-in-play flag read at the same moment, tagged with its game's index."""

    def __init__(self, policy: Policy, env: Any) -> None:
        self.policy, self.ale = policy, env.envs[0].unwrapped.ale
        self.frames: list[np.ndarray] = []
        self.ball: list[bool] = []
        self.game: list[int] = []
        self.current = -1

    def reset(self, envs: np.ndarray, targets: Sequence[float | None], seeds: Sequence[int | None]) -> None:
        self.policy.reset(envs, targets, seeds)
        self.current += 1

    def act(self, observations: Any, rewards: np.ndarray | None) -> np.ndarray:
        self.frames.append(np.asarray(observations["frame"][0]))
        self.ball.append(BreakoutController.ball_in_play(self.ale))
        self.game.append(self.current)
        return self.policy.act(observations, rewards)


def labelled_frames(task: str, games: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames uint8 [n, 84, 84], ball in play bool [n] and game index [n] of `games` uniformly
    random games (seeds PROBE_SEED_BASE + i), each played to its end."""
    card = get_task(task)
    env = make_vec_env(card, 1, vectorization="sync")
    recorder = _FrameRecorder(RandomPolicy(card, 1), env)
    try:
        run_episodes(env, recorder, card, [(PROBE_SEED_BASE + i, None) for i in range(games)])
    finally:
        env.close()
    return np.stack(recorder.frames), np.asarray(recorder.ball), np.asarray(recorder.game)


@torch.no_grad()
def perception_features(model: PDiTForMultiTask, task: str, frames: np.ndarray, batch: int = 256) -> torch.Tensor:
    """Each frame's perception on its own, flattened: [n, L' * Dd] (fp32)."""
    out = []
    for start in range(0, len(frames), batch):
        tokens = model.tokenizer.tokenize(task, {"frame": frames[start:start + batch]})
        out.append(model.perceive(task, {k: v[:, None] for k, v in tokens.items()})[:, 0].flatten(1).float())
    return torch.cat(out)


def linear_probe(features: torch.Tensor, labels: np.ndarray, train: np.ndarray, iterations: int = 200,
                 weight_decay: float = 1e-3) -> dict[str, float]:
    """A class-balanced logistic regression fitted on the `train` rows (L-BFGS, features
    standardised by the training rows), scored on the others: balanced accuracy and each class's
    recall on the held-out rows."""
    y = torch.as_tensor(labels, dtype=torch.float32)
    mean, std = features[train].mean(0), features[train].std(0).clamp_min(1e-6)
    x = (features - mean) / std
    positive = float(y[train].mean())
    if positive in (0.0, 1.0):
        raise InvalidValueError("the probe's training frames hold one class only; play more games")
    weights = torch.where(y > 0.5, 0.5 / positive, 0.5 / (1 - positive))
    w = torch.zeros(x.shape[1], requires_grad=True)
    b = torch.zeros(1, requires_grad=True)
    optimizer = torch.optim.LBFGS([w, b], max_iter=iterations, line_search_fn="strong_wolfe")
    xt, yt, wt = x[train], y[train], weights[train]

    def closure() -> torch.Tensor:
        optimizer.zero_grad()
        logits = xt @ w + b
        loss = (torch.nn.functional.binary_cross_entropy_with_logits(logits, yt, reduction="none") * wt).mean()
        loss = loss + weight_decay * w.square().sum()
        loss.backward()
        return loss

    with torch.enable_grad():
        optimizer.step(closure)
    test = ~train
    predicted = ((x[test] @ w + b) > 0).numpy()
    truth = labels[test]
    recall_ball = float((predicted & truth).sum() / max(truth.sum(), 1))
    recall_no_ball = float((~predicted & ~truth).sum() / max((~truth).sum(), 1))
    return {"balanced_accuracy": (recall_ball + recall_no_ball) / 2, "recall_ball": recall_ball,
            "recall_no_ball": recall_no_ball}


def probe_ball(model: Any, task: str, episodes: int | None = None) -> dict[str, Any]:
    """The probe on `model`'s perception and both baselines over `episodes` random games
    (DEFAULT_GAMES by default): `{"task", "games", "frames", "no_ball_frames", "perception",
    "untrained", "pixels"}`, each probe's `linear_probe` scores."""
    card = breakout_card(task, "the ball probe runs")
    frames, ball, game, pixels = _games_and_pixel_probe(card.name, episodes or DEFAULT_GAMES)
    train = game % 2 == 0
    torch.manual_seed(0)
    untrained = PDiTForMultiTask(model.config).eval()
    untrained.tokenizer = model.tokenizer
    return {"task": card.name, "games": int(game.max()) + 1, "frames": len(frames),
            "no_ball_frames": int((~ball).sum()),
            "perception": linear_probe(perception_features(model, card.name, frames), ball, train),
            "untrained": linear_probe(perception_features(untrained, card.name, frames), ball, train),
            "pixels": pixels}


@functools.lru_cache(maxsize=1)
def _games_and_pixel_probe(task: str, games: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, float]]:
    """`labelled_frames` and the raw pixels' probe scores, which do not depend on the model: one
    command probing several models plays and fits them once (the cached arrays are shared: never
    write to them)."""
    frames, ball, game = labelled_frames(task, games)
    pixels = torch.as_tensor(frames.reshape(len(frames), -1), dtype=torch.float32) / 255.0
    return frames, ball, game, linear_probe(pixels, ball, game % 2 == 0)


def main(argv: list[str] | None = None) -> int:
    return diagnostic_main(__doc__.split("\n\n")[0], probe_ball, argv, tasks_help="atari/breakout",
                           episodes_help=f"random games for the probe's frames (default {DEFAULT_GAMES})")
