"""Rooms that hold one job: no file of the package over 500 lines, no function over 80,
no class over 200 (dataclasses of documented fields, like ``Scenario``, are exempt: each
field is a line of data and its docstring)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "replication"
MAX_FILE, MAX_FUNCTION, MAX_CLASS = 500, 80, 200
FILES = sorted(PACKAGE.rglob("*.py"))


def _is_dataclass(node: ast.ClassDef) -> bool:
    for d in node.decorator_list:
        target = d.func if isinstance(d, ast.Call) else d
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name == "dataclass":
            return True
    return False


def oversized(source: str) -> list[str]:
    """What in ``source`` is over its limit."""
    out = []
    lines = source.count("\n")
    if lines > MAX_FILE:
        out.append(f"file: {lines} lines")
    for node in ast.walk(ast.parse(source)):
        n = getattr(node, "end_lineno", 0) - getattr(node, "lineno", 0) + 1
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and n > MAX_FUNCTION:
            out.append(f"function {node.name}: {n} lines")
        if isinstance(node, ast.ClassDef) and n > MAX_CLASS and not _is_dataclass(node):
            out.append(f"class {node.name}: {n} lines")
    return out


@pytest.mark.parametrize("path", FILES, ids=[str(p.relative_to(PACKAGE)) for p in FILES])
def test_no_room_is_over_its_size(path):
    assert oversized(path.read_text()) == []


def test_the_size_check_can_fail():
    body = "\n".join(f"    x{i} = {i}" for i in range(81))
    assert oversized(f"def f():\n{body}\n") == ["function f: 82 lines"]
    fields = "\n".join(f"    a{i}: int = {i}" for i in range(201))
    assert oversized(f"@dataclass(frozen=True)\nclass S:\n{fields}\n") == []
    assert oversized(f"class C:\n{fields}\n") == ["class C: 202 lines"]
