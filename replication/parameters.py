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

A list parameter may also be given as JSON text, which is what papermill's ``-p`` passes
(``papermill -p seeds '[0, 1]'``; read with a safe YAML loader, so ``[paper, learnable]``
works too): :func:`check` returns the parsed values, and the notebooks rebind their names
to them. Given the notebook's namespace, :func:`check` also refuses a name papermill
injected that the notebook does not declare (a typo such as ``alpah``, which papermill
would only warn about while the default was used).

papermill turns its parameters into Python source (the cell after ``parameters``) and the
kernel runs it before the notebook's own check: a parameter *name* is pasted in as it is
(``-p "x=__import__('os').system('...');y" 1``), and a YAML ``!!binary`` value of ``-y`` is
pasted in unescaped. The ``replication`` kernel loads this module as an IPython extension
(:func:`load_ipython_extension`; the venv's ``etc/ipython/ipython_kernel_config.py``):
papermill's injected cell runs only if it is nothing but ``name = literal`` lines
(:func:`injected_refusal`), else the cell is refused before any of it runs.

A notebook run interactively (a Jupyter kernel that neither the pipeline nor papermill
started) writes to a scratch results directory unless ``REPLICATION_RESULTS`` is set, and
:func:`check` says where (:func:`replication.runs.progress.use_scratch_results`).
"""

from __future__ import annotations

import ast
import atexit
import logging
from collections.abc import Mapping
from typing import Any

import yaml

from replication.runs import progress
from replication.validation import (
    ALPHA,
    COUNT,
    GAMMA,
    POSITIVE,
    RENDER_HEIGHT,
    RENDER_WIDTH,
    SEEDS,
    WIDTH,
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
_SWITCH = COUNT  # a count or period where 0 is off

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
    "hidden": ListOf(WIDTH),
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


def injected_refusal(source: str) -> str | None:
    """Why papermill's injected-parameters cell ``source`` may not run, or None: it must
    be only assignments of a Python literal (numbers, strings, lists, dicts, True, False,
    None) to a plain name that does not start with ``_``."""
    try:
        tree = ast.parse(source)
    except SyntaxError as err:
        return f"it is not Python ({err.msg}, line {err.lineno})"
    for node in tree.body:
        line = ast.get_source_segment(source, node) or ""
        if not (
            isinstance(node, ast.Assign)
            and len(node.targets) == 1
            and isinstance(node.targets[0], ast.Name)
            and not node.targets[0].id.startswith("_")
        ):
            return f"{line[:120]!r} is not an assignment 'name = value'"
        try:
            ast.literal_eval(node.value)
        except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
            return f"the value of {node.targets[0].id!r} is not a literal ({line[:120]!r})"
    return None


def guard_injected(lines: list[str]) -> list[str]:
    """An IPython input transformer: papermill's injected-parameters cell is refused
    (:class:`~replication.validation.ParameterError`, before any of it runs) unless it is
    only ``name = literal`` lines; every other cell passes unchanged."""
    source = "".join(lines)
    if source.startswith(_INJECTED):
        why = injected_refusal(source)
        if why is not None:
            raise ParameterError(
                f"papermill's injected parameters were refused before they ran: {why}; "
                "pass each parameter as -p name value (a list as JSON text: -p seeds '[0, 1]'), "
                "or run python -m replication.pipeline --only <notebook>"
            )
    return lines


def _no_logging_tracebacks_at_exit() -> None:
    """At a kernel's exit its output streams are closed, and a last log record (asyncio's
    "Task was destroyed but it is pending" for ipykernel's control task, after a Ctrl-C)
    would print logging's own ``--- Logging error ---`` traceback: that record is dropped."""
    logging.raiseExceptions = False


def load_ipython_extension(ipython) -> None:
    """Installs :func:`guard_injected` in a kernel (IPython's extension hook), and drops
    log records a kernel's closed streams cannot take at its exit."""
    transformers = ipython.input_transformers_cleanup
    if guard_injected not in transformers:
        transformers.insert(0, guard_injected)
        atexit.register(_no_logging_tracebacks_at_exit)


def check(namespace: Mapping[str, Any] | None = None, /, **params: Any) -> dict[str, Any]:
    """Checks notebook parameters by name; returns them, list texts parsed.

    Args:
        namespace: the notebook's ``globals()``: then a parameter papermill injected that is
            not among the declared ones is refused, and in a kernel run interactively the
            results go to a scratch directory unless ``REPLICATION_RESULTS`` is set. With no ``params``, the declared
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
        given = injected(namespace)
        if given:
            progress.note_papermill()
        extra = sorted(set(given) - set(params))
        if extra:
            unknown(ParameterError, "parameter(s)", extra, sorted(params))
    out = {}
    for name, value in params.items():
        bound = rule(name)
        out[name] = bound.check(name, parse(bound, value), ParameterError)
    if namespace is not None and progress.interactive():
        progress.use_scratch_results()
    return out
