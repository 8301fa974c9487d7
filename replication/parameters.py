"""Notebook (and pipeline) parameters: each checked by a rule its name selects.

Every notebook's cell after ``parameters`` calls ``check(globals())``, which checks each
parameter the cell declares (``name: type = value``), so a bad value fails at the top,
naming the parameter, its value and what is allowed
(:class:`~replication.validation.ParameterError`); by keyword::

    parameters.check(scenario="learnable", seeds=[0, 1], alphas=[0.7, 1.5])
    # ParameterError: parameter 'alphas' is [0.7, 1.5]; allowed: a non-empty list, each
    # a number in (0, 1] (bad: 1.5)

The rule is chosen by the whole name if :data:`NAMED` has it (``min_seed_count``), else by
the name's last ``_``-separated word (:data:`RULES`), so ``run1_gamma`` is a ``gamma`` and
``claim_scenarios`` a ``scenarios``.

A list parameter may also be given as JSON or YAML text, which is what papermill's ``-p``
passes (``papermill -p seeds '[0, 1]'``; ``-y 'seeds: [0, 1]'`` passes a list): :func:`check`
returns the parsed values, and the notebooks rebind their names to them. Given the
notebook's namespace, :func:`check` also refuses a name papermill injected that the
notebook does not declare (a typo such as ``alpah``, which papermill would only warn about
while the default was used).
"""

from __future__ import annotations

import ast
from collections.abc import Mapping
from typing import Any

import yaml

from replication.validation import (
    ALPHA,
    GAMMA,
    POSITIVE,
    RENDER_HEIGHT,
    RENDER_WIDTH,
    SEEDS,
    Boolean,
    Bound,
    Choice,
    Integer,
    ListOf,
    ParameterError,
    unknown,
)
from replication.world import scenarios

_SCENARIO = Choice(scenarios.names())
_SWITCH = Integer(lo=0)  # a count or period where 0 is off

#: The rule of each parameter name's last word: adding a kind of parameter is one line.
RULES: dict[str, Bound] = {
    "scenario": _SCENARIO,
    "scenarios": ListOf(_SCENARIO, min_len=0),  # empty: every registered scenario
    "seeds": SEEDS,
    "episodes": POSITIVE,
    "iterations": POSITIVE,
    "width": RENDER_WIDTH,  # render_width: at most the offscreen framebuffer's
    "height": RENDER_HEIGHT,
    "average": _SWITCH,  # moving_average
    "every": _SWITCH,  # camera_every
    "count": _SWITCH,  # recorded_count
    "dqn": Boolean(),  # include_dqn
    "bases": ListOf(Choice(tuple(scenarios.ABLATIONS)), min_len=0),  # ablation_bases
    "alpha": ALPHA,
    "alphas": ListOf(ALPHA),
    "gamma": GAMMA,
    "gammas": ListOf(GAMMA),
    "hidden": ListOf(POSITIVE),
    "executor": Choice(("", "local", "dask")),
    "population": _SWITCH,  # ABC-SMC particles (0: the pipeline's budget)
    "generations": _SWITCH,  # ABC-SMC generations (0: the budget's)
    "draws": _SWITCH,  # posterior-predictive draws (0: the budget's)
}
#: Rules for whole names, before :data:`RULES`: a verdict needs an interval, so 2 seeds.
NAMED: dict[str, Bound] = {
    "min_seed_count": Integer(lo=2),
    # the draws behind a headline fingerprint or rate: at least 30 seeds (paper.match)
    "draw_seed_count": Integer(lo=30),
    "full_seed_count": Integer(lo=30),
}
#: The comment papermill's injected-parameters cell starts with (its Python translator).
_INJECTED = "# Parameters\n"


def rule(name: str) -> Bound:
    """The bound for a parameter name (its whole name, else its last word).

    Raises:
        ParameterError: no rule is defined for the name.
    """
    if name in NAMED:
        return NAMED[name]
    base = name.rsplit("_", 1)[-1]
    if base not in RULES:
        raise ParameterError(f"no check is defined for parameter {name!r}")
    return RULES[base]


def parse(bound: Bound, value: Any) -> Any:
    """``value``, or for a list rule given text (papermill ``-p``), the parsed list.

    Text that is not JSON/YAML is returned as it is, for the rule to refuse by name.
    """
    if isinstance(bound, ListOf) and isinstance(value, str):
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError:
            return value
        return parsed if isinstance(parsed, list) else value
    return value


def injected(namespace: Mapping[str, Any]) -> list[str]:
    """The names papermill's injected-parameters cell set in a kernel (none outside papermill).

    Read from the kernel's input history (``In``): the last cell that starts with
    papermill's ``# Parameters`` comment, parsed for its assignments.
    """
    history = namespace.get("In")
    if not isinstance(history, list):
        return []
    for source in reversed(history):
        if isinstance(source, str) and source.startswith(_INJECTED):
            try:
                tree = ast.parse(source)
            except SyntaxError:
                return []
            return [
                t.id
                for node in tree.body
                if isinstance(node, ast.Assign)
                for t in node.targets
                if isinstance(t, ast.Name)
            ]
    return []


def check(namespace: Mapping[str, Any] | None = None, /, **params: Any) -> dict[str, Any]:
    """Checks notebook parameters by name; returns them, list texts parsed.

    Args:
        namespace: the notebook's ``globals()``: then a parameter papermill injected that is
            not among the declared ones is refused. With no ``params``, the declared
            parameters are the namespace's annotated names (the ``parameters`` cell's
            ``name: type = value`` lines, in ``__annotations__``), with their current values.
        **params: every declared parameter of the notebook, by name.

    Raises:
        ParameterError: naming the first bad parameter, its value and what is allowed, or
            the unknown names and the declared ones; or, given a namespace and no
            ``params``, that the namespace declares none.
    """
    if namespace is not None and not params:
        declared = namespace.get("__annotations__") or {}
        if not declared:
            raise ParameterError(
                "no declared parameters: the parameters cell declares each one as "
                "'name: type = value'"
            )
        params = {name: namespace[name] for name in declared}
    if namespace is not None:
        extra = sorted(set(injected(namespace)) - set(params))
        if extra:
            unknown(ParameterError, "parameter(s)", extra, sorted(params))
    out = {}
    for name, value in params.items():
        bound = rule(name)
        out[name] = bound.check(name, parse(bound, value), ParameterError)
    return out
