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
import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from replication.env import PAPER_ACTIONS
from replication.validation import (
    ALPHA,
    GAMMA,
    POSITIVE,
    Bound,
    Choice,
    ConfigError,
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
            return self._episode_pitch_only(e, episode, episodes)
        return self._episode_general(e, episode, episodes)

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
    the kinks of its hidden units and the crossings of its output lines. Candidate cut
    points are collected layer by layer (each layer's pre-activations are linear in x
    between the previous cut points); the arg-max is then evaluated with
    :func:`numpy_forward` at the midpoint of each piece. Returns ``(cuts, actions)``:
    the action for x is ``actions[bisect_right(cuts, x)]``; outside ``[lo, hi]`` the edge
    pieces extend. Equal to the arg-max of :func:`numpy_forward` except within rounding
    distance of a cut (``tests/test_agents.py``).
    """
    cuts = np.array([lo, hi])
    for depth in range(len(weights)):
        # Pre-activations of layer ``depth`` are linear on each piece: slope and offset
        # from the two ends, zero crossings inside become new cuts.
        mids = 0.5 * (cuts[:-1] + cuts[1:])
        pre = _preactivations(weights, depth, np.concatenate([cuts[:-1], cuts[1:]]))
        n = len(mids)
        left, right = pre[:n], pre[n:]
        a, b = cuts[:-1, None], cuts[1:, None]
        slope = (right - left) / np.where(b - a > 0, b - a, 1.0)
        new = []
        if depth < len(weights) - 1:
            with np.errstate(divide="ignore", invalid="ignore"):
                root = a - left / slope
            ok = np.isfinite(root) & (root > a) & (root < b)
            new.append(root[ok])
        else:
            # Output lines: pairwise crossings within each piece.
            k = left.shape[1]
            i, j = np.triu_indices(k, 1)
            dl = left[:, i] - left[:, j]
            ds = slope[:, i] - slope[:, j]
            with np.errstate(divide="ignore", invalid="ignore"):
                root = a - dl / ds
            ok = np.isfinite(root) & (root > a) & (root < b)
            new.append(root[ok])
        cuts = np.unique(np.concatenate([cuts, *new]))
    mids = 0.5 * (cuts[:-1] + cuts[1:])
    act = np.argmax(numpy_forward(weights, mids), axis=1)
    keep = np.flatnonzero(np.diff(act)) + 1  # merge equal neighbours
    return cuts[keep].tolist(), act[np.concatenate([[0], keep])].tolist()


def _preactivations(weights, depth: int, x: np.ndarray) -> np.ndarray:
    h = np.asarray(x, dtype=np.float64).reshape(-1, 1)
    for i, (w, b) in enumerate(weights[: depth + 1]):
        h = h @ w.T + b
        if i < depth:
            h = np.maximum(h, 0.0)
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


class DQNAgent:
    """DQN with the authors' recipe by default; greedy actions from exact segments."""

    def __init__(self, cfg: DQNConfig, rng: np.random.Generator, max_iterations: int, limit: float):
        self.cfg = cfg
        self.rng = rng
        self.net = QNetwork(cfg.hidden, len(cfg.actions)).double()
        self.target_net = (
            QNetwork(cfg.hidden, len(cfg.actions)).double() if cfg.target_update else None
        )
        if self.target_net is not None:
            self.target_net.load_state_dict(self.net.state_dict())
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr)
        self.loss_fn = {"l1": nn.L1Loss(), "huber": nn.SmoothL1Loss(), "mse": nn.MSELoss()}[
            cfg.loss
        ]
        self.memory = Replay(cfg.memory)
        self.epsilon = cfg.exploration.start
        self.target = float(max_iterations if cfg.target is None else cfg.target)
        self.limit = limit
        self.loss = float("nan")
        self.steps = 0
        self._refresh_policy()

    def _refresh_policy(self) -> None:
        self.weights = numpy_weights(self.net)
        self.cuts, self.acts = greedy_segments(self.weights, -self.limit, self.limit)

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

    def run_episode(self, e, episode: int, episodes: int) -> tuple[int, bool, bool]:
        """One episode of Algorithm 2, then ``updates_per_episode`` optimiser steps."""
        cfg = self.cfg
        if episode == 0 and cfg.prefill:
            self.prefill(e)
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
        self.update(cfg.updates_per_episode)
        if self.target_net is not None and (episode + 1) % cfg.target_update == 0:
            self.target_net.load_state_dict(self.net.state_dict())
        return length, terminated, truncated

    def targets(self, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """(inputs, target Q rows) of the stored experiences ``idx`` (Algorithm 2)."""
        cfg, m = self.cfg, self.memory
        s = torch.from_numpy(m.s[idx]).unsqueeze(1)
        s2 = torch.from_numpy(m.s2[idx]).unsqueeze(1)
        r = torch.from_numpy(m.r[idx])
        done = torch.from_numpy(m.done[idx])
        a = torch.from_numpy(m.a[idx])
        with torch.no_grad():
            q = self.net(s)
            boot_net = self.target_net if self.target_net is not None else self.net
            q_next = boot_net(s2).max(dim=1).values
            ret = torch.where(done, r, r + cfg.gamma * q_next)
            rows = torch.arange(len(idx))
            y = q.clone()
            if cfg.target_rule == "authors":
                y[rows, a] = q[rows, a] + cfg.alpha * ret
            else:
                y[rows, a] = ret
        return s, y

    def update(self, n: int) -> None:
        """``n`` minibatch updates, then the greedy segments of the new weights."""
        if n <= 0 or self.memory.size < self.cfg.batch:
            return
        for _ in range(n):
            self.train_step()
        if self.is_finite():
            self._refresh_policy()

    def train_step(self) -> None:
        """One minibatch of the replay memory, fitted in ``fit_batch`` chunks."""
        if self.memory.size < self.cfg.batch:
            return
        idx = self.memory.sample(self.rng, self.cfg.batch)
        s, y = self.targets(idx)  # targets from the weights before the fit, as Keras does
        total = 0.0
        for start in range(0, len(idx), self.cfg.fit_batch):
            chunk = slice(start, start + self.cfg.fit_batch)
            self.opt.zero_grad()
            loss = self.loss_fn(self.net(s[chunk]), y[chunk])
            loss.backward()
            self.opt.step()
            total += float(loss.detach()) * len(s[chunk])
        self.loss = total / len(idx)
        self.steps += 1

    def is_finite(self) -> bool:
        """False once any weight, or the loss of a step taken, is non-finite."""
        if self.steps and not math.isfinite(self.loss):
            return False
        return all(bool(torch.isfinite(p).all()) for p in self.net.parameters())

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The network's state dict (load with ``torch.load(weights_only=True)``)."""
        return {k: v.detach().clone() for k, v in self.net.state_dict().items()}

    def policy(self) -> GreedyDQN:
        """The greedy policy, in the controllers' call shape."""
        return GreedyDQN(self.cfg, self.state_dict())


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
        fields["exploration"] = Exploration(**fields["exploration"])
    for name in ("actions", "hidden", "rate_edges"):
        if name in fields and isinstance(fields[name], list):
            fields[name] = tuple(fields[name])
    return cls(**fields)
