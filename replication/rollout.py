"""One policy call shape for controllers and learners, and one rollout function.

A *policy* is anything with a ``name``, a ``reset()`` that clears its memory at the start
of an episode, and a ``__call__(e)`` that returns the wheel command ``v`` (m/s) for the
current state of a :class:`~replication.env.BalanceEnvironment` ``e``. It reads whatever
it needs from ``e``: ``e.reading()`` (the scenario's pitch reading), the named
accessors of ``e.physics`` (``pitch()``, ``pitch_quat_y()``, ``pitch_rate()``,
``wheel_speeds()``, ``base_speed()``, ``orientation()``) or ``e.physics.data``.
The classical controllers (:mod:`replication.controllers`) and the learners' greedy
policies (:mod:`replication.agents`) all have this shape. A policy that also has
``q_values(e) -> np.ndarray`` gets its action values logged by :func:`rollout`.

:func:`rollout` runs one episode and returns a tidy table, one row per iteration.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
import pandas as pd

if TYPE_CHECKING:  # pragma: no cover
    from replication.env import BalanceEnvironment

#: The columns of a rollout table, in order (``q_values`` is appended when logged).
COLUMNS: tuple[str, ...] = (
    "iteration",
    "time_s",
    "pitch_true_deg",
    "pitch_reading",
    "pitch_rate_deg_s",
    "command_m_s",
    "servo_target_m_s",
    "wheel_speed_left",
    "wheel_speed_right",
    "base_speed",
    "reward",
    "terminated",
    "truncated",
)


@runtime_checkable
class Policy(Protocol):
    """The call shape every controller and greedy learner shares."""

    name: str
    """Short human-readable name (used in tables and plots)."""

    def reset(self) -> None:
        """Clears integrators, previous errors and the like at the start of an episode."""
        ...

    def __call__(self, e: BalanceEnvironment) -> float:
        """The wheel command v, m/s, for the current state of ``e``."""
        ...


class ConstantPolicy:
    """Always the same wheel command (``0`` holds the wheels still)."""

    def __init__(self, value: float = 0.0, name: str | None = None):
        """Args:
        value: the command, m/s.
        name: defaults to ``constant <value> m/s``.
        """
        self.value = float(value)
        self.name = name if name is not None else f"constant {self.value:g} m/s"

    def reset(self) -> None:
        """Nothing to clear."""

    def __call__(self, e: BalanceEnvironment) -> float:
        """Returns the constant command."""
        return self.value


def rollout(
    e: BalanceEnvironment,
    policy: Policy,
    iterations: int | None = None,
    seed: int | None = None,
    on_step: Callable[[BalanceEnvironment, dict[str, Any]], None] | None = None,
) -> pd.DataFrame:
    """Runs one episode of ``policy`` in ``e`` and returns one row per iteration.

    The episode starts with ``e.reset_reading()`` and ``policy.reset()``. Each iteration
    asks the policy for ``v`` (and, if it has one, ``q_values(e)``) in the current state,
    advances with ``e.advance(v)`` and records the state that results. It ends on the
    iteration that leaves the pitch limit (``terminated``, reward 0) or after the cap
    (``truncated``).

    Args:
        e: the environment (any scenario).
        policy: a :class:`Policy`.
        iterations: iteration cap; default the scenario's ``max_iterations``. A larger
            cap runs past the scenario's own truncation.
        seed: if given, reseeds the environment (:meth:`BalanceEnvironment.reseed`: a new
            session) before the reset (so the
            initial tilt is the one ``env.load(..., seed=seed)`` would draw first).
        on_step: called after every iteration with ``(e, row)`` (e.g. for logging).

    Returns:
        A DataFrame with :data:`COLUMNS` (plus ``q_values``, an object column of arrays,
        when the policy has ``q_values``): ``iteration`` counts from 1; ``time_s`` is
        simulated time after the iteration; ``pitch_*``, ``wheel_speed_*`` (rad/s) and
        ``base_speed`` (m/s) are read after it; ``command_m_s`` is what the policy
        returned and ``servo_target_m_s`` the wheel-surface speed the servos actually
        target (they differ under a ``command_hold`` or beyond the env's command clip).
        ``reward`` is 1 for an iteration that ends inside the limit, 0 for the one that
        leaves it, so ``reward.sum()`` is the number of in-limit iterations. ``attrs``
        holds ``policy``, ``scenario``, ``seed`` and ``initial_reading``.
    """
    cap = e.scenario.max_iterations if iterations is None else int(iterations)
    if cap < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations!r}")
    if seed is not None:
        e.reseed(seed)
    initial = e.reset_reading()
    policy.reset()
    q_fn = getattr(policy, "q_values", None)
    log_q = callable(q_fn)
    cols: dict[str, list] = {c: [] for c in COLUMNS}
    qs: list[np.ndarray] = []
    for i in range(1, cap + 1):
        if log_q:
            qs.append(np.asarray(q_fn(e), dtype=np.float64).copy())
        v = float(policy(e))
        reading, _, _ = e.advance(v)
        row = _row(e, i, v, reading, cap)
        for c in COLUMNS:
            cols[c].append(row[c])
        if on_step is not None:
            if log_q:
                row["q_values"] = qs[-1]
            on_step(e, row)
        if row["terminated"] or row["truncated"]:
            break
    table = pd.DataFrame(cols, columns=list(COLUMNS))
    if log_q:
        table["q_values"] = pd.Series(qs, dtype=object)
    table.attrs.update(
        policy=policy.name, scenario=e.scenario.name, seed=seed, initial_reading=initial
    )
    return table


def _row(e: BalanceEnvironment, i: int, v: float, reading: float, cap: int) -> dict[str, Any]:
    """One rollout row: the state after iteration ``i`` (see :func:`rollout`)."""
    physics, limit = e.physics, e.scenario.pitch_limit
    terminated = not (-limit < reading < limit)
    wheels = physics.wheel_speeds()
    return {
        "iteration": i,
        "time_s": float(physics.data.time),
        "pitch_true_deg": physics.pitch(),
        "pitch_reading": reading,
        "pitch_rate_deg_s": physics.pitch_rate(),
        "command_m_s": v,
        "servo_target_m_s": float(physics.command()[0]),
        "wheel_speed_left": float(wheels[0]),
        "wheel_speed_right": float(wheels[1]),
        "base_speed": physics.base_speed(),
        "reward": 0.0 if terminated else 1.0,
        "terminated": terminated,
        "truncated": (not terminated) and i >= cap,
    }
