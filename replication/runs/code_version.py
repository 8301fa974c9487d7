"""The code part of a run's key: a hash of the behaviour of the modules that decide a run's
numbers, not of their prose.

A run's numbers are decided by the robot model, the scenarios, the world and its loops,
the learners and the training loop (:data:`CODE_MODULES`). The hash is taken over each module's syntax tree
with its prose removed -- docstrings (of modules, classes, functions and attributes: any
statement that is a bare string) and the ``description=`` text of a scenario -- so that
rewording a sentence reuses every cached run, while changing a number, a name or a line of
logic changes every key. Comments are not in the tree. Line numbers are not hashed.

:data:`NUMBER_NEUTRAL` names the package modules that those modules import but that cannot
change a number (they only refuse bad input); ``tests/test_code_version.py`` checks that
every package import of :data:`CODE_MODULES` is in one list or the other.
"""

from __future__ import annotations

import ast
import hashlib
from collections.abc import Mapping
from pathlib import Path

#: The package modules whose code decides what a run computes (physics, task, learners,
#: loop), by dotted name under ``replication``.
CODE_MODULES: tuple[str, ...] = (
    "world.model",
    "world.scenarios",
    "world.jit",
    "world.loops",
    "world.gazebo",
    "world.state",
    "world.physics",
    "world.task",
    "env",
    "learners.common",
    "learners.networks",
    "learners.qlearning",
    "learners.dqn",
    "agents",
    "train",
)
#: Package modules imported by :data:`CODE_MODULES` that cannot change a run's numbers.
NUMBER_NEUTRAL: tuple[str, ...] = ("validation", "files", "learners.trained")
#: Keyword arguments whose string values are prose (a scenario's one-line description).
PROSE_KEYWORDS: frozenset[str] = frozenset({"description"})

_PACKAGE = Path(__file__).resolve().parent.parent


class _StripProse(ast.NodeTransformer):
    """Removes bare string statements and the values of prose keyword arguments."""

    def generic_visit(self, node: ast.AST) -> ast.AST:
        node = super().generic_visit(node)
        for name in ("body", "orelse", "finalbody"):
            body = getattr(node, name, None)
            if isinstance(body, list):
                kept = [s for s in body if not _is_prose_statement(s)]
                setattr(node, name, kept or [ast.Pass()])
        return node

    def visit_keyword(self, node: ast.keyword) -> ast.keyword:
        if node.arg in PROSE_KEYWORDS and isinstance(node.value, (ast.Constant, ast.JoinedStr)):
            return ast.keyword(arg=node.arg, value=ast.Constant(value=""))
        return self.generic_visit(node)


def _is_prose_statement(node: ast.AST) -> bool:
    return (
        isinstance(node, ast.Expr)
        and isinstance(node.value, ast.Constant)
        and isinstance(node.value.value, str)
    )


def behaviour(source: str) -> str:
    """The syntax tree of ``source`` without its prose, as a canonical string."""
    tree = _StripProse().visit(ast.parse(source))
    return ast.dump(tree, annotate_fields=False, include_attributes=False)


def module_path(name: str) -> Path:
    """The file of a package module by dotted name (``world.loops``)."""
    return _PACKAGE.joinpath(*name.split(".")).with_suffix(".py")


def sources(names: tuple[str, ...] = CODE_MODULES) -> dict[str, str]:
    """The source text of each named package module."""
    return {name: module_path(name).read_text() for name in names}


def code_version(texts: Mapping[str, str]) -> str:
    """16 hex digits of the SHA-256 of the behaviour of each module, in name order.

    Args:
        texts: module name -> source text (e.g. :func:`sources`, or edited copies of it).
    """
    h = hashlib.sha256()
    for name in sorted(texts):
        h.update(name.encode())
        h.update(b"\0")
        h.update(behaviour(texts[name]).encode())
        h.update(b"\0")
    return h.hexdigest()[:16]


#: The code version of this checkout (part of every run's key).
CODE_VERSION = code_version(sources())
