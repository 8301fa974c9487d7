"""The house as drawn in the README: layers whose imports run one way, imports at the top."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "replication"

#: The README's layers, in order; a module may import only from its own layer or above.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("paths", "validation", "authors", "files", "lifetime"),
    (
        "world",
        "learners",
        "env",
        "agents",
        "train",
        "controllers",
        "model_lqr",
        "rollout",
        "evidence",
        "crosscheck",
        "speed",
    ),
    ("runs",),
    ("analysis",),
    ("paper", "parameters"),
    ("outputs", "pipeline", "cli", "__main__", "__init__"),
)
#: Function-local imports allowed: optional or heavy dependencies only.
LOCAL_IMPORTS = {
    "__init__": {"gymnasium"},
    "pipeline": {"jupytext", "papermill", "jupyter_client.kernelspec", "jupyter_client.manager"},
    "paper.abc_sampling": {"dask.distributed"},
    "runs.executors": {"dask.distributed"},
    "runs.cluster": {"dask.distributed"},
    "world.jit": {"numba", "llvmlite", "llvmlite.binding"},
}


def _modules() -> dict[str, ast.Module]:
    out = {}
    for p in sorted(PACKAGE.rglob("*.py")):
        rel = p.relative_to(PACKAGE).with_suffix("")
        name = ".".join(rel.parts[:-1] if rel.name == "__init__" and rel.parts[:-1] else rel.parts)
        out[name] = ast.parse(p.read_text())
    return out


def _layer(module: str) -> int:
    top = module.split(".")[0]
    return next(i for i, names in enumerate(LAYERS) if top in names)


def _package_imports(tree: ast.Module) -> set[str]:
    out = set()
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.ImportFrom)
            and node.module
            and node.module.startswith("replication")
        ):
            if node.module == "replication":
                out |= {a.name for a in node.names}
            else:
                out.add(node.module.removeprefix("replication."))
    return out


@pytest.mark.parametrize("module", sorted(_modules()))
def test_imports_run_one_way(module):
    tree = _modules()[module]
    for imported in _package_imports(tree):
        assert _layer(imported) <= _layer(module), f"{module} imports {imported}, a layer below"


@pytest.mark.parametrize("module", sorted(_modules()))
def test_imports_are_at_the_top(module):
    tree = _modules()[module]
    local = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    local |= {a.name for a in node.names}
                elif isinstance(node, ast.ImportFrom):
                    local.add(node.module)
    assert local <= LOCAL_IMPORTS.get(module, set()), f"{module}: function-local {local}"


#: Underscored names that are public APIs of other libraries: namedtuple's methods, and the
#: MuJoCo bindings' raw pointer of a struct (what the compiled loops step).
FOREIGN_PUBLIC = {"_replace", "_asdict", "_fields", "_make", "_address"}


def _private_reads(tree: ast.Module) -> list[str]:
    out = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and node.attr.startswith("_")):
            continue
        if node.attr.startswith("__") or node.attr in FOREIGN_PUBLIC:
            continue
        v = node.value
        if isinstance(v, ast.Name) and v.id in ("self", "cls"):
            continue
        if isinstance(v, ast.Call) and isinstance(v.func, ast.Name) and v.func.id == "super":
            continue
        out.append(f"line {node.lineno}: {ast.unparse(node)}")
    return out


@pytest.mark.parametrize("module", sorted(_modules()))
def test_no_module_reads_another_objects_private_attributes(module):
    """State a loop or a layer needs is a named public field (the world's state object,
    a run's recording), never another object's ``_private`` attribute."""
    assert _private_reads(_modules()[module]) == []


def test_the_private_attribute_check_can_fail():
    tree = ast.parse("def f(e):\n    return e._iteration + self._ok + e.state.world.iteration\n")
    assert _private_reads(tree) == ["line 2: e._iteration"]
