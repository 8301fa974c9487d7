"""Processes that end with their parent, so an interrupted pipeline leaves no workers.

A worker that outlives the process that started it (a ``kill -9`` of the pipeline, a
kernel that died) would go on computing runs nobody will collect, holding hundreds of MB.
:func:`die_with_parent` ties a process to its parent twice over:

* on Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` through ``ctypes``: the kernel kills the
  process the moment its parent exits;
* everywhere, a daemon thread that polls the parent pid (every ``interval`` s) and ends the
  process once it has changed -- this also covers a parent that died before the
  ``prctl`` call.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading

#: ``PR_SET_PDEATHSIG`` of ``<linux/prctl.h>``.
PR_SET_PDEATHSIG = 1
#: How often the watchdog looks at the parent pid, s.
WATCH_INTERVAL = 0.5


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
