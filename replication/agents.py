"""The paper's learners: tabular Q-learning (Algorithm 1) and DQN (Algorithm 2, torch).

Each agent has a frozen, typed config whose defaults are the paper's values (or, where
the paper is silent, the authors' code's), with the source in each field's docstring,
and an episode method that :func:`replication.train.train` calls. The greedy policies
share the call shape of the classical controllers (:class:`replication.rollout.Policy`).

Algorithm 1 as printed, and how it is read here:

* reward 1 for an iteration that stays inside the limit, bootstrapped with
  ``gamma * max Q(s', .)``;
* leaving the limit: if the episode's total reward so far is ``<= target``, reward =
  ``penalty`` (-100) and Q(s, a) is updated toward it with no bootstrap (the episode
  ends, as in Algorithm 2's ``Q_pred <- reward``); otherwise ("Passed") no update;
* the update rule is selectable: ``watkins`` ``Q <- Q + alpha (target - Q)`` or
  ``paper`` ``Q <- Q + alpha target``, Eq. (1) exactly as printed (it has no fixed point
  and grows without bound; runs whose values overflow are reported as diverged);
* the policy pi is a table initialised with random actions ("random actions were
  specified for every state in the policy"); after each update pi(s) becomes the
  arg-max of Q(s, .), an incumbent action keeping ties.
"""

from __future__ import annotations

import bisect
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from replication import kernel
from replication.env import PAPER_ACTIONS
from replication.validation import (
    ALPHA,
    GAMMA,
    POSITIVE,
    Bound,
    Choice,
    ConfigError,
    InstanceOf,
    Integer,
    ListOf,
    Number,
    OrNone,
    check_fields,
    check_names,
    fail,
)

UPDATE_RULES = ("watkins", "paper")
#: Random numbers are drawn this many at a time during an episode (both learners).
RANDOM_CHUNK = 64
EPSILON_SCHEDULES = ("authors", "episode", "linear")
DQN_TARGETS = ("authors", "standard")
DQN_LOSSES = ("l1", "huber", "mse")
_FRACTION = Number(0.0, 1.0)


class RandomActions:
    """The random side of epsilon-greedy exploration for one episode, shared by both
    learners' loops.

    Each iteration consumes one uniform and one random action index, drawn from the
    agent's generator :data:`RANDOM_CHUNK` of each at a time (uniforms first) as the
    episode needs them, so short episodes draw little. :meth:`pick` returns the random
    action when the uniform is at most epsilon (epsilon then shrinks by ``shrink``), and
    -1 otherwise: act greedily.
    """

    __slots__ = ("rng", "n_actions", "epsilon", "shrink", "_u", "_a", "_k")

    def __init__(self, rng: np.random.Generator, n_actions: int, epsilon: float, shrink: float):
        """Starts with no numbers drawn; ``epsilon`` is the episode's starting value."""
        self.rng, self.n_actions = rng, n_actions
        self.epsilon, self.shrink = epsilon, shrink
        self._u: list[float] = []
        self._a: list[int] = []
        self._k = RANDOM_CHUNK

    @classmethod
    def for_episode(
        cls,
        cfg: LearnerConfig,
        rng: np.random.Generator,
        epsilon: float,
        episode: int,
        episodes: int,
    ) -> RandomActions:
        """The draws of ``episode`` (0-based) of ``episodes``, epsilon per the schedule."""
        ex = cfg.exploration
        start = ex.episode_start(episode, episodes, epsilon)
        return cls(rng, len(cfg.actions), start, ex.per_random_action)

    def pick(self) -> int:
        """This iteration's random action index, or -1 (greedy)."""
        k = self._k
        if k == RANDOM_CHUNK:
            self._u = self.rng.random(RANDOM_CHUNK).tolist()
            self._a = self.rng.integers(0, self.n_actions, RANDOM_CHUNK).tolist()
            k = 0
        self._k = k + 1
        if self._u[k] <= self.epsilon:
            self.epsilon *= self.shrink
            return self._a[k]
        return -1


def hidden_label(hidden: tuple[int, ...]) -> str:
    """A network's hidden widths as the tables write them: ``(20, 20)`` -> ``20x20``."""
    return "x".join(map(str, hidden))


@dataclass(frozen=True)
class Exploration:
    """epsilon-greedy exploration.

    ``authors`` (default): epsilon starts at ``start`` and is multiplied by ``decay``
    (0.999) each time a random action is taken -- the authors' DQN notebook; the paper
    gives neither value nor schedule. ``episode``: ``max(minimum, start *
    episode_decay**episode)``. ``linear``: from ``start`` to ``minimum`` over the first
    ``linear_fraction`` of the episodes.
    """

    schedule: str = "authors"
    """``authors``, ``episode`` or ``linear``."""
    start: float = 1.0
    """Initial epsilon (authors' notebook: 1)."""
    decay: float = 0.999
    """Per-random-action factor for ``authors`` (notebook: 0.999)."""
    episode_decay: float = 0.995
    """Per-episode factor for ``episode``."""
    minimum: float = 0.01
    """Floor for ``episode`` and end value for ``linear`` (``authors`` has no floor)."""
    linear_fraction: float = 0.5
    """Fraction of the episodes over which ``linear`` anneals."""

    BOUNDS: ClassVar[dict[str, Bound]] = {
        "schedule": Choice(EPSILON_SCHEDULES),
        "start": _FRACTION,
        "decay": _FRACTION,
        "episode_decay": _FRACTION,
        "minimum": _FRACTION,
        "linear_fraction": _FRACTION,
    }

    def __post_init__(self) -> None:
        check_fields(self, self.BOUNDS, ConfigError, prefix="exploration.")

    def episode_start(self, episode: int, episodes: int, current: float) -> float:
        """Epsilon at the start of ``episode`` (0-based) of ``episodes``."""
        if self.schedule == "authors":
            return current
        if self.schedule == "episode":
            return max(self.minimum, self.start * self.episode_decay**episode)
        span = max(1.0, self.linear_fraction * episodes)
        frac = min(1.0, episode / span)
        return self.start + (self.minimum - self.start) * frac

    @property
    def per_random_action(self) -> float:
        """Factor applied to epsilon after each random action (1 unless ``authors``)."""
        return self.decay if self.schedule == "authors" else 1.0


@dataclass(frozen=True)
class LearnerConfig:
    """The fields both learners share (Algorithms 1 and 2), and their checks.

    Each subclass adds its own fields and a ``BOUNDS`` table (name -> bound); every
    field of both tables is checked on construction (:mod:`replication.validation`).
    """

    penalty: float = -100.0
    """Reward on leaving the limit (paper: -100)."""
    target: float | None = None
    """The algorithms' ``Target``: no penalty once the episode's total reward exceeds it.
    Not stated in the paper; ``None`` means the iteration cap (the penalty always applies)."""
    actions: tuple[float, ...] = PAPER_ACTIONS
    """Wheel velocities, m/s (paper's 10)."""
    exploration: Exploration = field(default_factory=Exploration)
    """epsilon-greedy schedule (the authors' notebook's by default)."""

    kind: ClassVar[str] = ""
    COMMON: ClassVar[dict[str, Bound]] = {
        "alpha": ALPHA,
        "gamma": GAMMA,
        "penalty": Number(),
        "target": OrNone(Number()),
        "actions": ListOf(Number(), min_len=2),
        "exploration": InstanceOf(Exploration, "an Exploration or a dict of its fields"),
    }
    BOUNDS: ClassVar[dict[str, Bound]] = {}

    def __post_init__(self) -> None:
        check_fields(self, {**self.COMMON, **self.BOUNDS}, ConfigError)


@dataclass(frozen=True)
class QLearningConfig(LearnerConfig):
    """Tabular Q-learning, Algorithm 1. Defaults: the paper's (Section IV-A)."""

    alpha: float = 0.8
    """Learning rate; the paper runs 0.7, 0.65 and 0.8."""
    gamma: float = 0.999
    """Discount (paper: 0.999)."""
    update_rule: str = "watkins"
    """``watkins`` or ``paper`` (Eq. 1 as printed, no -Q term). The paper's Eq. (1) has
    no fixed point and diverges in every run measured (see the report); Watkins' rule,
    which the paper cites, is the working default."""
    pitch_bins: int = 20
    """Number of pitch bins (paper: 20)."""
    pitch_range: float = 10.0
    """Bins span ``[-pitch_range, +pitch_range]`` degrees of the reading (paper: +-10).
    Readings outside fall in the edge bins (the paper does not say)."""
    rate_edges: tuple[float, ...] = ()
    """Optional pitch-rate bin edges in deg/s (off by default, the paper's state is
    pitch only); e.g. ``(-100, -30, -10, 0, 10, 30, 100)`` gives 8 rate bins."""

    kind: ClassVar[str] = "qlearning"
    BOUNDS: ClassVar[dict[str, Bound]] = {
        "update_rule": Choice(UPDATE_RULES),
        "pitch_bins": Integer(lo=2),
        "pitch_range": Number(0.0, lo_open=True),
        "rate_edges": ListOf(Number(), min_len=0, increasing=True),
    }

    @property
    def n_states(self) -> int:
        """Size of the discrete state space."""
        return self.pitch_bins * (len(self.rate_edges) + 1)


class Discretiser:
    """The paper's pitch bins (optionally times pitch-rate bins).

    Pitch bin ``i`` covers ``[lo + i w, lo + (i + 1) w)`` with ``lo = -pitch_range`` and
    ``w = 2 pitch_range / pitch_bins`` (1 degree for the paper's 20 bins over +-10);
    readings below ``lo`` go to bin 0 and at or above ``+pitch_range`` to the last bin.
    Rate bin ``j`` is ``bisect_right(rate_edges, rate)``. State = ``i * n_rate + j``.
    """

    def __init__(self, cfg: QLearningConfig):
        self.n_pitch = cfg.pitch_bins
        self.lo = -cfg.pitch_range
        self.inv_width = cfg.pitch_bins / (2.0 * cfg.pitch_range)
        self.rate_edges = list(cfg.rate_edges)
        self.n_rate = len(self.rate_edges) + 1

    def pitch_bin(self, x: float) -> int:
        """Bin of a pitch reading."""
        i = int((x - self.lo) * self.inv_width // 1.0)
        return 0 if i < 0 else (self.n_pitch - 1 if i >= self.n_pitch else i)

    def __call__(self, x: float, rate: float = 0.0) -> int:
        """State index of (pitch reading, pitch rate)."""
        i = self.pitch_bin(x)
        if self.n_rate == 1:
            return i
        return i * self.n_rate + bisect.bisect_right(self.rate_edges, rate)


class QLearningAgent:
    """Tabular Q-learning with the paper's discretiser, actions and penalty."""

    def __init__(self, cfg: QLearningConfig, rng: np.random.Generator, max_iterations: int):
        self.cfg = cfg
        self.rng = rng
        self.disc = Discretiser(cfg)
        n_s, n_a = cfg.n_states, len(cfg.actions)
        self.q = [[0.0] * n_a for _ in range(n_s)]
        self.pi = rng.integers(0, n_a, n_s).tolist()
        self.epsilon = cfg.exploration.start
        self.target = float(max_iterations if cfg.target is None else cfg.target)
        self.loss = float("nan")

    # --- the update, exactly as Algorithm 1 reads -----------------------------------
    def update(self, s: int, a: int, reward: float, s_next: int | None) -> None:
        """One update of Q(s, a); ``s_next=None`` is the terminal (penalty) update."""
        row = self.q[s]
        target = (
            reward if s_next is None else reward + self.cfg.gamma * self.q[s_next][self.pi[s_next]]
        )
        old = row[a]
        if self.cfg.update_rule == "watkins":
            row[a] = old + self.cfg.alpha * (target - old)
        else:
            row[a] = old + self.cfg.alpha * target
        self._repair_policy(s, a, old)

    def _repair_policy(self, s: int, a: int, old: float) -> None:
        row, best = self.q[s], self.pi[s]
        if a == best:
            if row[a] < old:
                m = max(row)
                if row[best] < m:
                    self.pi[s] = row.index(m)
        elif row[a] > row[best]:
            self.pi[s] = a

    def run_episode(self, e, episode: int, episodes: int) -> tuple[int, bool, bool]:
        """One training episode on environment ``e``; returns (length, terminated, truncated).

        The loop is written for speed and is equivalent to calling :meth:`update` step by
        step (``tests/test_agents.py`` checks it). Where the time went
        (``bench/train_speed.py``, profiled with the physics stubbed out): a method call
        per iteration for the random draw, the pitch bin's floor division, and branches
        on configuration that never change within a run. So: the draws of
        :class:`RandomActions` are inlined (same chunks, same order), the configuration's
        branches are taken once per episode (:meth:`_episode_pitch_only` is the paper's
        state, pitch bins only, with Watkins' rule), and the bin is ``int()`` of the
        scaled reading (truncation and floor agree once negatives are clamped to bin 0).
        """
        if self.disc.n_rate == 1 and self.cfg.update_rule == "watkins":
            if kernel.applies(e):
                return self._episode_c(e, episode, episodes)
            return self._episode_pitch_only(e, episode, episodes)
        return self._episode_general(e, episode, episodes)

    def _episode_c(self, e, episode: int, episodes: int):
        """:meth:`_episode_pitch_only` in C (:mod:`replication.kernel`): the same draws,
        physics and updates, on array copies of the tables."""
        cfg, disc = self.cfg, self.disc
        ep = kernel.start(e, cfg, self.epsilon, episode, episodes, self.target)
        q = np.array(self.q, dtype=np.float64)
        pi = np.array(self.pi, dtype=np.int64)
        ep.q, ep.pi = q.ctypes.data, pi.ctypes.data
        ep.n_actions, ep.top = len(cfg.actions), disc.n_pitch - 1
        ep.alpha, ep.gamma, ep.lo, ep.inv_w = cfg.alpha, cfg.gamma, disc.lo, disc.inv_width
        ep.s = disc.pitch_bin(ep.x)
        kernel.run(e, ep, kernel.get().q_episode, self.rng, len(cfg.actions), RANDOM_CHUNK)
        self.q, self.pi, self.epsilon = q.tolist(), pi.tolist(), ep.eps
        return ep.length, ep.status == 1, ep.status == 2

    def _episode_pitch_only(self, e, episode: int, episodes: int) -> tuple[int, bool, bool]:
        """:meth:`run_episode` for the paper's state (pitch bins) and Watkins' rule."""
        cfg = self.cfg
        n = e.scenario.max_iterations
        ex = cfg.exploration
        eps = ex.episode_start(episode, episodes, self.epsilon)
        shrink = ex.per_random_action
        rng, n_a, chunk = self.rng, len(cfg.actions), RANDOM_CHUNK
        q, pi, V = self.q, self.pi, cfg.actions
        alpha, gamma, pen, target = cfg.alpha, cfg.gamma, cfg.penalty, self.target
        disc = self.disc
        lo, inv_w, top = disc.lo, disc.inv_width, disc.n_pitch - 1
        advance = e.advance
        x = e.reset_reading()
        s = disc.pitch_bin(x)
        terminated = truncated = False
        u = ra = ()
        k = chunk
        for length in range(1, n + 1):
            if k == chunk:  # RandomActions.pick, inlined
                u = rng.random(chunk).tolist()
                ra = rng.integers(0, n_a, chunk).tolist()
                k = 0
            if u[k] <= eps:
                eps *= shrink
                a = ra[k]
            else:
                a = pi[s]
            k += 1
            x, out, truncated = advance(V[a])
            row = q[s]
            old = row[a]
            if out:
                terminated = True
                if length - 1 <= target:  # the total reward so far: 1 per iteration inside
                    row[a] = old + alpha * (pen - old)
                    self._repair_policy(s, a, old)
                break
            s2 = int((x - lo) * inv_w)  # Discretiser.pitch_bin, inlined
            s2 = 0 if s2 < 0 else (top if s2 > top else s2)
            new = old + alpha * (1.0 + gamma * q[s2][pi[s2]] - old)
            row[a] = new
            best = pi[s]
            if a == best:
                if new < old:
                    self._repair_policy(s, a, old)
            elif new > row[best]:
                pi[s] = a
            s = s2
            if truncated:
                break
        self.epsilon = eps
        return length, terminated, truncated

    def _episode_general(self, e, episode: int, episodes: int) -> tuple[int, bool, bool]:
        """:meth:`run_episode` for any state (pitch-rate bins) and either update rule."""
        cfg = self.cfg
        n = e.scenario.max_iterations
        explore = RandomActions.for_episode(cfg, self.rng, self.epsilon, episode, episodes)
        pick = explore.pick
        q, pi, V = self.q, self.pi, cfg.actions
        alpha, gamma, pen, target = cfg.alpha, cfg.gamma, cfg.penalty, self.target
        watkins = cfg.update_rule == "watkins"
        disc = self.disc
        use_rate = disc.n_rate > 1
        lo, inv_w, top = disc.lo, disc.inv_width, disc.n_pitch - 1
        advance, rate = e.advance, e.pitch_rate
        x = e.reset_reading()
        s = disc(x, rate()) if use_rate else disc.pitch_bin(x)
        terminated = truncated = False
        for length in range(1, n + 1):
            a = pick()
            if a < 0:
                a = pi[s]
            x, out, truncated = advance(V[a])
            row = q[s]
            old = row[a]
            if out:
                terminated = True
                if length - 1 <= target:  # the total reward so far: 1 per iteration inside
                    row[a] = old + alpha * (pen - old) if watkins else old + alpha * pen
                    self._repair_policy(s, a, old)
                break
            if use_rate:
                s2 = disc(x, rate())
            else:  # Discretiser.pitch_bin, inlined
                s2 = int((x - lo) * inv_w // 1.0)
                s2 = 0 if s2 < 0 else (top if s2 > top else s2)
            tgt = 1.0 + gamma * q[s2][pi[s2]]
            row[a] = old + alpha * (tgt - old) if watkins else old + alpha * tgt
            best = pi[s]
            if a == best:
                if row[a] < old:
                    self._repair_policy(s, a, old)
            elif row[a] > row[best]:
                pi[s] = a
            s = s2
            if truncated:
                break
        self.epsilon = explore.epsilon
        return length, terminated, truncated

    def is_finite(self) -> bool:
        """False once any Q value has overflowed or become NaN."""
        return bool(np.isfinite(np.asarray(self.q)).all())

    def state_dict(self) -> dict[str, np.ndarray]:
        """Q table (states x actions), policy table and epsilon, as arrays."""
        return {
            "q": np.asarray(self.q, dtype=np.float64),
            "pi": np.asarray(self.pi, dtype=np.int64),
            "epsilon": np.asarray(self.epsilon),
        }

    def policy(self) -> GreedyQTable:
        """The greedy policy, in the controllers' call shape."""
        state = self.state_dict()
        return GreedyQTable(self.cfg, state["q"], state["pi"])


class GreedyQTable:
    """Greedy policy of a Q table, as a controller.

    With the policy table ``pi`` the agent trained with (an arg-max of Q whose ties keep
    the incumbent, random at first), this is exactly the training's greedy action; with
    ``pi=None`` it is the first arg-max of Q.
    """

    def __init__(self, cfg: QLearningConfig, q: np.ndarray, pi: np.ndarray | None = None):
        self.cfg = cfg
        self.q = np.asarray(q, dtype=np.float64)
        self.pi = None if pi is None else np.asarray(pi, dtype=np.int64)
        self.disc = Discretiser(cfg)
        self.name = f"Q-learning (alpha {cfg.alpha})"

    def reset(self) -> None:
        """Stateless."""

    def _state(self, e) -> int:
        return self.disc(e.reading(), e.physics.pitch_rate())

    def q_values(self, e) -> np.ndarray:
        """Q(s, .) of the current state."""
        return self.q[self._state(e)].copy()

    def __call__(self, e) -> float:
        s = self._state(e)
        a = int(np.argmax(self.q[s])) if self.pi is None else int(self.pi[s])
        return self.cfg.actions[a]


# ======================================================================================
# DQN
# ======================================================================================


@dataclass(frozen=True)
class DQNConfig(LearnerConfig):
    """DQN as the authors' notebook ran it (``SelfBalanceDeepRLQ.ipynb``), with the
    standard options beside it. Defaults: paper / notebook values."""

    hidden: tuple[int, ...] = (20, 20)
    """Hidden ReLU widths (paper run 1: 2 x 20; run 2 and notebook: 2 x 40)."""
    alpha: float = 0.65
    """The alpha of the blended target (paper run 1: 0.65, 0.7, 0.8; notebook 0.7)."""
    gamma: float = 0.999
    """Discount (paper run 1: 0.999; run 2 and notebook: 0.9)."""
    lr: float = 0.01
    """Adam learning rate (notebook: 0.01)."""
    loss: str = "l1"
    """``l1`` (notebook: mean absolute error; paper: "abs"), ``huber`` or ``mse``."""
    target_rule: str = "authors"
    """``authors``: Q[a] <- Q(s)[a] + alpha r at the penalty, else Q(s)[a] + alpha (r +
    gamma max Q(s')), no -Q term (notebook). ``standard``: r (terminal) or r + gamma max
    Q_target(s')."""
    target_update: int = 0
    """Episodes between target-network copies; 0 = no target network (notebook)."""
    memory: int = 1000
    """Replay capacity (notebook deque of 1000)."""
    prefill: int = 1000
    """Random-action steps stored before training (notebook: 1000)."""
    batch: int = 100
    """Minibatch size (notebook: 100)."""
    updates_per_episode: int = 1
    """Minibatches drawn at the end of each episode (notebook: one ``fit`` on one batch)."""
    fit_batch: int = 32
    """Keras ``fit`` splits a drawn minibatch into chunks of this size, one optimiser step
    each: the notebook's ``fit`` of 100 samples with Keras' default ``batch_size`` 32 is
    4 Adam steps (32, 32, 32, 4). Set to ``batch`` for one step per minibatch."""
    updates_per_step: int = 0
    """Extra optimiser steps after every iteration (standard DQN: 1; notebook: 0)."""

    kind: ClassVar[str] = "dqn"
    BOUNDS: ClassVar[dict[str, Bound]] = {
        "hidden": ListOf(POSITIVE),
        "lr": Number(0.0, lo_open=True),
        "loss": Choice(DQN_LOSSES),
        "target_rule": Choice(DQN_TARGETS),
        "memory": POSITIVE,
        "batch": POSITIVE,
        "fit_batch": POSITIVE,
        "prefill": Integer(lo=0),
        "target_update": Integer(lo=0),
        "updates_per_episode": Integer(lo=0),
        "updates_per_step": Integer(lo=0),
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.batch > self.memory:
            fail(ConfigError, "batch", self.batch, f"at most memory ({self.memory})")

    @property
    def hidden_label(self) -> str:
        """The hidden widths as the tables write them (``20x20``)."""
        return hidden_label(self.hidden)


class QNetwork(nn.Module):
    """Pitch in, ReLU hidden layers, one linear Q value per action out."""

    def __init__(self, hidden: tuple[int, ...], n_actions: int):
        super().__init__()
        layers: list[nn.Module] = []
        width = 1
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, n_actions))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Q values, shape (batch, actions), of pitch readings of shape (batch, 1)."""
        return self.net(x)


def numpy_weights(net: QNetwork) -> list[tuple[np.ndarray, np.ndarray]]:
    """(W, b) per linear layer as float64 arrays."""
    return [
        (m.weight.detach().double().numpy().copy(), m.bias.detach().double().numpy().copy())
        for m in net.net
        if isinstance(m, nn.Linear)
    ]


def numpy_forward(weights, x: np.ndarray) -> np.ndarray:
    """Q values of readings ``x`` (shape (n,)) with numpy, shape (n, actions)."""
    h = np.asarray(x, dtype=np.float64).reshape(-1, 1)
    for i, (w, b) in enumerate(weights):
        h = h @ w.T + b
        if i < len(weights) - 1:
            h = np.maximum(h, 0.0)
    return h


def greedy_segments(weights, lo: float, hi: float) -> tuple[list[float], list[int]]:
    """The exact greedy action of a 1-input ReLU network on ``[lo, hi]`` as segments.

    A ReLU network of one input is piecewise linear, so its arg-max is constant between
    the kinks of its hidden units and the crossings of its output lines. Cut points are
    collected layer by layer: the first layer's kinks are ``-b / w``; each deeper layer's
    pre-activations, evaluated at the cuts so far, are linear between them, and a sign
    change between two neighbouring cuts is a new cut. At the output, a piece whose two
    ends have the same arg-max keeps it throughout (the upper envelope of lines is
    convex), so only the other pieces get the crossings of their output lines. The
    arg-max is then evaluated at the midpoint of each piece. Returns ``(cuts, actions)``:
    the action for x is ``actions[bisect_right(cuts, x)]``; outside ``[lo, hi]`` the edge
    pieces extend. Equal to the arg-max of :func:`numpy_forward` except within rounding
    distance of a cut (``tests/test_agents.py``). It runs once per update loop of every
    run, so it is written to be cheap (about 0.1 ms for 2 x 40).
    """
    w, b = weights[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        roots = -b / w[:, 0]
    cuts = np.unique(np.concatenate(([lo, hi], roots[(roots > lo) & (roots < hi)])))
    last = len(weights) - 1
    for depth in range(1, len(weights)):
        w, b = weights[depth]
        z = _hidden_at(weights, depth - 1, cuts) @ w.T + b
        left, right = z[:-1], z[1:]
        if depth < last:  # hidden units: zero crossings
            i, j = np.nonzero((left > 0.0) != (right > 0.0))
            zl, zr = left[i, j], right[i, j]
        else:  # output lines: crossings inside the pieces whose ends disagree
            am = np.argmax(z, axis=1)
            piece = np.flatnonzero(am[:-1] != am[1:])
            p, q = _line_pairs(z.shape[1])
            lp, rp = left[piece], right[piece]
            dl, dr = lp[:, p] - lp[:, q], rp[:, p] - rp[:, q]
            ii, jj = np.nonzero((dl > 0.0) != (dr > 0.0))
            i, zl, zr = piece[ii], dl[ii, jj], dr[ii, jj]
        a, c = cuts[i], cuts[i + 1]
        root = a + (c - a) * (zl / (zl - zr))
        root = root[(root > a) & (root < c)]
        if len(root):
            cuts = np.unique(np.concatenate((cuts, root)))
    mids = 0.5 * (cuts[:-1] + cuts[1:])
    w, b = weights[-1]
    act = np.argmax(_hidden_at(weights, last - 1, mids) @ w.T + b, axis=1)
    keep = np.flatnonzero(act[1:] != act[:-1]) + 1  # merge equal neighbours
    return cuts[keep].tolist(), act[np.concatenate(([0], keep))].tolist()


@functools.cache
def _line_pairs(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i < j) of ``k`` output lines."""
    return np.triu_indices(k, 1)


def _hidden_at(weights, depth: int, x: np.ndarray) -> np.ndarray:
    """Post-activations of hidden layer ``depth`` (0-based) at readings ``x``, shape (n, width)."""
    w, b = weights[0]
    h = np.maximum(x[:, None] * w[:, 0] + b, 0.0)
    for w, b in weights[1 : depth + 1]:
        h = np.maximum(h @ w.T + b, 0.0)
    return h


class Replay:
    """Fixed-capacity ring buffer of (s, a, r, s', done) as preallocated arrays."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.s = np.zeros(capacity)
        self.a = np.zeros(capacity, dtype=np.int64)
        self.r = np.zeros(capacity)
        self.s2 = np.zeros(capacity)
        self.done = np.zeros(capacity, dtype=bool)
        self.size = 0
        self.pos = 0

    def add(self, s: float, a: int, r: float, s2: float, done: bool) -> None:
        """Stores one experience, overwriting the oldest when full (a deque of maxlen)."""
        p = self.pos
        self.s[p] = s
        self.a[p] = a
        self.r[p] = r
        self.s2[p] = s2
        self.done[p] = done
        self.pos = (p + 1) % self.capacity
        if self.size < self.capacity:
            self.size += 1

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Indices of ``n`` distinct stored experiences (``random.sample`` semantics)."""
        return rng.choice(self.size, size=n, replace=False)


def layer_shapes(hidden: tuple[int, ...], n_actions: int) -> list[tuple[int, int]]:
    """(out, in) of each linear layer of :class:`QNetwork`: pitch in, Q values out."""
    widths = (1, *hidden, n_actions)
    return list(zip(widths[1:], widths[:-1], strict=True))


def initial_parameters(
    hidden: tuple[int, ...], n_actions: int, generator: torch.Generator
) -> torch.Tensor:
    """One network's initial parameters as a flat float64 vector, drawn from ``generator``.

    PyTorch's default for ``nn.Linear`` (U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights
    and biases), layer by layer, weight then bias, in the order of :func:`layer_shapes`.
    The run's own generator draws them, so a run's weights do not depend on what else
    its process computes.
    """
    parts = []
    for out, fan_in in layer_shapes(hidden, n_actions):
        bound = 1.0 / math.sqrt(fan_in)
        for shape in ((out, fan_in), (out,)):
            t = torch.empty(shape, dtype=torch.float64).uniform_(-bound, bound, generator=generator)
            parts.append(t.reshape(-1))
    return torch.cat(parts)


def batch_key(cfg: DQNConfig) -> tuple:
    """What DQN runs must share to be trained as one batch (:class:`DQNBatch`): the
    network's shape and the minibatch computation (loss, target rule, minibatch and fit
    sizes, whether there is a target network). Everything else (alpha, gamma, lr,
    memory, exploration, the target network's period, the scenario) is per run."""
    return (
        cfg.hidden,
        len(cfg.actions),
        cfg.loss,
        cfg.target_rule,
        cfg.batch,
        cfg.fit_batch,
        cfg.target_update > 0,
    )


#: Adam's constants (PyTorch's defaults; the notebook's Keras Adam differs only in eps).
ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8


def _layers(flat: torch.Tensor, shapes) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(W (R, out, in), b (R, out)) views of each layer into stacked parameters (R, P)."""
    n, off, out = flat.shape[0], 0, []
    for o, i in shapes:
        w = flat[:, off : off + o * i].view(n, o, i)
        off += o * i
        out.append((w, flat[:, off : off + o]))
        off += o
    return out


def _forward(layers, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Q values (R, n, A) of stacked networks for inputs ``x`` (R, n, 1), and each
    layer's input (what the backward pass needs).

    The first layer (one input) is an elementwise product; the others are ``bmm``, then
    the bias added and ReLU applied in place. Each run's numbers come from its own slice
    only, in the same operations whatever the batch (``tests/test_batch.py`` checks
    alone = in a batch, bit for bit).
    """
    w, b = layers[0]
    z = (x * w.transpose(1, 2)).add_(b.unsqueeze(1))
    hs = [x]
    for w, b in layers[1:]:
        h = z.relu_()
        hs.append(h)
        z = torch.bmm(h, w.transpose(1, 2)).add_(b.unsqueeze(1))
    return z, hs


def _loss_and_grad(loss: str, q: torch.Tensor, y: torch.Tensor):
    """Per-run mean loss (R,) and its gradient with respect to ``q`` (R, n, A)."""
    d = q - y
    count = d.shape[1] * d.shape[2]
    if loss == "l1":
        ell, g = d.abs(), d.sign()
    elif loss == "huber":  # SmoothL1Loss, beta 1: its derivative is d clipped to +-1
        ad = d.abs()
        ell = torch.where(ad < 1.0, 0.5 * d * d, ad - 0.5)
        g = d.clamp(-1.0, 1.0)
    else:
        ell, g = d * d, 2.0 * d
    return ell.sum((1, 2)) / count, g / count


_relu_backward = torch.ops.aten.threshold_backward.default


def _backward(layers, hs, dq: torch.Tensor) -> torch.Tensor:
    """Gradients of stacked networks (R, P), by hand: the chain rule through ReLU layers."""
    n = dq.shape[0]
    parts: list[torch.Tensor] = []
    d = dq
    for k in range(len(layers) - 1, -1, -1):
        parts += [d.sum(1), torch.bmm(d.transpose(1, 2), hs[k]).reshape(n, -1)]
        if k:  # through layer k's weights, then ReLU's derivative (0 where z <= 0)
            d = _relu_backward(torch.bmm(d, layers[k][0]), hs[k], 0.0)
    return torch.cat(parts[::-1], dim=1)


class DQNBatch:
    """The networks of several DQN runs of one :func:`batch_key`, trained as one computation.

    Every run keeps its own replay memory, random generator, exploration and greedy
    segments (:class:`DQNAgent`); only its network lives here, as one row of stacked
    parameters (R, P), with its Adam moments, its Adam step count and its target
    network. A minibatch update of several runs is one batched torch computation: each
    run samples its own minibatch from its own memory with its own generator, the
    targets and the fit chunks are computed for all of them at once with ``bmm``, the
    gradients by hand (:func:`_backward`) and Adam over the stacked parameters with each
    run's step count and learning rate. Every operation acts on each run's slice alone
    and is elementwise, a reduction along a run's own axis or one ``bmm`` item, so a
    run's numbers do not depend on which batch computed it (tested bit for bit).

    A lone :class:`DQNAgent` is a batch of 1; :meth:`join` stacks agents into one batch,
    :meth:`leave` takes runs out (each gets a batch of 1 again).
    """

    def __init__(self, agents: Sequence[DQNAgent], rows: Sequence[dict]):
        key = batch_key(agents[0].cfg)
        if any(batch_key(a.cfg) != key for a in agents):
            raise ValueError("the runs of a batch must share network shape and minibatch recipe")
        cfg = agents[0].cfg
        self.shapes = layer_shapes(cfg.hidden, len(cfg.actions))
        self.loss, self.rule = cfg.loss, cfg.target_rule
        self.batch, self.fit_batch = cfg.batch, cfg.fit_batch
        self.agents = list(agents)
        self.flat = torch.stack([r["flat"] for r in rows])
        self.m = torch.stack([r["m"] for r in rows])
        self.v = torch.stack([r["v"] for r in rows])
        self.target = torch.stack([r["target"] for r in rows]) if cfg.target_update else None
        self.adam_steps = [r["adam_steps"] for r in rows]
        for i, a in enumerate(self.agents):
            a.batch, a.row = self, i
        self._per_run()

    def _per_run(self) -> None:
        self.gamma = _column([a.cfg.gamma for a in self.agents])
        self.alpha = _column([a.cfg.alpha for a in self.agents])
        self.flat_np = self.flat.numpy()

    @classmethod
    def alone(cls, agent: DQNAgent, flat: torch.Tensor) -> DQNBatch:
        """A batch of one new run with initial parameters ``flat`` (P,)."""
        zero = torch.zeros_like(flat)
        row = {"flat": flat, "m": zero, "v": zero.clone(), "target": flat.clone(), "adam_steps": 0}
        return cls([agent], [row])

    def row_state(self, i: int) -> dict:
        """Run ``i``'s parameters, Adam moments, target network and step count (copies)."""
        target = self.target[i].clone() if self.target is not None else None
        return {
            "flat": self.flat[i].clone(),
            "m": self.m[i].clone(),
            "v": self.v[i].clone(),
            "target": target,
            "adam_steps": self.adam_steps[i],
        }

    @classmethod
    def join(cls, agents: Sequence[DQNAgent]) -> DQNBatch:
        """One batch of ``agents`` (each leaves the batch it was in), in this order."""
        return cls(agents, [a.batch.row_state(a.row) for a in agents])

    def leave(self, gone: Sequence[DQNAgent]) -> None:
        """Takes runs out of the batch; each keeps its state in a batch of its own."""
        gone_ids = {id(a) for a in gone}
        keep = [a for a in self.agents if id(a) not in gone_ids]
        for a in gone:
            DQNBatch([a], [self.row_state(a.row)])
        if not keep:
            self.agents = []
            return
        idx = torch.tensor([a.row for a in keep])
        self.flat, self.m, self.v = self.flat[idx], self.m[idx], self.v[idx]
        if self.target is not None:
            self.target = self.target[idx]
        self.adam_steps = [self.adam_steps[a.row] for a in keep]
        self.agents = keep
        for i, a in enumerate(keep):
            a.row = i
        self._per_run()

    # --- per run ---------------------------------------------------------------------------
    def numpy_weights(self, i: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """(W, b) per layer of run ``i`` as numpy views (valid until the next update)."""
        flat, off, out = self.flat_np[i], 0, []
        for o, k in self.shapes:
            w = flat[off : off + o * k].reshape(o, k)
            off += o * k
            out.append((w, flat[off : off + o]))
            off += o
        return out

    def state_dict(self, i: int) -> dict[str, torch.Tensor]:
        """Run ``i``'s network as :class:`QNetwork`'s state dict (``net.0.weight``, ...)."""
        out = {}
        for k, (w, b) in enumerate(self.numpy_weights(i)):
            out[f"net.{2 * k}.weight"] = torch.from_numpy(w.copy())
            out[f"net.{2 * k}.bias"] = torch.from_numpy(b.copy())
        return out

    def load_state_dict(self, i: int, state: dict) -> None:
        """Sets run ``i``'s network (and its target network) from a QNetwork state dict."""
        parts = []
        for k in range(len(self.shapes)):
            parts += [state[f"net.{2 * k}.weight"].reshape(-1), state[f"net.{2 * k}.bias"]]
        self.flat[i] = torch.cat(parts).to(torch.float64)
        if self.target is not None:
            self.target[i] = self.flat[i]

    def is_finite(self, i: int) -> bool:
        """False once any weight of run ``i`` is non-finite."""
        return bool(torch.isfinite(self.flat[i]).all())

    def copy_target(self, agents: Sequence[DQNAgent]) -> None:
        """The target network of each run in ``agents`` becomes its current network."""
        for a in agents:
            self.target[a.row] = self.flat[a.row]

    # --- updates ---------------------------------------------------------------------------
    def update(self, agents: Sequence[DQNAgent], counts: Sequence[int]) -> None:
        """``counts[i]`` minibatch updates for ``agents[i]`` (those whose memory holds a
        minibatch), all runs' k-th updates as one computation; then the greedy segments
        of every updated run whose weights are finite."""
        todo = [
            (a, n)
            for a, n in zip(agents, counts, strict=True)
            if n > 0 and a.memory.size >= a.cfg.batch
        ]
        if not todo:
            return
        todo.sort(key=lambda t: t[0].row)
        counts = {n for _, n in todo}
        if len(counts) == 1:  # the usual case: every run's minibatches drawn up front
            members = [a for a, _ in todo]
            drawn = self.minibatches(members, counts.pop())
            for batch in zip(*drawn, strict=True):
                self.train_step(members, batch)
        else:
            for k in range(max(n for _, n in todo)):
                self.train_step([a for a, n in todo if n > k])
        for a, _ in todo:
            if a.is_finite():
                a._refresh_policy()

    def minibatches(self, agents: Sequence[DQNAgent], n: int) -> tuple[torch.Tensor, ...]:
        """``n`` minibatches of each run, drawn as :meth:`minibatch` draws them one at a
        time (each run's generator, in order: nothing else draws from it between the
        updates of one loop): s, a, r, s', done, each (n, R, batch)."""
        size = self.batch
        fields = [[], [], [], [], []]
        for ag in agents:
            mem = ag.memory
            j = np.stack([mem.sample(ag.rng, size) for _ in range(n)])
            for out, f in zip(fields, (mem.s, mem.a, mem.r, mem.s2, mem.done), strict=True):
                out.append(f[j])
        return tuple(torch.from_numpy(np.stack(f, axis=1)) for f in fields)

    def minibatch(self, agents: Sequence[DQNAgent]) -> tuple[torch.Tensor, ...]:
        """Each run's sampled experiences, stacked: s, a, r, s', done, each (R, batch)."""
        n, size = len(agents), self.batch
        s, s2, r = np.empty((n, size)), np.empty((n, size)), np.empty((n, size))
        act = np.empty((n, size), dtype=np.int64)
        done = np.empty((n, size), dtype=bool)
        for i, ag in enumerate(agents):
            mem = ag.memory
            j = mem.sample(ag.rng, size)
            s[i], act[i], r[i], s2[i], done[i] = (
                mem.s[j],
                mem.a[j],
                mem.r[j],
                mem.s2[j],
                mem.done[j],
            )
        return tuple(map(torch.from_numpy, (s, act, r, s2, done)))

    def targets(self, rows: torch.Tensor | None, batch: tuple) -> tuple:
        """Inputs (R, n, 1), target Q rows (R, n, A) of a minibatch (Algorithm 2), and
        the forward pass of the current networks on the inputs (pre-activations and
        layer inputs), which the fit's first chunk reuses: one forward pass computes
        Q(s) and the bootstrap values (the networks and the target networks stacked,
        or s and s' stacked when there is no target network)."""
        s, act, r, s2, done = batch
        flat = self.flat if rows is None else self.flat[rows]
        gamma = self.gamma if rows is None else self.gamma[rows]
        x, x2 = s.unsqueeze(2), s2.unsqueeze(2)
        n, size = s.shape
        if self.target is None:  # bootstrap from the network itself
            q, hs = _forward(_layers(flat, self.shapes), torch.cat((x, x2), dim=1))
            q, q2, hs = q[:, :size], q[:, size:], [h[:, :size] for h in hs]
        else:
            tgt = self.target if rows is None else self.target[rows]
            both = torch.cat((flat, tgt))
            q, hs = _forward(_layers(both, self.shapes), torch.cat((x, x2)))
            q, q2, hs = q[:n], q[n:], [h[:n] for h in hs]
        ret = torch.where(done, r, r + gamma * q2.amax(2))
        a = act.unsqueeze(2)
        if self.rule == "authors":
            alpha = self.alpha if rows is None else self.alpha[rows]
            val = q.gather(2, a) + alpha.unsqueeze(2) * ret.unsqueeze(2)
        else:
            val = ret.unsqueeze(2)
        return x, q.scatter(2, a, val), (q, hs)

    def train_step(self, agents: Sequence[DQNAgent], batch: tuple | None = None) -> None:
        """One minibatch update of each run in ``agents`` (sorted by row), fitted in
        ``fit_batch`` chunks with one Adam step each (Keras' ``fit``); ``batch``: the
        runs' minibatch if already drawn (else :meth:`minibatch` draws it)."""
        full = len(agents) == len(self.agents)
        rows = None if full else torch.tensor([a.row for a in agents])
        if batch is None:
            batch = self.minibatch(agents)
        # Targets from the weights before the fit, as Keras computes them.
        x, y, (q, hs) = self.targets(rows, batch)
        flat, m, v = (
            (self.flat, self.m, self.v) if full else (t[rows] for t in (self.flat, self.m, self.v))
        )
        layers = _layers(flat, self.shapes)
        b1, b2 = ADAM_BETAS
        fit = self.fit_batch
        total = torch.zeros(len(agents), dtype=torch.float64)
        for start in range(0, self.batch, fit):
            chunk = slice(start, start + fit)
            if start:  # the first chunk's forward pass is the targets' (same weights)
                q, hs = _forward(layers, x[:, chunk])
            else:
                q, hs = q[:, chunk], [h[:, chunk] for h in hs]
            loss, dq = _loss_and_grad(self.loss, q, y[:, chunk])
            g = _backward(layers, hs, dq)
            total += loss * dq.shape[1]
            corr, lr = [], []
            for a in agents:
                t = self.adam_steps[a.row] = self.adam_steps[a.row] + 1
                corr.append(math.sqrt(1.0 - b2**t))
                lr.append(a.cfg.lr / (1.0 - b1**t))
            # Adam in elementary operations (no fused kernels: each element is rounded
            # the same way wherever it sits in the stacked tensor).
            m.mul_(b1).add_(g * (1.0 - b1))
            v.mul_(b2).add_(g * g * (1.0 - b2))
            denom = v.sqrt().div_(_column(corr)).add_(ADAM_EPS)
            flat.sub_(m.div(denom).mul_(_column(lr)))
        if not full:
            self.flat[rows], self.m[rows], self.v[rows] = flat, m, v
        for a, value in zip(agents, (total / self.batch).tolist(), strict=True):
            a.loss = value
            a.steps += 1


def _column(values: list[float]) -> torch.Tensor:
    """Per-run scalars as a float64 column (R, 1)."""
    return torch.tensor(values, dtype=torch.float64).unsqueeze(1)


class DQNAgent:
    """DQN with the authors' recipe by default; greedy actions from exact segments.

    The agent simulates its episodes (its environment, replay memory, exploration and
    generator are its own); its network is one row of a :class:`DQNBatch` (a batch of 1
    unless the training loop stacked it with other runs), which does its minibatch
    updates. ``generator`` draws the initial weights (default: seeded from ``rng``).
    """

    def __init__(
        self,
        cfg: DQNConfig,
        rng: np.random.Generator,
        max_iterations: int,
        limit: float,
        generator: torch.Generator | None = None,
    ):
        self.cfg = cfg
        self.rng = rng
        if generator is None:
            generator = torch.Generator().manual_seed(int(rng.integers(2**63)))
        self.memory = Replay(cfg.memory)
        self.epsilon = cfg.exploration.start
        self.target = float(max_iterations if cfg.target is None else cfg.target)
        self.limit = limit
        self.loss = float("nan")
        self.steps = 0
        self.batch: DQNBatch
        self.row = 0
        DQNBatch.alone(self, initial_parameters(cfg.hidden, len(cfg.actions), generator))
        self._refresh_policy()

    def _refresh_policy(self) -> None:
        self.cuts, self.acts = greedy_segments(
            self.batch.numpy_weights(self.row), -self.limit, self.limit
        )

    def greedy(self, x: float) -> int:
        """Greedy action index for reading ``x`` (exact, from the current weights)."""
        return self.acts[bisect.bisect_right(self.cuts, x)]

    def prefill(self, e) -> None:
        """Stores ``cfg.prefill`` random-action steps, as the notebook did before training."""
        n_a = len(self.cfg.actions)
        x = e.reset_reading()
        for _ in range(self.cfg.prefill):
            a = int(self.rng.integers(n_a))
            x2, out, trunc = e.advance(self.cfg.actions[a])
            self.memory.add(x, a, self.cfg.penalty if out else 1.0, x2, out)
            x = e.reset_reading() if (out or trunc) else x2

    def simulate(self, e, episode: int, episodes: int) -> tuple[int, bool, bool]:
        """One episode of Algorithm 2 without the end-of-episode updates (the batch's
        :meth:`end_episode`); ``updates_per_step`` updates still happen after each step."""
        cfg = self.cfg
        if episode == 0 and cfg.prefill:
            self.prefill(e)
        if not cfg.updates_per_step and kernel.applies(e):
            return self._simulate_c(e, episode, episodes)
        n = e.scenario.max_iterations
        explore = RandomActions.for_episode(cfg, self.rng, self.epsilon, episode, episodes)
        pick = explore.pick
        V, cuts, acts, pen, target = cfg.actions, self.cuts, self.acts, cfg.penalty, self.target
        bis = bisect.bisect_right
        add, advance = self.memory.add, e.advance
        per_step = cfg.updates_per_step
        x = e.reset_reading()
        terminated = truncated = False
        for length in range(1, n + 1):
            a = pick()
            if a < 0:
                a = acts[bis(cuts, x)]
            x2, out, truncated = advance(V[a])
            if out:
                terminated = True
                if length - 1 <= target:  # the total reward so far, as in Q-learning
                    add(x, a, pen, x2, True)
                break
            add(x, a, 1.0, x2, False)
            x = x2
            if per_step:
                self.update(per_step)
                cuts, acts = self.cuts, self.acts
            if truncated:
                break
        self.epsilon = explore.epsilon
        return length, terminated, truncated

    def _simulate_c(self, e, episode: int, episodes: int):
        """:meth:`simulate` in C (:mod:`replication.kernel`) for a recipe without
        per-step updates: the same draws, physics and replay memory."""
        cfg, m = self.cfg, self.memory
        ep = kernel.start(e, cfg, self.epsilon, episode, episodes, self.target)
        cuts = np.array(self.cuts, dtype=np.float64)
        acts = np.array(self.acts, dtype=np.int64)
        ep.cuts, ep.acts, ep.n_cuts = cuts.ctypes.data, acts.ctypes.data, len(cuts)
        ep.ms, ep.mr, ep.ms2 = m.s.ctypes.data, m.r.ctypes.data, m.s2.ctypes.data
        ep.ma, ep.mdone = m.a.ctypes.data, m.done.ctypes.data
        ep.capacity, ep.pos, ep.size = m.capacity, m.pos, m.size
        kernel.run(e, ep, kernel.get().dqn_episode, self.rng, len(cfg.actions), RANDOM_CHUNK)
        m.pos, m.size, self.epsilon = ep.pos, ep.size, ep.eps
        return ep.length, ep.status == 1, ep.status == 2

    def end_episode(self, episode: int) -> None:
        """``updates_per_episode`` updates, then the target network's copy when due."""
        end_episode([self], episode)

    def run_episode(self, e, episode: int, episodes: int) -> tuple[int, bool, bool]:
        """One episode of Algorithm 2, then ``updates_per_episode`` optimiser steps."""
        out = self.simulate(e, episode, episodes)
        self.end_episode(episode)
        return out

    def update(self, n: int) -> None:
        """``n`` minibatch updates, then the greedy segments of the new weights."""
        self.batch.update([self], [n])

    def train_step(self) -> None:
        """One minibatch of the replay memory, fitted in ``fit_batch`` chunks."""
        if self.memory.size >= self.cfg.batch:
            self.batch.train_step([self])

    def targets(self, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """(inputs (n, 1), target Q rows (n, A)) of the stored experiences ``idx``."""
        m = self.memory
        batch = tuple(torch.from_numpy(f[idx][None]) for f in (m.s, m.a, m.r, m.s2, m.done))
        rows = torch.tensor([self.row])
        x, y, _ = self.batch.targets(rows, batch)
        return x[0], y[0]

    @property
    def adam_steps(self) -> int:
        """Optimiser steps taken (one per fit chunk)."""
        return self.batch.adam_steps[self.row]

    def is_finite(self) -> bool:
        """False once any weight, or the loss of a step taken, is non-finite."""
        if self.steps and not math.isfinite(self.loss):
            return False
        return self.batch.is_finite(self.row)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The network as :class:`QNetwork`'s state dict (``torch.load(weights_only=True)``)."""
        return self.batch.state_dict(self.row)

    def load_state_dict(self, state: dict) -> None:
        """Sets the network (and the target network) from a QNetwork state dict."""
        self.batch.load_state_dict(self.row, state)
        self._refresh_policy()

    def policy(self) -> GreedyDQN:
        """The greedy policy, in the controllers' call shape."""
        return GreedyDQN(self.cfg, self.state_dict())


def end_episode(agents: Sequence[DQNAgent], episode: int) -> None:
    """The end of episode ``episode`` for DQN runs of one batch: their
    ``updates_per_episode`` updates as one computation, then the target-network copies
    that are due."""
    if not agents:
        return
    batch = agents[0].batch
    batch.update(agents, [a.cfg.updates_per_episode for a in agents])
    due = [a for a in agents if a.cfg.target_update and (episode + 1) % a.cfg.target_update == 0]
    if due:
        batch.copy_target(due)


class GreedyDQN:
    """Greedy policy of a trained Q network, as a controller."""

    def __init__(self, cfg: DQNConfig, state_dict: dict):
        self.cfg = cfg
        net = QNetwork(cfg.hidden, len(cfg.actions)).double()
        net.load_state_dict(state_dict)
        self.weights = numpy_weights(net)
        self.name = f"DQN {cfg.hidden_label} (alpha {cfg.alpha}, gamma {cfg.gamma})"

    def reset(self) -> None:
        """Stateless."""

    def q_values(self, e) -> np.ndarray:
        """Q(s, .) of the current reading."""
        return numpy_forward(self.weights, np.array([e.reading()]))[0]

    def __call__(self, e) -> float:
        return self.cfg.actions[int(np.argmax(self.q_values(e)))]


#: The standard DQN options beside the authors' recipe (used by the learning checks, the
#: benchmark and the report's comparison): a target network copied every 5 episodes,
#: Watkins-style targets ``r + gamma max Q_target(s')``, Huber loss, 20 minibatches of
#: 100 per episode, one optimiser step per minibatch.
STANDARD_DQN: dict = {
    "target_rule": "standard",
    "loss": "huber",
    "target_update": 5,
    "updates_per_episode": 20,
    "fit_batch": 100,
}

AGENTS = {"qlearning": QLearningConfig, "dqn": DQNConfig}


def make_config(kind: str, **fields) -> QLearningConfig | DQNConfig:
    """An agent config by kind name (``qlearning`` or ``dqn``) and field names."""
    Choice(tuple(AGENTS)).check("kind", kind, ConfigError)
    cls = AGENTS[kind]
    check_names(fields, sorted(cls.__dataclass_fields__), ConfigError, f"{kind} field(s)")
    if isinstance(fields.get("exploration"), dict):
        names = sorted(Exploration.__dataclass_fields__)
        check_names(fields["exploration"], names, ConfigError, "exploration field(s)")
        fields["exploration"] = Exploration(**fields["exploration"])
    for name in ("actions", "hidden", "rate_edges"):
        if name in fields and isinstance(fields[name], list):
            fields[name] = tuple(fields[name])
    return cls(**fields)
