"""Processes that end with their parent, so an interrupted pipeline leaves no workers.

A worker that outlives the process that started it (a ``kill -9`` of the pipeline, a
kernel that died) would go on computing runs nobody will collect, holding hundreds of MB.
:func:`die_with_parent` ties a process to its parent twice over:

* on Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` through ``ctypes``: the kernel kills the
  process the moment its parent exits;
* everywhere, a daemon thread that polls the parent pid (every ``interval`` s) and ends the
  process once it has changed -- this also covers a parent that died before the
  ``prctl`` call.

:func:`end_with_parent` does the same for the pipeline with ``SIGTERM`` (so it can end
its kernels first), and its watchdog also ends it when the parent is *dying*: GNU make,
given SIGINT, SIGHUP or SIGTERM, waits for its children before it dies of the signal,
holding that signal blocked with its default action meanwhile (Linux shows it in
``/proc/<pid>/status``); a ``make replicate`` whose ``make`` alone was signalled would
otherwise go on through every notebook.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
from pathlib import Path

#: ``PR_SET_PDEATHSIG`` of ``<linux/prctl.h>``.
PR_SET_PDEATHSIG = 1
#: How often the watchdog looks at the parent pid, s.
WATCH_INTERVAL = 0.5
#: The signals whose default action ends a process and that make waits on (HUP, INT,
#: QUIT, TERM).
_ENDING = (signal.SIGHUP, signal.SIGINT, signal.SIGQUIT, signal.SIGTERM)


def set_parent_death_signal(sig: int = signal.SIGKILL) -> bool:
    """Asks Linux to send ``sig`` to this process when its parent exits; False elsewhere."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent: int, interval: float, stop: threading.Event) -> None:
    while not stop.wait(interval):
        if os.getppid() != parent:
            os.kill(os.getpid(), signal.SIGKILL)


def die_with_parent(parent: int | None = None, interval: float = WATCH_INTERVAL) -> threading.Event:
    """Makes this process end when ``parent`` (default: the current parent) does.

    Call it first thing in a worker (e.g. as a pool's ``initializer``, with the pool
    owner's pid). Returns the watchdog's stop event (set it to stop watching).
    """
    parent = os.getppid() if parent is None else int(parent)
    set_parent_death_signal(signal.SIGKILL)
    if os.getppid() != parent:  # the parent is already gone
        os.kill(os.getpid(), signal.SIGKILL)
    stop = threading.Event()
    threading.Thread(
        target=_watch, args=(parent, interval, stop), name="die-with-parent", daemon=True
    ).start()
    return stop


def _masks(pid: int) -> dict[str, int]:
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return {}
    out = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key in ("SigBlk", "SigIgn", "SigCgt"):
            out[key] = int(value.strip(), 16)
    return out


def parent_is_ending(pid: int) -> bool:
    """True when process ``pid`` holds a terminating signal blocked with its default
    action (neither caught nor ignored): it will die of it once it unblocks it, as make
    does after it has waited for its children. False where ``/proc`` cannot tell."""
    m = _masks(pid)
    if not m:
        return False
    for sig in _ENDING:
        bit = 1 << (int(sig) - 1)
        if m["SigBlk"] & bit and not (m["SigCgt"] | m["SigIgn"]) & bit:
            return True
    return False


def _watch_ending(parent: int, interval: float, sig: int, stop: threading.Event) -> None:
    ending = 0
    while not stop.wait(interval):
        ending = ending + 1 if parent_is_ending(parent) else 0
        if os.getppid() != parent or ending >= 2:  # twice in a row: not a passing mask
            os.kill(os.getpid(), sig)
            return


def end_with_parent(sig: int = signal.SIGTERM, interval: float = WATCH_INTERVAL) -> threading.Event:
    """Makes this process receive ``sig`` when its parent exits or is dying (see the
    module's docstring), once; for a process that cleans up on ``sig`` (the pipeline).

    Returns the watchdog's stop event (set it to stop watching).
    """
    parent = os.getppid()
    set_parent_death_signal(sig)
    stop = threading.Event()
    if parent == 1:  # started by init (nohup, a daemon): nothing to follow
        return stop
    threading.Thread(
        target=_watch_ending,
        args=(parent, interval, sig, stop),
        name="end-with-parent",
        daemon=True,
    ).start()
    return stop
