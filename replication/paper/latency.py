"""The latency model of the authors' ROS loop: how many 1 ms physics steps an iteration
spans when its service calls take a Gamma-distributed time (:func:`latency_histogram`),
the ``gazebo`` scenario's ``steps_per_iteration`` as two parameters of the inference
(:mod:`replication.paper.inference`)."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

#: The physics step of the stepwise world, ms.
STEP_MS = 1.0
#: The steps-per-iteration histogram's last entry (the scenario holds 16): iterations
#: longer than this many steps count as this many.
MAX_STEPS = 15


def latency_histogram(
    mean_ms: float, cv: float, step_ms: float = STEP_MS, max_steps: int = MAX_STEPS
) -> tuple[float, ...]:
    """Shares of iterations of 0, 1, ..., ``max_steps`` physics steps under a latency model.

    An iteration's latency ``L`` is Gamma with mean ``mean_ms`` and coefficient of
    variation ``cv`` (``cv = 0``: always ``mean_ms``), and it spans
    ``n = floor(L / step + U)`` steps, ``U ~ Uniform(0, 1)`` the phase of the physics clock
    at its start. Then ``P(n >= j) = integral over [j - 1, j] of P(L / step > x) dx``
    (exactly: no sampling), the mean of ``n`` is ``mean_ms / step``, and the tail beyond
    ``max_steps`` is folded into the last entry.
    """
    x = np.arange(max_steps + 1, dtype=float)  # upper ends of [j - 1, j], j = 0 ... max_steps
    m = mean_ms / step_ms
    if cv == 0.0:
        integral = np.maximum(0.0, x - m)  # of the CDF of a point mass at m, over [0, x]
    else:
        k, theta = 1.0 / cv**2, m * cv**2
        # integral of the CDF F over [0, x]: x F_k(x) - k theta F_{k+1}(x)
        integral = x * stats.gamma.cdf(x, k, scale=theta) - k * theta * stats.gamma.cdf(
            x, k + 1.0, scale=theta
        )
    at_least = np.ones(max_steps + 2)
    at_least[1:-1] = 1.0 - np.diff(integral)  # P(n >= j), j = 1 ... max_steps
    at_least[-1] = 0.0
    at_least = np.minimum.accumulate(np.clip(at_least, 0.0, 1.0))
    shares = -np.diff(at_least)
    return tuple(float(s) + 0.0 for s in shares / math.fsum(shares))  # + 0.0: no -0.0
