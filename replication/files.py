"""Writing files so that no reader ever sees half of one, and locking a name.

Every output of the project -- run directories, figures, data tables, recordings, executed
notebooks, ``REPORT.md``, ``pipeline.json`` -- is written under a temporary name beside its
final one and renamed onto it when complete (:func:`atomic_path`, :func:`write_text`,
:func:`write_bytes`), so after any interruption a final name holds either the previous
complete file or the new one, never part of one::

    with files.atomic_path(path) as tmp:   # tmp: a temporary name in path's directory
        fig.savefig(tmp)                   # renamed onto path once the block succeeds
    files.write_table(table, "x.parquet")  # the same, for a DataFrame (or .csv)

Temporary names are ``.replication-tmp.<host>.<pid>.<random>.<final name>``, a prefix no
user would pick; :func:`clean_stale` removes only such names, once their process is gone
(this host) or after a day (another host's). It never touches any other name.

:class:`FileLock` is an advisory lock on a file (``fcntl.flock``): the run store holds
one per run key while it computes that run, so concurrent pipelines share the work. The
lock goes with the process that holds it, however it ends.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import shutil
import socket
import time
from collections.abc import Iterator
from pathlib import Path

try:  # POSIX; elsewhere locks are no-ops
    import fcntl
except ImportError:  # pragma: no cover - not on the project's machines
    fcntl = None

from replication.validation import StorageError, fail

#: Every temporary name the project creates starts with this.
TMP_PREFIX = ".replication-tmp."
#: Another host's temporary names are stale after this long, s.
STALE_SECONDS = 24 * 3600.0


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9-]+", "-", socket.gethostname()) or "host"


def temp_name(final_name: str) -> str:
    """A fresh temporary name for ``final_name`` (same directory, same suffix)."""
    return f"{TMP_PREFIX}{_host()}.{os.getpid()}.{secrets.token_hex(4)}.{final_name}"


def parse_temp(name: str) -> tuple[str, int, str] | None:
    """``(host, pid, final name)`` of one of :func:`temp_name`'s names, else None."""
    if not name.startswith(TMP_PREFIX):
        return None
    parts = name[len(TMP_PREFIX) :].split(".", 3)
    if len(parts) != 4 or not parts[1].isdigit():
        return None
    return parts[0], int(parts[1]), parts[3]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def is_stale(path: Path) -> bool:
    """True for a temporary name (:func:`temp_name`) whose writer is gone."""
    parsed = parse_temp(path.name)
    if parsed is None:
        return False
    host, pid, _ = parsed
    if host == _host():
        return pid != os.getpid() and not _pid_alive(pid)
    try:
        return time.time() - path.lstat().st_mtime > STALE_SECONDS
    except OSError:
        return False


def remove(path: Path) -> None:
    """Removes a file or directory tree if it exists (errors ignored)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            path.unlink()


def clean_stale(directory: str | Path) -> list[Path]:
    """Removes the stale temporary names (files or directories) directly in ``directory``.

    Returns what was removed. Only names of :func:`temp_name`'s form are candidates; a
    directory that cannot be written is left as it is.
    """
    d = Path(directory)
    if not d.is_dir():
        return []
    removed = []
    for p in sorted(d.iterdir()):
        if is_stale(p):
            remove(p)
            if not p.exists():
                removed.append(p)
    return removed


def fsync(path: Path) -> None:
    """Flushes a file (or a directory entry list) to disk."""
    flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) if path.is_dir() else os.O_RDONLY
    try:
        fd = os.open(path, flags)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):  # some filesystems refuse fsync on directories
            os.fsync(fd)
    finally:
        os.close(fd)


class AtomicFile:
    """One atomic write as an object: write :attr:`tmp`, then :meth:`commit` or
    :meth:`discard` (for a writer that stays open across calls, such as a recording)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.parent / temp_name(self.path.name)
        """The temporary name to write, beside :attr:`path` (same suffix)."""

    def commit(self) -> Path:
        """Flushes the temporary file and renames it onto :attr:`path` (``os.replace``: a
        reader sees the old file or the new one, never part of one)."""
        if not self.tmp.exists():
            raise FileNotFoundError(f"nothing was written for {self.path}")
        fsync(self.tmp)
        os.replace(self.tmp, self.path)
        fsync(self.path.parent)
        return self.path

    def discard(self) -> None:
        """Removes the temporary file; :attr:`path` is left as it was."""
        remove(self.tmp)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yields a temporary path beside ``path``; renames it onto ``path`` when the block ends.

    If the block raises, or writes nothing, the temporary name is removed and ``path`` is
    left untouched (:class:`AtomicFile`).
    """
    f = AtomicFile(path)
    try:
        yield f.tmp
        f.commit()
    except BaseException:
        f.discard()
        raise


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Writes ``data`` to ``path`` atomically (:func:`atomic_path`); returns ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | Path, text: str) -> Path:
    """Writes ``text`` (UTF-8) to ``path`` atomically (:func:`atomic_path`); returns ``path``."""
    return write_bytes(path, text.encode("utf-8"))


def write_table(table, path: str | Path) -> Path:
    """Writes a DataFrame atomically, as Parquet or CSV by ``path``'s suffix, no index."""
    path = Path(path)
    with atomic_path(path) as tmp:
        if path.suffix == ".csv":
            table.to_csv(tmp, index=False)
        else:
            table.to_parquet(tmp, index=False)
    return path


def ensure_writable(directory: str | Path, name: str) -> Path:
    """Creates ``directory`` if needed and proves it writable (a temporary file, removed).

    Raises:
        StorageError: naming ``name`` and the directory, before anything is computed.
    """
    d = Path(directory)
    probe = d / temp_name("probe")
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        fail(StorageError, name, str(d), f"a directory this process can write ({err.strerror})")
    return d


class FileLock:
    """An advisory exclusive lock on ``path`` (``fcntl.flock``; the file is created).

    Held by this object's open file: released by :meth:`release`, or by the kernel when
    the process ends, however it ends.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """True while this object holds the lock."""
        return self._fd is not None

    def acquire(self, blocking: bool = True) -> bool:
        """Takes the lock (waiting for it if ``blocking``); returns whether it is held."""
        if self._fd is not None:
            return True
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        if fcntl is None:  # pragma: no cover
            self._fd = fd
            return True
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            return False
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return True

    def release(self) -> None:
        """Releases the lock, if held."""
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)  # closing the only descriptor of the open file releases flock
