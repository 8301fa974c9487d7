"""The learners' episode loops in C (``kernel.c``), for the scenarios whose iteration is
plain ``mj_step`` calls at one servo target, and for the authors' Gazebo world
(:class:`replication.gazebo.GazeboWorld`: velocity reset, drawn steps, the plugin's clock).

Why: an iteration is one or a few ``mj_step`` calls of about 4-9 us each, and the Python
loop around it (the exploration draw, the command, the reading, the update) costs 3-5 us
more on this kind of machine (profiled: ``bench/train_speed.py`` and the issue-9 note);
no rearrangement of the Python removes it. The C loop makes the same calls in the same
order with the same floating-point operations (compiled with ``-ffp-contract=off``, no
fast-math) and calls MuJoCo's own ``mj_step``; ``tests/test_kernel.py`` pins both paths
bit-identical, tables and states.

The library is compiled on first use with the system's C compiler into
:func:`cache_dir` (its name carries a hash of the source and the flags; written to a
temporary name and renamed, so a second process never loads half a file) and loaded with
``ctypes``. Without a compiler, or with ``REPLICATION_KERNEL=0``, the Python loops run:
the same numbers, slower. ``REPLICATION_KERNEL=1`` makes a failed build an error.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import mujoco
import numpy as np

from replication import env as env_mod

SOURCE = Path(__file__).with_name("kernel.c")
FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-std=c99")
#: ``REPLICATION_KERNEL``: ``0`` never use the C loops, ``1`` require them, unset: use
#: them when a C compiler is there.
ENV = "REPLICATION_KERNEL"

_i64, _f64 = ctypes.c_int64, ctypes.c_double
_p = ctypes.c_void_p


class Episode(ctypes.Structure):
    """``Episode`` of ``kernel.c``, field for field (see there)."""

    _fields_ = [
        ("step", _p),
        ("m", _p),
        ("d", _p),
        ("ctrl", _p),
        ("quat", _p),
        ("nstep", _i64),
        ("quat_y", _i64),
        ("scale", _f64),
        ("deg", _f64),
        ("limit", _f64),
        ("servo", _p),
        ("u", _p),
        ("ra", _p),
        ("chunk", _i64),
        ("k", _i64),
        ("eps", _f64),
        ("shrink", _f64),
        ("length", _i64),
        ("cap", _i64),
        ("last", _i64),
        ("x", _f64),
        ("status", _i64),
        ("target", _f64),
        ("penalty", _f64),
        ("q", _p),
        ("pi", _p),
        ("s", _i64),
        ("n_actions", _i64),
        ("top", _i64),
        ("alpha", _f64),
        ("gamma", _f64),
        ("lo", _f64),
        ("inv_w", _f64),
        ("cuts", _p),
        ("acts", _p),
        ("n_cuts", _i64),
        ("ms", _p),
        ("mr", _p),
        ("ms2", _p),
        ("ma", _p),
        ("mdone", _p),
        ("capacity", _i64),
        ("pos", _i64),
        ("size", _i64),
        ("world", _i64),
        ("qvel", _p),
        ("nv", _i64),
        ("velocity_reset", _i64),
        ("command", _p),
        ("latest", _f64),
        ("radius", _f64),
        ("hold", _i64),
        ("steps", _i64),
        ("next_update", _i64),
        ("iteration", _i64),
        ("stepped", _i64),
        ("draws", _p),
        ("wk", _i64),
        ("wn", _i64),
        ("stale", _i64),
        ("previous", _f64),
    ]


def cache_dir() -> Path:
    """Where the compiled library is kept: ``$REPLICATION_CACHE`` or
    ``$XDG_CACHE_HOME/replication`` (default ``~/.cache/replication``)."""
    if os.environ.get("REPLICATION_CACHE"):
        return Path(os.environ["REPLICATION_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "replication"


def _mujoco_library() -> Path:
    """The ``libmujoco`` the Python bindings load (the one that allocated the models)."""
    found = sorted(Path(mujoco.__file__).parent.glob("libmujoco.so*"))
    if not found:
        raise OSError(f"no libmujoco.so* beside {mujoco.__file__}")
    return found[0]


def build(directory: Path | None = None, compiler: str | None = None) -> Path:
    """Compiles ``kernel.c`` (once per source and flags) and returns the library's path.

    Raises:
        OSError: no C compiler, or the compiler failed (its message included).
    """
    text = SOURCE.read_bytes()
    key = hashlib.sha256(text + " ".join(FLAGS).encode()).hexdigest()[:16]
    directory = Path(directory or cache_dir())
    out = directory / f"kernel-{key}.so"
    if out.exists():
        return out
    cc = compiler or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise OSError("no C compiler (cc or gcc) on PATH")
    directory.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".kernel-", suffix=".so", dir=directory)
    os.close(fd)
    try:
        proc = subprocess.run(
            [cc, *FLAGS, "-o", tmp, str(SOURCE), "-lm"], capture_output=True, text=True
        )
        if proc.returncode != 0:
            raise OSError(f"{cc} failed on {SOURCE.name}: {proc.stderr.strip()}")
        os.replace(tmp, out)  # atomic: a concurrent build writes the same bytes
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    return out


class Kernel:
    """The loaded library: ``q_episode`` and ``dqn_episode``, and MuJoCo's ``mj_step``."""

    def __init__(self, path: Path):
        lib = ctypes.CDLL(str(path))
        self.q_episode = lib.q_episode
        self.dqn_episode = lib.dqn_episode
        for f in (self.q_episode, self.dqn_episode):
            f.argtypes = [ctypes.POINTER(Episode)]
            f.restype = _i64
        mj = ctypes.CDLL(str(_mujoco_library()))
        self.mj_step = ctypes.cast(mj.mj_step, _p).value
        self.path = path


@functools.cache
def _load() -> Kernel | None:
    setting = os.environ.get(ENV, "")
    if setting == "0":
        return None
    try:
        return Kernel(build())
    except OSError as err:
        if setting == "1":
            raise
        warnings.warn(f"the C episode loops are off, Python loops run: {err}", stacklevel=3)
        return None


_disabled = 0


def get() -> Kernel | None:
    """The kernel, or None when the Python loops must run (see the module docstring)."""
    return None if _disabled else _load()


@contextlib.contextmanager
def disabled():
    """Within the block the Python loops run (for comparisons: tests and benchmarks)."""
    global _disabled
    _disabled += 1
    try:
        yield
    finally:
        _disabled -= 1


def applies(e) -> bool:
    """True if ``e``'s episodes can run in C now: the kernel is on and ``e`` is an
    environment whose :meth:`~replication.env.BalanceEnvironment.c_iterations` says so
    (anything else, a scripted test environment say, runs the Python loops)."""
    c_iterations = getattr(e, "c_iterations", None)
    return c_iterations is not None and get() is not None and c_iterations()


def episode(e, actions) -> Episode | None:
    """An :class:`Episode` with the physics fields of environment ``e`` and the servo
    targets of ``actions`` (m/s) filled in, or None if ``e``'s iterations cannot run in
    C (:meth:`~replication.env.BalanceEnvironment.c_iterations`) or the kernel is off.
    Call it after the episode's reset: a Gazebo world's state is copied in."""
    if not applies(e):
        return None
    ep = Episode()
    ep.step, ep.m, ep.d = get().mj_step, e._model_ptr._address, e._data_ptr._address
    ep.ctrl, ep.quat = e._ctrl.ctypes.data, e._quat.ctypes.data
    ep.nstep, ep.quat_y = e._nstep, int(e._quat_y)
    ep.scale, ep.deg = env_mod.QUAT_Y_SCALE, env_mod.RAD2DEG
    ep.limit, ep.last, ep.status, ep.length = e._limit, -1, 0, 0
    ep.cap = e._step_limit
    command = np.array([env_mod.clip_command(v) for v in actions], dtype=np.float64)
    servo = np.array([e.servo_target(v) for v in actions], dtype=np.float64)
    ep.command, ep.servo = command.ctypes.data, servo.ctypes.data
    ep._arrays = [command, servo]  # kept alive with the structure
    ep.wn = -1
    w = e.world
    if w is not None:
        ep.world, ep.qvel, ep.nv = 1, e._qvel.ctypes.data, len(e._qvel)
        ep.velocity_reset, ep.radius, ep.hold = int(w.velocity_reset), w.radius, w.hold_steps
        ep.latest, ep.steps, ep.next_update = w.latest, w.steps, w.next_update
        ep.iteration, ep.stepped, ep.stale = w.iteration, int(w.stepped), int(w.stale)
        ep.previous = w.previous
        if w.cdf is not None:
            _draws(ep, w)
    return ep


def start(e, cfg, epsilon: float, number: int, episodes: int, target: float) -> Episode:
    """Resets ``e`` for episode ``number`` (0-based) of ``episodes`` and returns its
    :class:`episode` with what both learners share filled in: the first reading, the
    episode's starting epsilon (``cfg.exploration``'s schedule from the agent's current
    ``epsilon``) and its shrink per random action, the penalty and its ``target``."""
    x = e.reset_reading()
    ep = episode(e, cfg.actions)
    ex = cfg.exploration
    ep.eps = ex.episode_start(number, episodes, epsilon)
    ep.shrink, ep.x = ex.per_random_action, x
    ep.target, ep.penalty = target, cfg.penalty
    return ep


def _draws(ep: Episode, w) -> None:
    """Hands the world's coming iteration lengths to ``ep``."""
    draws = np.asarray(w._draws, dtype=np.int64)
    ep.draws, ep.wk, ep.wn = draws.ctypes.data, w._k, len(draws)
    ep._draws = draws


def run(e, ep: Episode, loop, rng: np.random.Generator, n_actions: int, chunk: int) -> None:
    """Runs one episode's iterations with ``loop`` (``q_episode`` or ``dqn_episode``):
    each time the chunk of random numbers is used up, the next ``chunk`` uniforms and
    action indices are drawn from ``rng`` (uniforms first), as the Python loops draw
    them. Leaves ``e``'s iteration count where the Python loop leaves it."""
    w = e.world
    ep.chunk = ep.k = chunk
    while True:
        if ep.k == chunk:
            u = rng.random(chunk)
            ra = rng.integers(0, n_actions, chunk)
            ep.u, ep.ra, ep.k = u.ctypes.data, ra.ctypes.data, 0
        if ep.wn >= 0 and ep.wk == ep.wn:
            w._k = ep.wk
            w._refill()
            _draws(ep, w)
        if loop(ep):
            break
    e._iteration = ep.length
    if w is not None:
        w.latest, w.steps, w.next_update = ep.latest, ep.steps, ep.next_update
        w.iteration, w.stepped, w._k = ep.iteration, bool(ep.stepped), ep.wk
