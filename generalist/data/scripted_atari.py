"""Scripted Atari experts: controllers that read the emulator's RAM and choose the actions.

Training PPO to expert level costs about 37 CPU hours per game on this machine (docs/data.md),
so the Atari `expert` behaviour policies are scripted instead, as hand-written controllers over
the game state in the console's RAM (`env.unwrapped.ale.getRAM()`, 128 bytes). Only the actions
come from the RAM: the collected observations are the task's own frames from the harness's exact
pipeline (`generalist.envs.make_env`: `ALE/<Game>-v5`, `frameskip=1`, `AtariPreprocessing`, sticky
actions with probability 0.25, the minimal action set), so a model trained on the data is tested
on the same game and never sees RAM.

Each controller has the collectors' policy interface (`reset(env, seed)` once per episode, then
`policy(observation) -> action` once per agent step: `generalist.policy.Controller`, which
`ControllerPolicy` plays in the collectors and the harness). The RAM
addresses were found here by experiment (step the env, watch which bytes move with the paddle,
the ball and the score, and compare them with the pixel positions on `ale.getScreenRGB()`);
they are documented on each class with the coordinate offsets that relate them. All positions are
in RAM units; one agent step is 4 emulator frames.

`EpsilonGreedy` wraps a controller for the `mixed` quality: with probability epsilon a uniformly
random action, the controller's otherwise (in the spirit of DQN-Replay's epsilon-greedy data).
"""
from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

#: Ball-y bounce lines of Pong's walls (RAM units, fitted from observed reflections).
_PONG_TOP, _PONG_BOTTOM = 44.5, 206.5


def _reflect(y: float, low: float, high: float) -> float:
    """`y` folded into [low, high] by mirror reflections at both ends (a ball bouncing off walls)."""
    return _reflect_with_direction(y, low, high)[0]


def _reflect_with_direction(y: float, low: float, high: float) -> tuple[float, float]:
    """`_reflect`, and +1 / -1: whether the motion that led to `y` still runs the same way there."""
    span = high - low
    m = (y - low) % (2.0 * span)
    return (low + m, 1.0) if m <= span else (low + 2.0 * span - m, -1.0)


class RamController:
    """A scripted policy over the emulator's RAM: `reset(env, seed)` once per episode (after the
    environment's reset), then `policy(observation) -> action` every agent step.

    A step is `propose()` (the controller's action from the RAM) then `commit(action)` (the
    action actually sent, which the controller's own model of the game must know; a wrapper such
    as `EpsilonGreedy` may send another). The observation itself is not used.
    """

    def reset(self, env: gym.Env, seed: int) -> None:
        self.ale = env.unwrapped.ale
        self.rng = np.random.default_rng(seed)

    def ram(self) -> np.ndarray:
        return self.ale.getRAM().astype(np.int64)

    def propose(self) -> int:
        raise NotImplementedError

    def commit(self, action: int) -> None:
        """Record the action sent this step (nothing to record by default)."""

    def __call__(self, observation: Any) -> int:
        action = self.propose()
        self.commit(action)
        return action

    def parameters(self) -> dict[str, Any]:
        """The constructor arguments (for the policy card)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self._parameters.items()}


class PongController(RamController):
    """Pong (minimal action set NOOP, FIRE, RIGHT = up, LEFT = down, RIGHTFIRE, LEFTFIRE).

    RAM (found by experiment, 0-based byte index):

    | byte | meaning | relation to the 210x160 screen |
    |---|---|---|
    | 49 | ball x | pixel column = ram - 49; 0 or 205 while no ball is in play |
    | 54 | ball y | top pixel row = ram - 14 (4 rows high); 0 while no ball is in play |
    | 51 | player (right, green) paddle y | top pixel row = ram - 13, 16 rows high; 38..203 |
    | 60 | the paddle y the game has just computed (51 shows it one frame later) | |
    | 4 | every second frame: the paddle's knob as the game reads it (38..204); else the unused second knob (110) | |
    | 50 | computer (left, orange) paddle y | top pixel row = ram - 15 |
    | 13, 14 | computer's and player's score | |

    The ball is hit when it reaches x = 188 (the paddle's face) while `diff = ball_y - paddle_y`
    lies in about [-3, 17] (for a ball arriving flat; one moving down slips past the lower end
    sooner, one moving up past the upper end: the zone moves by about 2 units per unit of
    vertical speed per frame). Where it meets the paddle sets the return (`BANDS`): diff <= 0
    steep up (2 units of height per unit of width), 1..4 half-steep up, 5..8 flat, 9..12
    half-steep down, 13 and more steep down. The walls reflect the ball at y = 44.5 and 206.5;
    the ball moves one unit of x per frame.

    The paddle is driven through a knob (a potentiometer): each frame of RIGHT / LEFT turns it by
    about 6 units, and on every second frame the game reads it and moves the paddle half way
    there (`p += ceil((knob - 1 - p) / 2)`). So one agent step (4 frames) of a command moves the
    paddle by about 23, more than the hitting zone is wide, and it keeps moving for a few frames
    after the command stops: bang-bang control on the paddle oscillates. The controller knows the
    knob: at agent-step boundaries that fall on a read frame byte 4 holds it (the parity of the
    reads changes within an episode, so this is checked every step); otherwise it is estimated
    from the actions sent and corrected by the paddle's observed motion (3/4 of a knob error
    shows up in the paddle after one step). Sticky actions (each frame keeps the previous action
    with probability 0.25) enter the model as the expected first frame of a new command.

    What wins points (measured here over 322 returns): the computer returns every flat and
    half-steep return (0-7% missed), and misses a steep one depending on how long before reaching
    it the ball last bounced off a wall: always returned under 30 frames, 30% missed at 30-44,
    58% at 45-59, 85-100% at 60 or more (`STEEP_SINCE`, `STEEP_MISS`).

    Control rule: while the ball comes towards the player, predict where and when it meets
    x = 188 from its velocity (walls as mirrors). Score every paddle position by the value of
    the return it gives (a steep one: the computer's chance of missing it, simulated from the
    hit point; a safe one: a few percent, plus a small bonus on one safe band drawn at random
    for each ball, larger after 8 balls without a point, so that rallies do not repeat; a miss:
    -1), averaged over the paddle's positioning noise (4 units, 7 for a position that needs a
    press in the last two steps before contact). Then take the action now from which the best
    reachable position is best (presses in the last steps before contact move the paddle only
    part of the way, which gives finer positions than 23 units), with a small cost per press
    and waiting only when clearly better. While the ball goes away, turn the knob to within half
    a step of `home`.
    """

    BALL_X, BALL_Y, PLAYER_Y, PLAYER_Y_NEXT, KNOB, ENEMY_Y = 49, 54, 51, 60, 4, 50
    RAM: ClassVar[dict[str, int]] = {"ball_x": 49, "ball_y": 54, "player_y": 51, "player_y_next_frame": 60,
                                     "knob_every_second_frame": 4, "computer_y": 50, "computer_score": 13,
                                     "player_score": 14}
    OTHER_KNOB = 110
    ENEMY_FACE_X = 69.0  # ball x at the computer's paddle face
    #: The return bands of `diff` (ball arriving flat): steep up, half-steep up, flat, half-steep down, steep down.
    BANDS = ((-3, 0), (1, 4), (5, 8), (9, 12), (13, 17))
    #: The computer's measured chance of missing a steep return against the frames between the
    #: ball's last wall bounce and its arrival (see `_steep_chance`).
    STEEP_SINCE, STEEP_MISS = (0.0, 29.0, 37.0, 52.0, 65.0), (0.0, 0.0, 0.3, 0.58, 0.95)
    HIT_X = 188.0  # ball x at the paddle's face
    PADDLE_MIN, PADDLE_MAX = 38, 203
    KNOB_MIN, KNOB_MAX = 38.0, 204.0
    KNOB_PER_FRAME = 5.8
    NOOP, UP, DOWN, UP_FIRE, DOWN_FIRE = 0, 2, 3, 4, 5

    def __init__(self, steep_scale: float = 1.0, mid_value: float = 0.03, flat_value: float = 0.03,
                 miss_value: float = -1.0, noise: float = 4.0, hurried_noise: float = 7.0, press_cost: float = 0.03,
                 wait_margin: float = 0.02, zone: tuple[float, float] = (-3.0, 17.0), variety: float = 0.05,
                 zone_shift: float = 2.0, long_rally: int = 8, long_rally_variety: float = 0.5,
                 home: float = 120.0) -> None:
        """Values of the outcomes of a return, in chances of winning the point with it: a steep
        return is worth `steep_scale` times the computer's measured chance of missing it (see
        `_steep_chance`), a half-steep one `mid_value` and a flat one `flat_value` (measured:
        3% and 0-7%), a missed ball `miss_value`. `noise` is the paddle's positioning noise at
        contact (units), `hurried_noise` that of a position reached with a press in the last two
        steps before contact, `press_cost` the value a press must add to be made, `wait_margin` how
        much better waiting must be than pressing now, `zone` the `diff` range that hits the
        ball when it arrives flat (`zone_shift` moves it for a ball moving up or down, see
        `_hit_value`), `variety` the bonus of one safe return drawn at random for each ball (rallies of
        safe returns otherwise repeat: the computer returns them all), `long_rally_variety` its
        bonus once a rally has reached `long_rally` balls (a rally can otherwise loop for ever: the
        same path each time, which the computer always returns; seen once, for 16,000 steps, after
        which that game served no more balls), `home` where the paddle waits."""
        self._parameters = {"steep_scale": steep_scale, "mid_value": mid_value, "flat_value": flat_value,
                            "miss_value": miss_value, "noise": noise, "hurried_noise": hurried_noise,
                            "press_cost": press_cost, "wait_margin": wait_margin, "zone": zone, "variety": variety,
                            "zone_shift": zone_shift, "long_rally": long_rally,
                            "long_rally_variety": long_rally_variety, "home": home}
        self.steep_scale, self.mid_value, self.flat_value = steep_scale, mid_value, flat_value
        self.miss_value = miss_value
        self.noise, self.hurried_noise, self.press_cost, self.home = noise, hurried_noise, press_cost, home
        self.wait_margin, self.zone, self.variety, self.zone_shift = wait_margin, zone, variety, zone_shift
        self.long_rally, self.long_rally_variety = long_rally, long_rally_variety

    def reset(self, env: gym.Env, seed: int) -> None:
        super().reset(env, seed)
        self.prev_ball: tuple[int, int] | None = None
        self.vy_speed = self.prev_vx = self.prev_vy = 0.0
        self.knob: float | None = None
        self.knob_visible = False  # whether this step boundary falls on one of the game's knob reads
        self.prev_u = 0
        self.expected_paddle: float | None = None
        self.favoured: int | None = None  # index in BANDS of the return favoured for this ball
        self.rally = 0  # balls come back to the player since the last point

    # ------------------------------------------------------------------ paddle model

    def _simulate(self, p: float, k: float, commands: list[int], frames: int) -> float:
        """The paddle after `frames` frames from a step boundary under per-step `commands`
        (the last one held), with the expected sticky first frame of each new command."""
        reads = (2, 0) if self.knob_visible else (1, 3)  # frames within a step (mod 4) that read
        prev = self.prev_u
        for f in range(frames):
            step, sub = divmod(f, 4)
            u = commands[min(step, len(commands) - 1)]
            if sub == 0:
                move = 0.75 * u + 0.25 * prev
                prev = u
            else:
                move = u
            k = min(max(k + self.KNOB_PER_FRAME * move, self.KNOB_MIN), self.KNOB_MAX)
            if (sub + 1) % 4 in reads:
                p = min(max(p + math.ceil((k - 1.0 - p) / 2.0), self.PADDLE_MIN), self.PADDLE_MAX)
        return p

    def _observe_paddle(self, ram: np.ndarray) -> float:
        """The paddle position the model starts from, and the knob (read or corrected)."""
        knob = int(ram[self.KNOB])
        # the parity of the reads can change within an episode, so it is looked at every step (a
        # knob truly at 110 then counts as unseen, and the estimate, then close, is used)
        self.knob_visible = knob != self.OTHER_KNOB
        if self.knob_visible:
            self.knob = float(knob)
            return float(ram[self.PLAYER_Y_NEXT])
        paddle = float(ram[self.PLAYER_Y])
        if self.knob is None:
            self.knob = paddle
        elif self.expected_paddle is not None:
            self.knob = min(max(self.knob + (paddle - self.expected_paddle) / 0.75, self.KNOB_MIN), self.KNOB_MAX)
        return paddle

    def _plan(self, p: float, k: float, value: Callable[[np.ndarray, np.ndarray], np.ndarray], frames: int) -> int:
        """The command now from which the paddle can reach the best `value` of its position
        after `frames` frames, later presses chosen freely. `value(positions, hurried)` scores
        final positions, `hurried` marking those that need a press in the last two steps before
        contact (the noisiest: sticky actions and the paddle's lag matter most there). Each press
        costs `press_cost`; waiting must beat pressing now by `wait_margin`, since the reach of
        later presses is the optimistic part of the model."""
        steps = max(1, math.ceil(frames / 4))
        # the effect of one press at a later step on the paddle at `frames` (pressing in the last
        # steps moves it only part of the way); earlier presses move it by a whole step
        full = 4 * self.KNOB_PER_FRAME
        late = []
        for j in range(max(1, steps - 2), steps):
            base = self._simulate(p, k, [0] * (j + 1), frames)
            late.append(self._simulate(p, k, [0] * j + [1] + [0], frames) - base)
        values: dict[int, float] = {}
        for u in (0, 1, -1):
            free = self._simulate(p, k, [u, 0], frames)
            n_full = max(steps - 1 - len(late), 0)
            coarse = np.arange(-n_full, n_full + 1)
            reach, presses = free + coarse * full, np.abs(coarse) + abs(u)
            hurried = np.full(reach.shape, u != 0 and steps <= 2)  # a press in the last two steps
            for effect in late:
                reach = (reach[:, None] + np.array([0.0, effect, -effect])).ravel()
                presses = (presses[:, None] + np.array([0, 1, 1])).ravel()
                hurried = (hurried[:, None] | np.array([False, True, True])).ravel()
            reach = np.clip(reach, self.PADDLE_MIN, self.PADDLE_MAX)
            values[u] = float(np.max(value(reach, hurried) - self.press_cost * presses))
        move = 1 if values[1] >= values[-1] else -1
        # waiting must be clearly better: the model's reach of later presses is optimistic
        return 0 if values[0] >= values[move] + self.wait_margin else move

    def _hit_value(self, y_hit: float, vy_frame: float) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """Expected worth of meeting the ball with the paddle at each position: the outcome
        value of `diff = y_hit - paddle` (a miss, a flat, a half-steep or a steep return) averaged
        over the paddle's positioning noise (normal, `noise` units). The bands hold for a ball
        that arrives flat; one arriving at `vy_frame` units per frame meets the paddle as if
        `zone_shift * vy_frame` lower (a ball moving down slips past the lower end sooner)."""
        d = np.arange(-60, 81) + self.zone_shift * vy_frame
        reward = np.full(d.shape, self.miss_value)
        zone = (d >= self.zone[0]) & (d <= self.zone[1])
        reward[zone] = self.flat_value
        reward[zone & ((d <= 4) | (d >= 9))] = self.mid_value
        if self.favoured is not None:  # this ball's favoured return (varies the rallies)
            low, high = self.BANDS[self.favoured]
            bonus = self.variety if self.rally < self.long_rally else self.long_rally_variety
            reward[zone & (d >= low) & (d <= high)] += bonus
        steep_low, steep_high = zone & (d <= 0), zone & (d >= 13)
        reward[steep_low] = self.steep_scale * self._steep_chance(y_hit, up=True)
        reward[steep_high] = self.steep_scale * self._steep_chance(y_hit, up=False)
        padded = np.concatenate([np.full(30, self.miss_value), reward, np.full(30, self.miss_value)])
        smooth = []
        for noise in (self.noise, self.hurried_noise):
            kernel = np.exp(-0.5 * (np.arange(-30, 31) / noise) ** 2)
            smooth.append(np.convolve(padded, kernel / kernel.sum(), mode="valid"))
        at = np.arange(-60, 81)
        return lambda paddle, hurried: np.where(hurried, np.interp(y_hit - paddle, at, smooth[1]),
                                                np.interp(y_hit - paddle, at, smooth[0]))

    # ------------------------------------------------------------------ ball model

    def _ball_velocity(self, bx: int, by: int) -> tuple[float, float] | None:
        prev, self.prev_ball = self.prev_ball, ((bx, by) if by > 0 else None)
        if prev is None or by == 0:
            self.vy_speed = 0.0
            return None
        vx, vy = float(bx - prev[0]), float(by - prev[1])
        near_wall = min(by - _PONG_TOP, _PONG_BOTTOM - by) < self.vy_speed
        if near_wall and vy * self.prev_vy < 0 and abs(vy) < self.vy_speed and vx * self.prev_vx > 0:
            vy = float(np.sign(vy)) * self.vy_speed  # bounced off a wall within the step: same speed
        self.vy_speed, self.prev_vx, self.prev_vy = abs(vy), vx, vy
        return vx, vy

    def _steep_chance(self, y_hit: float, up: bool) -> float:
        """The chance that the computer misses a steep return from `y_hit` (up or down).

        Measured here (322 returns, seeds 100001, 100006, 100007): it depends on how long before
        the ball reaches the computer's paddle it last bounced off a wall: under 30 frames the
        computer always returned it, 30-44 frames 30% missed, 45-59 58%, 60 or more 85-100%.
        """
        y, vy, since = y_hit, (-2.0 if up else 2.0), 0
        for _ in range(int(self.HIT_X - self.ENEMY_FACE_X)):  # one frame per unit of x
            y += vy
            since += 1
            if y < _PONG_TOP or y > _PONG_BOTTOM:
                y, vy, since = 2 * (_PONG_TOP if y < _PONG_TOP else _PONG_BOTTOM) - y, -vy, 0
        return float(np.interp(since, self.STEEP_SINCE, self.STEEP_MISS))

    # ------------------------------------------------------------------ policy

    def propose(self) -> int:
        ram = self.ram()
        bx, by = int(ram[self.BALL_X]), int(ram[self.BALL_Y])
        self.paddle = paddle = self._observe_paddle(ram)
        velocity = self._ball_velocity(bx, by)
        if velocity is not None and velocity[0] > 0 and bx <= self.HIT_X:
            vx, vy = velocity
            n = (self.HIT_X - bx) / vx
            y_hit, direction = _reflect_with_direction(by + vy * n, _PONG_TOP, _PONG_BOTTOM)
            if self.favoured is None:  # a new ball is coming
                self.rally += 1
                self.favoured = 1 + int(self.rng.integers(3))
            value, frames = self._hit_value(y_hit, direction * vy / 4.0), max(round(4 * n), 1)
        else:
            self.favoured = None
            if by == 0:
                self.rally = 0
            home = self.home if by == 0 or velocity is None or velocity[0] < 0 else by - 7.0
            assert self.knob is not None  # no deadline: turn the knob to within half a step of home
            error = home - self.knob
            half_step = 2 * self.KNOB_PER_FRAME
            return self.DOWN if error > half_step else self.UP if error < -half_step else self.NOOP
        assert self.knob is not None
        u = self._plan(paddle, self.knob, value, frames)
        return {0: self.NOOP, 1: self.DOWN, -1: self.UP}[u]

    def commit(self, action: int) -> None:
        u = {self.UP: -1, self.DOWN: 1, self.UP_FIRE: -1, self.DOWN_FIRE: 1}.get(int(action), 0)
        assert self.knob is not None
        if not self.knob_visible:  # predict this step for the next correction
            self.expected_paddle = self._simulate(self.paddle, self.knob, [u], 4)
            self.knob = min(max(self.knob + self.KNOB_PER_FRAME * (3.75 * u + 0.25 * self.prev_u), self.KNOB_MIN),
                            self.KNOB_MAX)
        self.prev_u = u


class BreakoutController(RamController):
    """Breakout (minimal action set NOOP, FIRE, RIGHT, LEFT).

    RAM (found by experiment, 0-based byte index):

    | byte | meaning | relation to the 210x160 screen |
    |---|---|---|
    | 99 | ball x | pixel column = ram - 49 |
    | 101 | ball y | top pixel row = ram + 9; 0 while no ball is in play |
    | 72 | paddle x | left pixel column = ram - 47; 55..191 |
    | 70 | paddle knob as the game reads it (RIGHT: -23 per agent step) | paddle -> `235 - knob` (55..191) |
    | 57 | lives left | |

    Control rule: while the ball falls, predict where it reaches the paddle's height from its
    velocity (side walls as mirrors) and turn the knob towards the value that puts the paddle's
    middle there, stopping within `deadband` knob units (one agent step turns it by about 23, so a
    smaller deadband makes the knob dither around the target, which the paddle's smoothing
    averages); while it rises, follow the ball's x. Press FIRE whenever no ball is in play (at
    the start and after each lost life) to launch the next one.
    """

    BALL_X, BALL_Y, PADDLE_X, KNOB, LIVES = 99, 101, 72, 70, 57
    RAM: ClassVar[dict[str, int]] = {"ball_x": 99, "ball_y": 101, "paddle_x": 72, "knob": 70, "lives": 57}
    PADDLE_MIN, PADDLE_MAX = 55.0, 191.0
    KNOB_ORIGIN = 235.0  # paddle = KNOB_ORIGIN - knob
    NOOP, FIRE, RIGHT, LEFT = 0, 1, 2, 3

    def __init__(self, deadband: float = 8.0, hit_y: float = 180.0, center: float = 8.0, x_min: float = 57.0,
                 x_max: float = 199.0) -> None:
        """`deadband`: knob tolerance; `hit_y`: ball y at the paddle's top; `center`: ball x minus
        paddle x when the ball meets the paddle's middle; `x_min` / `x_max`: ball x bounce lines."""
        self._parameters = {"deadband": deadband, "hit_y": hit_y, "center": center, "x_min": x_min, "x_max": x_max}
        self.deadband, self.hit_y, self.center, self.x_min, self.x_max = deadband, hit_y, center, x_min, x_max

    @classmethod
    def ball_in_play(cls, ale: Any) -> bool:
        """Whether a ball is in play in this emulator now (ball y is 0 while none is)."""
        return bool(ale.getRAM()[cls.BALL_Y] > 0)

    def reset(self, env: gym.Env, seed: int) -> None:
        super().reset(env, seed)
        self.prev_ball: tuple[int, int] | None = None

    def propose(self) -> int:
        ram = self.ram()
        bx, by, knob = float(ram[self.BALL_X]), float(ram[self.BALL_Y]), float(ram[self.KNOB])
        prev, self.prev_ball = self.prev_ball, ((int(bx), int(by)) if by > 0 else None)
        if by == 0:
            return self.FIRE
        if prev is None:
            return self.NOOP
        vx, vy = bx - prev[0], by - prev[1]
        if vy > 0 and by < self.hit_y:
            x_hit = _reflect(bx + vx * (self.hit_y - by) / vy, self.x_min, self.x_max)
        else:
            x_hit = bx
        target = min(max(x_hit - self.center, self.PADDLE_MIN), self.PADDLE_MAX)
        error = (self.KNOB_ORIGIN - knob) - target  # > 0: the paddle is headed right of the target
        if error > self.deadband:
            return self.LEFT
        if error < -self.deadband:
            return self.RIGHT
        return self.NOOP


class EpsilonGreedy:
    """A controller that acts uniformly at random with probability `epsilon` (its own seeded
    stream, separate from the controller's), as DQN's epsilon-greedy behaviour; the controller
    is told every action sent, so its model of the game stays right."""

    def __init__(self, controller: RamController, epsilon: float) -> None:
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must lie in [0, 1], got {epsilon}")
        self.controller, self.epsilon = controller, epsilon

    def reset(self, env: gym.Env, seed: int) -> None:
        self.controller.reset(env, seed)
        self.n = int(env.action_space.n)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))

    def __call__(self, observation: Any) -> int:
        action = self.controller.propose()
        if self.rng.random() < self.epsilon:
            action = int(self.rng.integers(self.n))
        self.controller.commit(action)
        return action


#: The scripted expert of each task that has one.
SCRIPTED_EXPERTS: dict[str, type[RamController]] = {"atari/pong": PongController, "atari/breakout": BreakoutController}


def has_scripted_expert(task: str) -> bool:
    return task in SCRIPTED_EXPERTS


def make_scripted(task: str, epsilon: float = 0.0) -> RamController | EpsilonGreedy:
    """The scripted expert of `task` (default parameters), epsilon-greedy when `epsilon` > 0."""
    if task not in SCRIPTED_EXPERTS:
        raise KeyError(f"{task}: no scripted expert (scripted: {sorted(SCRIPTED_EXPERTS)})")
    controller = SCRIPTED_EXPERTS[task]()
    return EpsilonGreedy(controller, epsilon) if epsilon > 0 else controller


# ----------------------------------------------------------------------------------------------
# Policy cards: a scripted expert has no weights, so its card is its parameters and evaluation.
# ----------------------------------------------------------------------------------------------

def _ship_command(task: str) -> str:
    return f"python scripts/ship_policy.py --task {task} --name scripted"


def describe(task: str) -> dict[str, Any]:
    """The card of `task`'s scripted expert without its evaluation: what it is and its settings."""
    cls = SCRIPTED_EXPERTS[task]
    return {"task": task, "name": "scripted", "algorithm": "scripted RAM controller",
            "policy": f"{cls.__module__}.{cls.__qualname__}", "parameters": cls().parameters(), "ram": dict(cls.RAM),
            "train_steps": 0, "train_wall_seconds": 0.0, "command": _ship_command(task),
            "retrain_command": _ship_command(task)}


def scripted_card(task: str) -> dict[str, Any]:
    """The shipped card of `task`'s scripted expert (`pretrained/behaviour/<task>/scripted.json`,
    with its evaluation), or, when none is shipped, its description alone."""
    from generalist.data.policies import shipped_policy_dir

    folder = shipped_policy_dir(task)
    path = folder / "scripted.json" if folder is not None else None
    if path is not None and path.is_file():
        return {**json.loads(path.read_text(encoding="utf-8")), "path": str(path)}
    return describe(task)


def evaluate_scripted(task: str, episodes: int = 10) -> dict[str, Any]:
    """The card of `task`'s scripted expert with its evaluations over `episodes` episodes seeded
    like the harness (`seed_base + i`), rolled out by the collectors' own code: `eval` as is
    (the `expert` data) and `eval_mixed` epsilon-greedy at the `mixed` quality's epsilon
    (`collect.ATARI_EPSILON`, the `mixed` data)."""
    from generalist.data.behaviour import seeded_evaluation
    from generalist.data.collect import ATARI_EPSILON
    from generalist.data.policies import PolicySpec

    mixed = ATARI_EPSILON[("scripted", "mixed")]
    card = describe(task)
    started = time.monotonic()
    card["eval"] = seeded_evaluation(task, PolicySpec("scripted", deterministic=True), episodes)
    card["eval"]["epsilon"] = 0.0
    card["eval_mixed"] = seeded_evaluation(task, PolicySpec("scripted", epsilon=mixed), episodes)
    card["eval_mixed"]["epsilon"] = mixed
    card["eval_wall_seconds"] = round(time.monotonic() - started, 1)
    return card


def ship_scripted(task: str, episodes: int = 10) -> Path:
    """Evaluate `task`'s scripted expert and write its card (JSON + Markdown) into the shipped
    folder (`generalist.data.policies.shipped_policy_dir`); returns the folder."""
    from generalist.data.policies import shipped_policy_dir
    from generalist.io import atomic_write_text

    target = shipped_policy_dir(task)
    if target is None:
        raise FileNotFoundError("no pretrained/ folder beside the package; set GENERALIST_PRETRAINED")
    card = evaluate_scripted(task, episodes)
    target.mkdir(parents=True, exist_ok=True)
    atomic_write_text(target / "scripted.json", json.dumps(card, indent=2) + "\n")
    atomic_write_text(target / "scripted.md", scripted_markdown(card))
    return target


def scripted_markdown(card: dict[str, Any]) -> str:
    """The card for people: what the controller reads, how it decides, how well it plays."""
    cls = SCRIPTED_EXPERTS[card["task"]]
    doc = (cls.__doc__ or "").split("Control rule:", 1)
    rule = " ".join(doc[1].split()) if len(doc) == 2 else ""
    lines = [f"# {card['task']}: {card['name']}", "",
             (f"- algorithm: {card['algorithm']}, `{card['policy']}` (no weights: the actions come from the "
              "emulator's RAM; the data's observations are the task's frames)"),
             "- RAM map (byte index): " + ", ".join(f"{k}={v}" for k, v in card["ram"].items()),
             f"- control rule: {rule}",
             "- parameters: " + ", ".join(f"{k}={v}" for k, v in card["parameters"].items())]
    for key, label in (("eval", "as is (the `expert` data)"), ("eval_mixed", "epsilon-greedy (the `mixed` data)")):
        if key in card:
            e = card[key]
            lines.append(f"- evaluation, {label}, epsilon {e['epsilon']}: {e['mean']:.1f} +- {e['std']:.1f} (min "
                         f"{e['min']:.1f}, max {e['max']:.1f}) over {e['episodes']} full games seeded {e['seeds']}: "
                         f"{e['returns']}")
    lines += [(f"- made by: `{card['command']}` ({card.get('eval_wall_seconds', 0) / 60:.1f} min of evaluation on "
               "one thread of a shared 2-core Xeon)"), ""]
    return "\n".join(lines)
