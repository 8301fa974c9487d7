"""DQN, Algorithm 2 of the paper, as the authors' notebook ran it, with the standard options
beside it; greedy actions from the network's exact greedy segments.

The agent simulates its episodes (:func:`replication.world.loops.dqn_episode`: its
environment, replay memory, exploration and generator are its own); its network is one
row of a :class:`~replication.learners.networks.StackedNetworks` (a stack of 1 unless the
training loop stacked it with other runs: :func:`join`), which does the minibatch
updates from the arrays each agent draws from its own memory (:func:`update`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import torch

from replication.learners.common import Episode, LearnerConfig
from replication.learners.networks import (
    StackedNetworks,
    batch_key,
    hidden_label,
    initial_parameters,
    weights_of,
)
from replication.validation import (
    COUNT,
    MEMORY,
    POSITIVE,
    WIDTH,
    Bound,
    Choice,
    ConfigError,
    ListOf,
    Number,
    fail,
)
from replication.world import loops

DQN_TARGETS = ("authors", "standard")
DQN_LOSSES = ("l1", "huber", "mse")
PREFILL_MODES = ("notebook", "reset")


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
    prefill_mode: str = "notebook"
    """How the pre-fill stores them. ``notebook``: as the authors' cell 22 did: after one
    first scaled transition, every state it stores is the raw quaternion y
    (``Robot.y_angle``, not times 180/3.14), compared with the scaled limit, so every
    reward is +1, nothing is terminal and the walk never resets (its printed memory: all
    1000 rewards 1, states about 1/57 of the training readings). ``reset``: the readings
    the agent trains on, -100 and a reset on leaving the limit (what the notebook meant)."""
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
        "hidden": ListOf(WIDTH),
        "lr": Number(0.0, lo_open=True),
        "loss": Choice(DQN_LOSSES),
        "target_rule": Choice(DQN_TARGETS),
        "memory": MEMORY,
        "batch": POSITIVE,
        "fit_batch": POSITIVE,
        "prefill": COUNT,
        "prefill_mode": Choice(PREFILL_MODES),
        "target_update": COUNT,
        "updates_per_episode": COUNT,
        "updates_per_step": COUNT,
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.batch > self.memory:
            fail(ConfigError, "batch", self.batch, f"at most memory ({self.memory})")

    @property
    def hidden_label(self) -> str:
        """The hidden widths as the tables write them (``20x20``)."""
        return hidden_label(self.hidden)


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


# --- acting: the exact greedy action of a one-input ReLU network --------------------------
def hidden_at(weights, depth: int, x: np.ndarray) -> np.ndarray:
    """Post-activations of hidden layer ``depth`` (0-based) at readings ``x``, shape (n, width)."""
    w, b = weights[0]
    h = np.maximum(x[:, None] * w[:, 0] + b, 0.0)
    for w, b in weights[1 : depth + 1]:
        h = np.maximum(h @ w.T + b, 0.0)
    return h


def q_values(weights, x: np.ndarray) -> np.ndarray:
    """Q values of readings ``x`` (shape (n,)), shape (n, actions): the network's forward
    pass for acting (training's is :func:`replication.learners.networks.forward`)."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    w, b = weights[-1]
    if len(weights) == 1:
        return x[:, None] * w[:, 0] + b
    return hidden_at(weights, len(weights) - 2, x) @ w.T + b


@functools.cache
def _line_pairs(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i < j) of ``k`` output lines."""
    return np.triu_indices(k, 1)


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
    pieces extend. Equal to the arg-max of :func:`q_values` except within rounding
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
        z = hidden_at(weights, depth - 1, cuts) @ w.T + b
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
    act = np.argmax(hidden_at(weights, last - 1, mids) @ w.T + b, axis=1)
    keep = np.flatnonzero(act[1:] != act[:-1]) + 1  # merge equal neighbours
    return cuts[keep].tolist(), act[np.concatenate(([0], keep))].tolist()


class Replay:
    """Fixed-capacity ring buffer of (s, a, r, s', done) as preallocated arrays
    (:data:`arrays`, the loops' :data:`~replication.world.loops.Memory`); ``at`` holds
    the write position and the size."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.s = np.zeros(capacity)
        self.a = np.zeros(capacity, dtype=np.int64)
        self.r = np.zeros(capacity)
        self.s2 = np.zeros(capacity)
        self.done = np.zeros(capacity, dtype=bool)
        self.arrays = (self.s, self.a, self.r, self.s2, self.done)
        self.at = np.zeros(2, dtype=np.int64)

    @property
    def size(self) -> int:
        """Experiences stored."""
        return int(self.at[1])

    def add(self, s: float, a: int, r: float, s2: float, done: bool) -> None:
        """Stores one experience, overwriting the oldest when full (a deque of maxlen)."""
        loops.remember(self.arrays, self.at, s, a, r, s2, done)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Indices of ``n`` distinct stored experiences (``random.sample`` semantics)."""
        return rng.choice(self.size, size=n, replace=False)

    def minibatches(self, rng: np.random.Generator, n: int, size: int) -> list[np.ndarray]:
        """``n`` minibatches of ``size``, drawn one after the other: s, a, r, s', done,
        each (n, size)."""
        j = np.stack([self.sample(rng, size) for _ in range(n)])
        return [f[j] for f in self.arrays]


class DQNAgent:
    """DQN with the authors' recipe by default; greedy actions from exact segments.

    ``generator`` draws the initial weights (default: seeded from ``rng``). The network
    is row ``row`` of ``nets``, a stack of 1 until :func:`join` stacks it with others.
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
        self.goal_return = float(max_iterations if cfg.goal_return is None else cfg.goal_return)
        self.limit = limit
        self.loss = float("nan")
        self.steps = 0
        flat = initial_parameters(cfg.hidden, len(cfg.actions), generator)
        self.nets = StackedNetworks(
            batch_key(cfg), [StackedNetworks.new_row(flat, cfg.lr, cfg.alpha, cfg.gamma)]
        )
        self.row = 0
        self.refresh_policy()

    def refresh_policy(self) -> None:
        """The greedy segments of the current weights."""
        cuts, acts = greedy_segments(self.nets.numpy_weights(self.row), -self.limit, self.limit)
        self.cuts = np.asarray(cuts, dtype=np.float64)
        self.acts = np.asarray(acts, dtype=np.int64)

    def greedy(self, x: float) -> int:
        """Greedy action index for reading ``x`` (exact, from the current weights)."""
        return int(loops.greedy_action(self.cuts, self.acts, x))

    def prefill(self, e) -> None:
        """Stores ``cfg.prefill`` random-action steps before training (``prefill_mode``)."""
        cfg, n_a = self.cfg, len(self.cfg.actions)
        x = e.reset_reading()
        raw = cfg.prefill_mode == "notebook"
        steps = cfg.prefill + raw  # the notebook's first, scaled transition, then its loop
        for i in range(steps):
            a = int(self.rng.integers(n_a))
            x2, out, trunc = e.advance(cfg.actions[a])
            if raw and i:  # Robot.y_angle: the IMU's quaternion y, unscaled
                x2 = float(e.physics.orientation()[2])
                out = not abs(x2) <= self.limit  # against the scaled limit: never, in practice
            self.memory.add(x, a, cfg.penalty if out else 1.0, x2, out)
            x = e.reset_reading() if out or (trunc and not raw) else x2

    def simulate(self, e, episode: int, episodes: int) -> tuple[int, bool, bool]:
        """One episode of Algorithm 2 without the end-of-episode updates (:func:`end_episode`);
        ``updates_per_step`` updates still happen after each step that stays inside."""
        cfg = self.cfg
        if episode == 0 and cfg.prefill:
            self.prefill(e)
        run = Episode(e, cfg, self.rng, self.epsilon, episode, episodes, self.goal_return)
        run.ep.per_step = bool(cfg.updates_per_step)
        m = self.memory
        while True:
            run.run(loops.dqn_episode, self.cuts, self.acts, m.arrays, m.at, network=True)
            if not run.ep.paused:
                break
            self.update(cfg.updates_per_step)
            run.ep.paused = 0
            if run.ep.status != loops.RUNNING:
                break
        self.epsilon = float(run.ep.eps)
        return run.outcome()

    def run_episode(self, e, episode: int, episodes: int) -> tuple[int, bool, bool]:
        """One episode of Algorithm 2, then ``updates_per_episode`` optimiser steps."""
        out = self.simulate(e, episode, episodes)
        end_episode([self], episode)
        return out

    def update(self, n: int) -> None:
        """``n`` minibatch updates, then the greedy segments of the new weights."""
        update([self], [n])

    def minibatches(self, n: int) -> list[np.ndarray]:
        """``n`` minibatches from the replay memory, drawn with this run's generator."""
        return self.memory.minibatches(self.rng, n, self.cfg.batch)

    def targets(self, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """(inputs (n, 1), target Q rows (n, A)) of the stored experiences ``idx``."""
        batch = tuple(torch.from_numpy(f[idx][None]) for f in self.memory.arrays)
        x, y, _ = self.nets.targets(torch.tensor([self.row]), batch)
        return x[0], y[0]

    @property
    def adam_steps(self) -> int:
        """Optimiser steps taken (one per fit chunk)."""
        return self.nets.adam_steps[self.row]

    def is_finite(self) -> bool:
        """False once any weight, or the loss of a step taken, is non-finite."""
        if self.steps and not np.isfinite(self.loss):
            return False
        return self.nets.is_finite(self.row)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The network in its saved form (``torch.load(weights_only=True)``)."""
        return self.nets.state_dict(self.row)

    def load_state_dict(self, state: dict) -> None:
        """Sets the network (and the target network) from a saved network."""
        self.nets.load_state_dict(self.row, state)
        self.refresh_policy()

    def policy(self) -> GreedyDQN:
        """The greedy policy, in the controllers' call shape."""
        return GreedyDQN(self.cfg, self.state_dict())


# --- several runs' networks as one stack ----------------------------------------------------
def join(agents: Sequence[DQNAgent]) -> StackedNetworks:
    """Stacks the agents' networks into one (each leaves the stack it was in), in order.

    Raises:
        ValueError: agents of different :func:`~replication.learners.networks.batch_key`.
    """
    key = batch_key(agents[0].cfg)
    if any(batch_key(a.cfg) != key for a in agents):
        raise ValueError("the runs of a batch must share network shape and minibatch recipe")
    nets = StackedNetworks(key, [a.nets.row(a.row) for a in agents])
    for i, a in enumerate(agents):
        a.nets, a.row = nets, i
    return nets


def leave(members: Sequence[DQNAgent], gone: Sequence[DQNAgent]) -> None:
    """Takes ``gone`` out of the stack the ``members`` share; each keeps its state in a
    stack of its own, and the others are renumbered in order."""
    gone_ids = {id(a) for a in gone}
    keep = [a for a in members if id(a) not in gone_ids]
    nets = members[0].nets
    for a in gone:
        a.nets, a.row = StackedNetworks(nets.key, [nets.row(a.row)]), 0
    if keep:
        nets.keep([a.row for a in keep])
        for i, a in enumerate(keep):
            a.row = i


def update(agents: Sequence[DQNAgent], counts: Sequence[int]) -> None:
    """``counts[i]`` minibatch updates for ``agents[i]`` (those whose memory holds a
    minibatch; all of one stack), every run's k-th update as one computation; then the
    greedy segments of every updated run whose weights are finite."""
    todo = [
        (a, n)
        for a, n in zip(agents, counts, strict=True)
        if n > 0 and a.memory.size >= a.cfg.batch
    ]
    if not todo:
        return
    todo.sort(key=lambda t: t[0].row)
    nets = todo[0][0].nets
    counts = {n for _, n in todo}
    if len(counts) == 1:  # the usual case: every run's minibatches drawn up front
        members, n = [a for a, _ in todo], counts.pop()
        drawn = [a.minibatches(n) for a in members]
        for k in range(len(drawn[0][0])):
            batch = tuple(torch.from_numpy(np.stack([d[f][k] for d in drawn])) for f in range(5))
            _step(nets, members, batch)
    else:
        for k in range(max(n for _, n in todo)):
            members = [a for a, n in todo if n > k]
            batch = tuple(
                torch.from_numpy(np.stack(f))
                for f in zip(*(a.minibatches(1) for a in members), strict=True)
            )
            _step(nets, members, tuple(t[:, 0] for t in batch))
    for a, _ in todo:
        if a.is_finite():
            a.refresh_policy()


def _step(nets: StackedNetworks, members: Sequence[DQNAgent], batch: tuple) -> None:
    losses = nets.train_step([a.row for a in members], batch)
    for a, value in zip(members, losses, strict=True):
        a.loss = value
        a.steps += 1


def end_episode(agents: Sequence[DQNAgent], episode: int) -> None:
    """The end of episode ``episode`` for DQN runs of one stack: their
    ``updates_per_episode`` updates as one computation, then the target-network copies
    that are due."""
    if not agents:
        return
    update(agents, [a.cfg.updates_per_episode for a in agents])
    due = [
        a.row for a in agents if a.cfg.target_update and (episode + 1) % a.cfg.target_update == 0
    ]
    if due:
        agents[0].nets.copy_target(due)


class GreedyDQN:
    """Greedy policy of a trained Q network, as a controller."""

    def __init__(self, cfg: DQNConfig, state_dict: dict):
        self.cfg = cfg
        self.weights = weights_of(state_dict, len(cfg.hidden) + 1)
        self.name = f"DQN {cfg.hidden_label} (alpha {cfg.alpha}, gamma {cfg.gamma})"

    def reset(self) -> None:
        """Stateless."""

    def q_values(self, e) -> np.ndarray:
        """Q(s, .) of the current reading."""
        return q_values(self.weights, np.array([e.reading()]))[0]

    def __call__(self, e) -> float:
        return self.cfg.actions[int(np.argmax(self.q_values(e)))]
