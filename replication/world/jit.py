"""How the hot loops are compiled: numba, cached on disk and checked before use, or plain
Python with the same numbers.

The loops of :mod:`replication.world.loops` are plain Python functions, each marked with
:func:`kernel` and its numba signature. :func:`compile_module`, the last statement of that
module, compiles them in order (callees first) with ``numba.njit(signature,
cache=True)`` and puts the compiled functions in the module's place. Compiled, they run
at the speed of C and call the bindings' own ``mj_step`` through its C symbol; as
Python (``REPLICATION_KERNEL=0``, ``NUMBA_DISABLE_JIT=1``, or numba missing) the same
source runs, slower, with the same floating-point operations in the same order: the same
numbers (``tests/test_loops.py`` runs both).

``REPLICATION_KERNEL``: ``auto`` (the default when unset) compiles and falls back to
Python with one warning if compiling fails; ``1`` makes that failure an error; ``0``
runs Python. Any other value is refused, naming these.

The cache: numba writes its compiled code (index and object files, pickled) into a
directory of its own, ``<cache root>/loops-<key>``, where the key hashes the loops'
source and its place on disk, numba's and llvmlite's versions, Python's and the CPU's
name and features. The
directory is built under a temporary name, every file flushed to disk, a
``manifest.json`` of each file's size and SHA-256 written last, and then renamed into
place, so a reader sees a whole cache or none. Before a process loads it, every file is
checked against the manifest (regular files only, sizes first); a cache that fails is
moved to ``<cache root>/.quarantine/``, named in one warning line, and built again. The
cache root is ``$REPLICATION_CACHE`` (made absolute once; empty is refused), else
``$XDG_CACHE_HOME/replication`` or ``~/.cache/replication``.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import platform
import time
import warnings
from collections.abc import Callable, MutableMapping
from pathlib import Path

import mujoco

from replication import files
from replication.validation import SettingError, fail

#: The environment variable that chooses how the loops run, and its values.
ENV = "REPLICATION_KERNEL"
MODES = ("auto", "1", "0")
#: The environment variable that moves the cache.
CACHE_ENV = "REPLICATION_CACHE"
MANIFEST = "manifest.json"
QUARANTINE = ".quarantine"


class KernelWarning(UserWarning):
    """The compiled loops could not be used as they were (see the message)."""


def _warn(message: str) -> None:
    """One warning line (no source line under it)."""
    warnings.warn_explicit(message, KernelWarning, "replication.world.jit", 0)


def mode() -> str:
    """``auto``, ``1`` or ``0`` from :data:`ENV` (unset: ``auto``).

    Raises:
        SettingError: any other value, naming the allowed ones.
    """
    value = os.environ.get(ENV)
    if value is None:
        return "auto"
    if value not in MODES:
        fail(
            SettingError,
            ENV,
            value,
            "one of 'auto' (or unset), '1' (compiled, else an error), '0' (Python)",
        )
    return value


def cache_root() -> Path:
    """The absolute cache root (see the module docstring).

    Raises:
        SettingError: ``$REPLICATION_CACHE`` is set but empty.
    """
    value = os.environ.get(CACHE_ENV)
    if value is not None:
        if not value.strip():
            fail(
                SettingError, CACHE_ENV, value, "a directory path (unset for ~/.cache/replication)"
            )
        return Path(value).expanduser().resolve()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return (Path(base) / "replication").expanduser().resolve()


def mujoco_library() -> Path:
    """The ``libmujoco`` the Python bindings load (the one that allocated the models)."""
    found = sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*"))
    if not found:
        raise OSError(f"no libmujoco.so* beside {mujoco.__file__}")
    return found[0]


def _numba():
    """The numba module, or None where it cannot compile here (missing, or disabled)."""
    if mode() == "0":
        return None
    try:
        import numba  # noqa: PLC0415 - optional: the loops also run as Python
    except ImportError as err:
        if mode() == "1":
            raise
        _warn(f"numba is not importable ({err}): the loops run as Python")
        return None
    if numba.config.DISABLE_JIT:
        return None
    return numba


NUMBA = _numba()
#: True when :func:`compile_module` compiles (the loops may still fall back to Python).
COMPILING = NUMBA is not None
#: The cache root, resolved once (a bad setting is refused here, before any work).
ROOT = cache_root()


class _Absent:
    """Stands for numba's types where nothing is compiled: every use of it is itself."""

    def __getattr__(self, name: str) -> _Absent:
        return self

    def __call__(self, *args, **kwargs) -> _Absent:
        return self

    def __getitem__(self, key) -> _Absent:
        return self


#: numba's types for the loops' signatures (a stand-in when nothing is compiled).
types = NUMBA.types if COMPILING else _Absent()


def records(dtype):
    """The numba type of a 1-element array of ``dtype`` records (a loop's state object)."""
    return NUMBA.types.Array(NUMBA.from_dtype(dtype), 1, "C") if COMPILING else types


#: The MuJoCo functions the loops call: name -> (ctypes argument types); all return void.
MUJOCO_FUNCTIONS = {
    "mj_step": (ctypes.c_void_p, ctypes.c_void_p),
    "mj_setState": (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int),
}


def mujoco_function(name: str) -> Callable:
    """MuJoCo's ``name`` as the loops call it, with addresses as integers: its C symbol,
    resolved in the bindings' own library, when compiling, else a ctypes call."""
    lib = mujoco_library()
    argtypes = MUJOCO_FUNCTIONS[name]
    if COMPILING:
        import llvmlite.binding as llvm  # noqa: PLC0415 - comes with numba

        llvm.load_library_permanently(str(lib))
        t = NUMBA.types
        args = [t.int32 if a is ctypes.c_int else t.uintp for a in argtypes]
        return t.ExternalFunction(name, t.void(*args))
    return _ctypes_function(lib, name)


def _ctypes_function(lib: Path, name: str) -> Callable:
    fn = getattr(ctypes.CDLL(str(lib)), name)
    fn.argtypes, fn.restype = list(MUJOCO_FUNCTIONS[name]), None

    def call(*args) -> None:
        fn(*(int(a) for a in args))

    return call


_KERNELS: list[tuple[Callable, str]] = []


def kernel(signature: str) -> Callable[[Callable], Callable]:
    """Marks a function of the loops module for :func:`compile_module` with its numba
    signature; the function itself is returned unchanged."""

    def mark(fn: Callable) -> Callable:
        _KERNELS.append((fn, signature))
        return fn

    return mark


def _key(source: Path) -> str:
    import llvmlite  # noqa: PLC0415 - comes with numba
    import llvmlite.binding as llvm  # noqa: PLC0415

    parts = [
        str(source.resolve()).encode(),  # numba's cache names its files after the source's place
        source.read_bytes(),
        Path(__file__).read_bytes(),
        NUMBA.__version__.encode(),
        llvmlite.__version__.encode(),
        platform.python_version().encode(),
        llvm.get_host_cpu_name().encode(),
        llvm.get_host_cpu_features().flatten().encode(),
    ]
    h = hashlib.sha256()
    for p in parts:
        h.update(hashlib.sha256(p).digest())
    return h.hexdigest()[:16]


def _listing(directory: Path) -> dict[str, dict]:
    out = {}
    for p in sorted(directory.rglob("*")):
        if p.is_file() and p.name != MANIFEST:
            data = p.read_bytes()
            rel = p.relative_to(directory).as_posix()
            out[rel] = {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    return out


def _digest(body: dict) -> str:
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def problem(directory: Path) -> str | None:
    """Why a cache directory cannot be loaded, or None: its manifest must be whole and
    every file it lists a regular file of the recorded size and SHA-256, with no other file."""
    try:
        manifest = json.loads((directory / MANIFEST).read_text())
        listed = manifest["files"]
    except FileNotFoundError:
        return "no manifest"
    except (OSError, ValueError, KeyError, TypeError) as err:
        return f"{MANIFEST} is unreadable ({type(err).__name__})"
    if not isinstance(listed, dict) or manifest.get("digest") != _digest(listed):
        return f"{MANIFEST} does not match its digest"
    present = {
        p.relative_to(directory).as_posix()
        for p in directory.rglob("*")
        if p.name != MANIFEST and not p.is_dir()
    }
    if present != set(listed):
        extra = sorted(present ^ set(listed))
        return f"files differ from the manifest ({', '.join(extra[:3])})"
    for rel, want in listed.items():
        p = directory / rel
        st = p.lstat()
        if not p.is_file() or p.is_symlink():
            return f"{rel} is not a regular file"
        if st.st_size != want.get("size"):
            return f"{rel} has {st.st_size} bytes, not {want.get('size')}"
        if hashlib.sha256(p.read_bytes()).hexdigest() != want.get("sha256"):
            return f"{rel} does not match its SHA-256"
    return None


def _seal(directory: Path) -> None:
    """Flushes every file of a finished build and writes its manifest last."""
    for p in directory.rglob("*"):
        if p.is_file():
            files.fsync(p)
    listed = _listing(directory)
    files.write_text(directory / MANIFEST, json.dumps({"files": listed, "digest": _digest(listed)}))
    for p in [directory, *[q for q in directory.rglob("*") if q.is_dir()]]:
        files.fsync(p)


def _quarantine(directory: Path, why: str) -> None:
    dest = directory.parent / QUARANTINE / f"{directory.name}.{time.time_ns()}"
    dest.parent.mkdir(parents=True, exist_ok=True)
    os.rename(directory, dest)
    _warn(
        f"the compiled loops' cache {directory} failed its check ({why}); moved to {dest}; compiling again"
    )


def _cache_dir(source: Path) -> tuple[Path, Path | None]:
    """(the directory numba caches in, the final name it takes once sealed, or None when
    it is already the verified final cache)."""
    root = ROOT
    final = root / f"loops-{_key(source)}"
    if final.exists():
        why = problem(final)
        if why is None:
            return final, None
        _quarantine(final, why)
    root.mkdir(parents=True, exist_ok=True)
    files.clean_stale(root)
    build = root / files.temp_name(final.name)
    build.mkdir()
    return build, final


def _publish(build: Path, final: Path) -> None:
    _seal(build)
    try:
        os.rename(build, final)
    except OSError:  # another process published the same build first: keep theirs
        files.remove(build)
    files.fsync(final.parent)


def compile_module(namespace: MutableMapping, source: str) -> str:
    """Compiles every :func:`kernel` function of the module whose globals are
    ``namespace`` (its file ``source``), in definition order, replacing each by its
    compiled version; returns ``compiled`` or ``python``.

    In ``auto`` mode a failure restores every function to Python (and ``mj_step`` to the
    ctypes call), with one :class:`KernelWarning` naming the reason; with
    ``REPLICATION_KERNEL=1`` it raises.
    """
    kernels = [(fn, sig) for fn, sig in _KERNELS if fn.__module__ == namespace["__name__"]]
    if not COMPILING:
        return "python"
    original = {fn.__name__: fn for fn, _ in kernels}
    saved_dir = NUMBA.config.CACHE_DIR
    build = final = None
    try:
        cache, final = _cache_dir(Path(source))
        build = cache if final is not None else None
        NUMBA.config.CACHE_DIR = str(cache)
        for fn, sig in kernels:
            namespace[fn.__name__] = NUMBA.njit(sig, cache=True)(fn)
        if build is not None:
            _publish(build, final)
        return "compiled"
    except Exception as err:
        if mode() == "1":
            raise
        namespace.update(original)
        for name in MUJOCO_FUNCTIONS:
            if name in namespace:
                namespace[name] = _ctypes_function(mujoco_library(), name)
        if build is not None:
            files.remove(build)
        _warn(
            f"the loops could not be compiled ({type(err).__name__}: {err}): they run as Python (the same numbers, slower)"
        )
        return "python"
    finally:
        NUMBA.config.CACHE_DIR = saved_dir
