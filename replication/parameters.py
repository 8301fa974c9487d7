"""Notebook (and pipeline) parameters: each checked by a rule its name selects.

Every notebook's cell after ``parameters`` calls :func:`check` with all of its
parameters, so a bad value fails at the top, naming the parameter, its value and what is
allowed (:class:`~replication.validation.ParameterError`)::

    parameters.check(scenario="learnable", seeds=[0, 1], alphas=[0.7, 1.5])
    # ParameterError: parameter 'alphas' is [0.7, 1.5]; allowed: a non-empty list, each
    # a number in (0, 1] (bad: 1.5)

The rule is chosen by the name's last ``_``-separated word (:data:`RULES`), so
``run1_gamma`` is a ``gamma`` and ``claim_scenarios`` a ``scenarios``.
"""

from __future__ import annotations

from typing import Any

from replication import scenarios
from replication.validation import (
    ALPHA,
    GAMMA,
    POSITIVE,
    SEED,
    Boolean,
    Bound,
    Choice,
    Integer,
    ListOf,
    ParameterError,
)

_SCENARIO = Choice(scenarios.names())
_SWITCH = Integer(lo=0)  # a count or period where 0 is off

#: The rule of each parameter name's last word: adding a kind of parameter is one line.
RULES: dict[str, Bound] = {
    "scenario": _SCENARIO,
    "scenarios": ListOf(_SCENARIO, min_len=0),  # empty: every registered scenario
    "seeds": ListOf(SEED, distinct=True),
    "episodes": POSITIVE,
    "iterations": POSITIVE,
    "width": POSITIVE,
    "height": POSITIVE,
    "average": _SWITCH,  # moving_average
    "every": _SWITCH,  # camera_every
    "count": _SWITCH,  # recorded_count, min_seed_count
    "dqn": Boolean(),  # include_dqn
    "bases": ListOf(Choice(tuple(scenarios.ABLATIONS)), min_len=0),  # ablation_bases
    "alpha": ALPHA,
    "alphas": ListOf(ALPHA),
    "gamma": GAMMA,
    "gammas": ListOf(GAMMA),
    "hidden": ListOf(POSITIVE),
    "executor": Choice(("", "local", "dask")),
}


def rule(name: str) -> Bound:
    """The bound for a parameter name (by its last word).

    Raises:
        ParameterError: no rule is defined for the name.
    """
    base = name.rsplit("_", 1)[-1]
    if base not in RULES:
        raise ParameterError(f"no check is defined for parameter {name!r}")
    return RULES[base]


def check(**params: Any) -> dict[str, Any]:
    """Checks notebook parameters by name; returns them unchanged.

    Raises:
        ParameterError: naming the first bad parameter, its value and what is allowed.
    """
    for name, value in params.items():
        rule(name).check(name, value, ParameterError)
    return params
