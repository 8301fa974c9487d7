"""Tabular Q-learning, Algorithm 1 of the paper, with its discretiser, actions and penalty.

Algorithm 1 as printed, and how it is read here:

* reward 1 for an iteration that stays inside the limit, bootstrapped with
  ``gamma * Q(s', pi(s'))``;
* leaving the limit: if the episode's total reward so far is ``<= target``, reward =
  ``penalty`` (-100) and Q(s, a) is updated toward it with no bootstrap (the episode
  ends, as in Algorithm 2's ``Q_pred <- reward``); otherwise ("Passed") no update;
* the update rule is selectable: ``watkins`` ``Q <- Q + alpha (target - Q)`` or
  ``paper`` ``Q <- Q + alpha target``, Eq. (1) exactly as printed (it has no fixed point
  and grows without bound; runs whose values overflow are reported as diverged);
* the policy pi is a table initialised with random actions ("random actions were
  specified for every state in the policy"); after each update pi(s) becomes the
  arg-max of Q(s, .), an incumbent action keeping ties.

The rule itself is :func:`replication.world.loops.q_update` (:meth:`QLearningAgent.update`
calls it), the episode :func:`replication.world.loops.q_episode`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from replication.learners.common import Episode, LearnerConfig
from replication.validation import PITCH_BINS, Bound, Choice, ListOf, Number
from replication.world import loops

UPDATE_RULES = ("watkins", "paper")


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
        "pitch_bins": PITCH_BINS,
        "pitch_range": Number(0.0, lo_open=True),
        "rate_edges": ListOf(Number(), min_len=0, increasing=True),
    }

    @property
    def n_states(self) -> int:
        """Size of the discrete state space."""
        return self.pitch_bins * (len(self.rate_edges) + 1)


class Discretiser:
    """The paper's pitch bins (optionally times pitch-rate bins), as the loops see them.

    Pitch bin ``i`` covers ``[lo + i w, lo + (i + 1) w)`` with ``lo = -pitch_range`` and
    ``w = 2 pitch_range / pitch_bins`` (1 degree for the paper's 20 bins over +-10);
    readings below ``lo`` go to bin 0 and at or above ``+pitch_range`` to the last bin.
    Rate bin ``j`` is ``bisect_right(rate_edges, rate)``. State = ``i * n_rate + j``
    (:func:`replication.world.loops.q_state`). ``table`` is the
    :data:`~replication.world.loops.QTABLE` record the loops read: the bins and the rule.
    """

    def __init__(self, cfg: QLearningConfig):
        self.table = loops.record_array(loops.QTABLE)
        t = loops.fields(self.table)
        t.alpha, t.gamma, t.watkins = cfg.alpha, cfg.gamma, cfg.update_rule == "watkins"
        t.lo = -cfg.pitch_range
        t.inv_w = cfg.pitch_bins / (2.0 * cfg.pitch_range)
        t.top = cfg.pitch_bins - 1
        t.n_rate = len(cfg.rate_edges) + 1
        self.edges = np.asarray(cfg.rate_edges, dtype=np.float64)

    def __call__(self, x: float, rate: float = 0.0) -> int:
        """State index of (pitch reading, pitch rate)."""
        return int(loops.q_state(self.table, self.edges, x, rate))


class QLearningAgent:
    """Tabular Q-learning with the paper's discretiser, actions and penalty."""

    def __init__(self, cfg: QLearningConfig, rng: np.random.Generator, max_iterations: int):
        self.cfg = cfg
        self.rng = rng
        self.disc = Discretiser(cfg)
        n_s, n_a = cfg.n_states, len(cfg.actions)
        self.q = np.zeros((n_s, n_a))
        self.pi = rng.integers(0, n_a, n_s).astype(np.int64)
        self.epsilon = cfg.exploration.start
        self.goal_return = float(max_iterations if cfg.goal_return is None else cfg.goal_return)
        self.loss = float("nan")

    def update(self, s: int, a: int, reward: float, s_next: int | None) -> None:
        """One update of Q(s, a) as Algorithm 1 reads; ``s_next=None`` is the terminal
        (penalty) update (:func:`replication.world.loops.q_update`)."""
        loops.q_update(
            self.disc.table, self.q, self.pi, s, a, reward, -1 if s_next is None else s_next
        )

    def run_episode(self, e, episode: int, episodes: int) -> tuple[int, bool, bool]:
        """One training episode on environment ``e``; returns (length, terminated, truncated)."""
        run = Episode(e, self.cfg, self.rng, self.epsilon, episode, episodes, self.goal_return)
        run.ep.s = self.disc(run.ep.x, e.pitch_rate())
        run.run(loops.q_episode, self.disc.table, self.q, self.pi, self.disc.edges)
        self.epsilon = float(run.ep.eps)
        return run.outcome()

    def is_finite(self) -> bool:
        """False once any Q value has overflowed or become NaN."""
        return bool(np.isfinite(self.q).all())

    def state_dict(self) -> dict[str, np.ndarray]:
        """Q table (states x actions), policy table and epsilon, as arrays."""
        return {
            "q": self.q.copy(),
            "pi": self.pi.copy(),
            "epsilon": np.asarray(self.epsilon),
        }

    def policy(self) -> GreedyQTable:
        """The greedy policy, in the controllers' call shape (the trained pi)."""
        return GreedyQTable(self.cfg, self.q.copy(), self.pi.copy())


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
