"""What both learners share: the config fields and their checks, epsilon-greedy's
schedule, and one episode run on the loops (:mod:`replication.world.loops`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from replication.validation import (
    ALPHA,
    GAMMA,
    Bound,
    Choice,
    ConfigError,
    InstanceOf,
    ListOf,
    Number,
    OrNone,
    check_fields,
)
from replication.world import loops
from replication.world.task import PAPER_ACTIONS

#: Random numbers are drawn this many at a time during an episode (both learners).
RANDOM_CHUNK = 64
EPSILON_SCHEDULES = ("authors", "episode", "linear")
FRACTION = Number(0.0, 1.0)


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
        "start": FRACTION,
        "decay": FRACTION,
        "episode_decay": FRACTION,
        "minimum": FRACTION,
        "linear_fraction": FRACTION,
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
    goal_return: float | None = None
    """The algorithms' ``Target`` (named so here: "target" is the update's): no penalty once
    the episode's total reward exceeds it. Not stated in the paper; ``None`` means the
    iteration cap (the penalty always applies)."""
    actions: tuple[float, ...] = PAPER_ACTIONS
    """Wheel velocities, m/s (paper's 10)."""
    exploration: Exploration = field(default_factory=Exploration)
    """epsilon-greedy schedule (the authors' notebook's by default)."""

    kind: ClassVar[str] = ""
    COMMON: ClassVar[dict[str, Bound]] = {
        "alpha": ALPHA,
        "gamma": GAMMA,
        "penalty": Number(),
        "goal_return": OrNone(Number()),
        "actions": ListOf(Number(), min_len=2),
        "exploration": InstanceOf(Exploration, "an Exploration or a dict of its fields"),
    }
    BOUNDS: ClassVar[dict[str, Bound]] = {}

    def __post_init__(self) -> None:
        check_fields(self, {**self.COMMON, **self.BOUNDS}, ConfigError)


class Episode:
    """One learner episode on an environment's loops: the :data:`~replication.world.loops.EPISODE`
    record, the chunk of exploration numbers, and the refills between loop calls.

    Made after the episode's reset (:meth:`start`). Each iteration takes one uniform and
    one random action index, drawn from the learner's generator :data:`RANDOM_CHUNK` of
    each at a time (uniforms first) as the episode needs them, so short episodes draw
    little; a uniform at most epsilon picks the random action (epsilon then shrinks).
    """

    def __init__(
        self,
        e,
        cfg: LearnerConfig,
        rng: np.random.Generator,
        epsilon: float,
        number: int,
        episodes: int,
        goal_return: float,
    ):
        self.env, self.rng, self.n_actions = e, rng, len(cfg.actions)
        self.record = loops.record_array(loops.EPISODE)
        ep = self.ep = loops.fields(self.record)
        ex = cfg.exploration
        ep.eps = ex.episode_start(number, episodes, epsilon)
        ep.shrink = ex.per_random_action
        ep.goal, ep.penalty = goal_return, cfg.penalty
        ep.k = RANDOM_CHUNK
        ep.x = e.reset_reading()
        self.u = np.empty(RANDOM_CHUNK)
        self.ra = np.empty(RANDOM_CHUNK, dtype=np.int64)
        self.commands = np.asarray(cfg.actions, dtype=np.float64)

    def run(self, loop: Callable, *arrays, network: bool = False) -> int:
        """Calls ``loop(world, physics, episode, u, ra, commands, *arrays)`` until the
        episode ends or pauses, drawing the numbers it runs out of (``network``: the
        learner's greedy actions are a network's, whose iterations the world may draw
        apart); returns the status. An episode that ended leaves physics paused, as the
        authors' loop does."""
        state, k, paused = self.env.state, self.record["k"], self.record["paused"]
        while True:
            if k[0] == RANDOM_CHUNK:
                self.u[:] = self.rng.random(RANDOM_CHUNK)
                self.ra[:] = self.rng.integers(0, self.n_actions, RANDOM_CHUNK)
                k[0] = 0
            state.ensure_draws(network)
            status = loop(
                state.record, state.physics, self.record, self.u, self.ra, self.commands, *arrays
            )
            if status != loops.RUNNING:
                state.end_episode()
                return int(status)
            if paused[0]:
                return int(status)

    def outcome(self) -> tuple[int, bool, bool]:
        """(length, left the limit, reached the cap)."""
        return int(self.ep.length), self.ep.status == loops.LEFT, self.ep.status == loops.CAPPED
