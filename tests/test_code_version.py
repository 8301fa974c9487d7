"""The code part of the run key hashes behaviour, not prose."""

from __future__ import annotations

import ast

import pytest

from replication.runs import code_version as cv
from replication.runs.spec import RunSpec

SPECS = [
    RunSpec.make("qlearning", "learnable", 10, 0, alpha=0.7),
    RunSpec.make("dqn", "paper", 5, 3, {"max_iterations": 50}, hidden=(8, 8)),
]


def _edited(module: str, old: str, new: str) -> dict[str, str]:
    texts = cv.sources()
    assert texts[module].count(old) == 1, old
    return {**texts, module: texts[module].replace(old, new)}


def _keys(code: str) -> list[str]:
    return [s.key_at(code) for s in SPECS]


def test_the_key_uses_this_checkouts_code_version():
    assert cv.CODE_VERSION == cv.code_version(cv.sources())
    assert [s.key for s in SPECS] == _keys(cv.CODE_VERSION)


@pytest.mark.parametrize(
    "old, new",
    [
        # a field's docstring
        (
            '"""Iteration cap per episode (paper: 2000)."""',
            '"""The most iterations per episode."""',
        ),
        # the module docstring
        ('"""Scenarios: every choice', '"""Scenarios, reworded: every choice'),
        # a function's docstring
        ('"""Registered scenario names."""', '"""The names of the registry."""'),
        # a scenario's one-line description
        ("\"paper's learners reach full-length episodes", '"learners of the paper balance'),
        # a comment
        ("# --- timing ---", "# --- how long an iteration lasts ---"),
    ],
)
def test_rewording_prose_in_scenarios_changes_no_key(old, new):
    edited = cv.code_version(_edited("world.scenarios", old, new))
    assert edited == cv.CODE_VERSION
    assert _keys(edited) == [s.key for s in SPECS]


@pytest.mark.parametrize(
    "module, old, new",
    [
        ("world.scenarios", "pitch_limit: float = 5.0", "pitch_limit: float = 5.5"),
        ("world.scenarios", "init_tilt: float = 1.0", "init_tilt: float = 1.5"),
        ("world.loops", "MAX_COMMAND = 200.0", "MAX_COMMAND = 100.0"),
        ("world.loops", "    if at[1] < len(ms):\n        at[1] += 1", "    at[1] += 1"),
        ("learners.common", "RANDOM_CHUNK = 64", "RANDOM_CHUNK = 32"),
        ("train", "torch.set_num_threads(1)", "torch.set_num_threads(2)"),
        ("world.jit", "cache=True)(fn)", "cache=True, fastmath=True)(fn)"),
    ],
)
def test_changing_a_number_or_a_line_changes_every_key(module, old, new):
    edited = cv.code_version(_edited(module, old, new))
    assert edited != cv.CODE_VERSION
    assert all(a != b for a, b in zip(_keys(edited), [s.key for s in SPECS], strict=True))


def _package_imports(source: str) -> set[str]:
    """Modules of the package a source imports, by dotted name under ``replication``
    (``from replication.world import loops`` -> ``world.loops``)."""
    out = set()
    for node in ast.walk(ast.parse(source)):
        if (
            isinstance(node, ast.ImportFrom)
            and node.module
            and node.module.startswith("replication")
        ):
            base = node.module.removeprefix("replication").lstrip(".")
            for a in node.names:
                name = f"{base}.{a.name}" if base else a.name
                out.add(name if cv.module_path(name).is_file() else base)
        elif isinstance(node, ast.Import):
            out |= {
                a.name.removeprefix("replication.")
                for a in node.names
                if a.name.startswith("replication.")
            }
    return out


def test_the_hashed_modules_cover_what_they_import():
    """Every package module a hashed module imports is hashed too, or listed as unable
    to change a number: the list of what decides a run's numbers is complete."""
    for name, text in cv.sources().items():
        missing = _package_imports(text) - set(cv.CODE_MODULES) - set(cv.NUMBER_NEUTRAL)
        assert not missing, f"{name} imports {missing}: hash them or list them as neutral"


def test_rewording_a_comment_of_the_loops_changes_no_key():
    texts = _edited("world.loops", "# the total reward so far, as in Q-learning", "# reward so far")
    assert cv.code_version(texts) == cv.CODE_VERSION
    texts = _edited("world.loops", '"""True while ``|x| < limit``."""', '"""Inside the limit."""')
    assert cv.code_version(texts) == cv.CODE_VERSION
