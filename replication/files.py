"""Writing files so that no reader ever sees half of one, reading only what is a plain
file, and locking a name.

Every output of the project -- run directories, figures, data tables, recordings, executed
notebooks, ``REPORT.md``, ``pipeline.json`` -- is written under a temporary name beside its
final one and renamed onto it when complete (:class:`Temporary`, :func:`atomic_path`,
:func:`write_text`, :func:`write_bytes`), so after any interruption a final name holds
either the previous complete file or the new one, never part of one::

    with files.atomic_path(path) as tmp:   # tmp: a temporary name in path's directory
        fig.savefig(tmp)                   # renamed onto path once the block succeeds
    files.write_table(table, "x.parquet")  # the same, for a DataFrame (or .csv)

Temporary names are ``.replication-tmp.<host>.<pid>.<random>.<final name>``. The writer
holds a ``flock`` on its temporary while it writes it, and :func:`clean_stale` removes one
only if that lock can be taken -- its writer is gone, in whatever pid namespace it ran (two
containers may share a hostname) -- and, as a second guard, its pid is not running here
(or, another host's, it is a day old). It never touches any other name.
:func:`read_regular` reads a file only once it is known to be a regular file (not a
symlink, a FIFO or a device) of the expected size, without blocking.

:class:`FileLock` (``filelock.FileLock``): a run's lock while it is computed, a results
directory's while a pipeline writes it. It goes with its process, however it ends. Its
holder writes who it is into the file and touches it every :data:`HEARTBEAT_S` s; a waiter
that sees no touch for :data:`STALL_S` s stops and names the silent holder
(:class:`~replication.validation.BusyError`) rather than wait forever on a suspended one.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import secrets
import shutil
import socket
import stat
import threading
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import filelock

from replication.validation import BusyError, StorageError, fail

#: Every temporary name the project creates starts with this.
TMP_PREFIX = ".replication-tmp."
#: Another host's temporary names are stale after this long, s.
STALE_SECONDS = 24 * 3600.0
#: A lock's holder touches its file this often, s (its heartbeat).
HEARTBEAT_S = 2.0
#: A waiter stops waiting for a lock whose file was not touched for this long, s.
STALL_S = 60.0
#: How often a waiter tries a held lock again, s.
POLL_S = 0.1
#: What :func:`read_regular` reads at most when no size is expected, bytes.
READ_LIMIT = 1 << 20
#: Opens without following a symlink and without blocking on a FIFO.
_SAFE_OPEN = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | os.O_NONBLOCK | os.O_CLOEXEC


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


def _try_lock(fd: int) -> bool:
    """Takes ``fd``'s flock without waiting; True where the filesystem has no flock."""
    try:
        return filelock.lock_descriptor(fd, blocking=False)
    except OSError:  # no flock here: the pid and age rules alone decide
        return True


def _claim_stale(path: Path) -> int | None:
    """A descriptor holding the lock of a stale temporary (close it once it is removed),
    or None when ``path`` is not one."""
    parsed = parse_temp(path.name)
    if parsed is None:
        return None
    host, pid, _ = parsed
    try:
        if host == _host():
            if pid == os.getpid() or _pid_alive(pid):
                return None
        elif time.time() - path.lstat().st_mtime <= STALE_SECONDS:
            return None
        fd = os.open(path, _SAFE_OPEN)
    except OSError:  # gone, a symlink, unreadable: not ours to judge
        return None
    if _try_lock(fd):
        return fd
    os.close(fd)  # its writer still holds it
    return None


def is_stale(path: Path) -> bool:
    """True for a temporary name (:func:`temp_name`) whose writer is gone (see above)."""
    fd = _claim_stale(Path(path))
    if fd is None:
        return False
    os.close(fd)
    return True


def remove(path: Path) -> None:
    """Removes a file or directory tree if it exists (errors ignored)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            path.unlink()


def clean_stale(directory: str | Path) -> list[Path]:
    """Removes the stale temporary names (files or directories) directly in ``directory``.

    Returns what was removed. Only names of :func:`temp_name`'s form are candidates, and
    each is removed while its lock is held here; a directory that cannot be written is
    left as it is.
    """
    d = Path(directory)
    if not d.is_dir():
        return []
    removed = []
    for p in sorted(d.iterdir()):
        fd = _claim_stale(p)
        if fd is None:
            continue
        try:
            remove(p)
        finally:
            os.close(fd)
        if not os.path.lexists(p):
            removed.append(p)
    return removed


def fsync(path: Path, strict: bool = False) -> None:
    """Flushes a file (or a directory entry list) to disk; errors are ignored (some
    filesystems refuse fsync on directories) unless ``strict``."""
    flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) if path.is_dir() else os.O_RDONLY
    try:
        fd = os.open(path, flags)
    except OSError:
        if strict:
            raise
        return
    try:
        os.fsync(fd)
    except OSError as err:
        if strict and err.errno != errno.EINVAL:  # EINVAL: this file cannot be synced
            raise
    finally:
        os.close(fd)


def read_regular(path: str | Path, size: int | None = None, limit: int = READ_LIMIT) -> bytes:
    """The bytes of ``path``, checked before they are read: a regular file (not a
    symlink, a FIFO or a device: opened without following links or blocking) of exactly
    ``size`` bytes, or of at most ``limit`` when no size is expected.

    Raises:
        OSError: naming the path and what it is instead (FileNotFoundError if missing).
    """
    p = str(path)
    try:
        fd = os.open(p, _SAFE_OPEN)
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise OSError(errno.ELOOP, "a symlink, not a regular file", p) from None
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise OSError(errno.EINVAL, "not a regular file", p)
        want = size if size is not None else min(st.st_size, limit)
        if st.st_size != want:
            detail = f"{st.st_size} bytes, not {size}" if size is not None else "too large"
            raise OSError(errno.EFBIG, f"{detail} (limit {limit} bytes)", p)
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(want + 1)  # one byte more: a file that grew is caught too
    finally:
        os.close(fd)
    if len(data) != want:
        raise OSError(errno.EIO, f"{len(data)} bytes read, not {want}", p)
    return data


def _with_path(err: OSError, path: Path) -> OSError:
    """``err`` with ``path`` named in it (a disk-full write error names no file)."""
    return OSError(err.errno, err.strerror or str(err), str(path))


class Temporary:
    """A temporary file or directory beside ``path``: write :attr:`tmp`, then :meth:`commit`
    (rename it onto ``path``) or :meth:`discard`. It is created at once and this object
    holds its ``flock`` until then, so no :func:`clean_stale` takes it for abandoned."""

    def __init__(self, path: str | Path, directory: bool = False):
        self.path = Path(path)
        self.directory = directory
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp, self._fd = self._create()
        """The temporary name to write, beside :attr:`path` (same suffix)."""

    def _create(self) -> tuple[Path, int]:
        while True:
            tmp = self.path.parent / temp_name(self.path.name)
            if self.directory:
                tmp.mkdir()
                fd = os.open(tmp, _SAFE_OPEN)
            else:
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
            if not _try_lock(fd):  # a cleaner is looking at it: wait, then make sure
                filelock.lock_descriptor(fd, blocking=True, poll_interval=POLL_S)
            try:
                same = os.path.samestat(os.fstat(fd), os.lstat(tmp))
            except OSError:
                same = False
            if same:
                return tmp, fd
            os.close(fd)  # removed before it was locked: take another name

    def _release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)

    def commit(self) -> Path:
        """Flushes the temporary and renames it onto :attr:`path` (``os.replace`` for a
        file: a reader sees the old file or the new one, never part of one).

        Raises:
            FileNotFoundError: the temporary file is missing or empty (nothing was written).
            OSError: naming :attr:`path` (a full disk...); the temporary is removed.
        """
        try:
            st = os.lstat(self.tmp)
        except FileNotFoundError:
            st = None
        if st is None or (not self.directory and st.st_size == 0):
            self.discard()
            raise FileNotFoundError(f"nothing was written for {self.path}")
        try:
            if not self.directory:
                fsync(self.tmp, strict=True)
                os.replace(self.tmp, self.path)
            else:
                os.rename(self.tmp, self.path)
        except OSError as err:
            if self.directory and os.path.lexists(self.path):
                raise  # the caller decides (another writer's copy is there)
            self.discard()
            raise _with_path(err, self.path) from err
        self._release()
        fsync(self.path.parent)
        return self.path

    def discard(self) -> None:
        """Removes the temporary; :attr:`path` is left as it was."""
        remove(self.tmp)
        self._release()


class AtomicFile(Temporary):
    """One atomic write of a file as an object: write :attr:`tmp`, then :meth:`commit` or
    :meth:`discard` (for a writer that stays open across calls, such as a recording)."""


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yields a temporary path beside ``path``; renames it onto ``path`` when the block ends.

    If the block raises, or writes nothing, the temporary name is removed and ``path`` is
    left untouched (:class:`AtomicFile`); an error writing names ``path``.
    """
    f = AtomicFile(path)
    try:
        yield f.tmp
    except OSError as err:
        f.discard()
        if err.errno is None or err.filename not in (None, str(f.tmp)):
            raise
        raise _with_path(err, Path(path)) from err
    except BaseException:
        f.discard()
        raise
    f.commit()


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


# --- locks, their holders and their heartbeats ---------------------------------------------
_BEATING: set[Path] = set()
_BEAT_GUARD = threading.Lock()
_BEAT_OWNER: list[int] = []  # the pid whose heartbeat thread runs (none after a fork)


def _beat() -> None:
    while True:
        time.sleep(HEARTBEAT_S)
        with _BEAT_GUARD:
            held = list(_BEATING)
        for p in held:
            with contextlib.suppress(OSError):
                os.utime(p)


def _start_beating(path: Path) -> None:
    with _BEAT_GUARD:
        _BEATING.add(path)
        if _BEAT_OWNER != [os.getpid()]:
            _BEAT_OWNER[:] = [os.getpid()]
            threading.Thread(target=_beat, name="lock-heartbeat", daemon=True).start()


def _stop_beating(path: Path) -> None:
    with _BEAT_GUARD:
        _BEATING.discard(path)


def is_held(path: str | Path) -> bool:
    """True while some process holds the lock of ``path`` (a probe: nothing is written)."""
    try:
        fd = os.open(path, _SAFE_OPEN)
    except OSError:
        return False
    try:
        return not _try_lock(fd)
    finally:
        os.close(fd)  # releases the probe's lock, if it took one


def holder(path: str | Path) -> dict[str, Any]:
    """What the last holder of a lock wrote about itself (pid, host, since...); empty if
    nothing readable was written."""
    try:
        record = json.loads(read_regular(path, limit=1 << 16))
    except (OSError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}


def describe_holder(record: Mapping[str, Any]) -> str:
    """``pid 123 on host h`` for a lock holder's record."""
    if not record:
        return "another process"
    return f"pid {record.get('pid', '?')} on host {record.get('host', '?')}"


class FileLock:
    """An advisory exclusive lock on ``path`` (``filelock.FileLock``; the file is created
    and stays), with its holder's record and heartbeat. Released by :meth:`release`, when
    this object is collected, or by the kernel when the process ends, however it ends."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._lock = filelock.FileLock(str(self.path), thread_local=False)

    @property
    def held(self) -> bool:
        """True while this object holds the lock."""
        return self._lock.is_locked

    def acquire(
        self, blocking: bool = True, record: Mapping[str, Any] | None = None, what: str = ""
    ) -> bool:
        """Takes the lock (waiting for it if ``blocking``); returns whether it is held.
        ``record`` is written into the file with this holder's pid and host; ``what``
        names the lock in the error (default: its path).

        Raises:
            BusyError: waiting, the holder's file was not touched for :data:`STALL_S` s.
        """
        if self.held:
            return True
        self.path.parent.mkdir(parents=True, exist_ok=True)
        seen, since = None, time.monotonic()
        while True:
            try:
                self._lock.acquire(blocking=False)
                break
            except filelock.Timeout:
                if not blocking:
                    return False
            mark = _mtime(self.path)
            if mark != seen:
                seen, since = mark, time.monotonic()
            elif time.monotonic() - since > STALL_S:
                raise BusyError(stall_message(self.path, time.monotonic() - since, what))
            time.sleep(POLL_S)
        self._write_record(record or {})
        _start_beating(self.path)
        return True

    def _write_record(self, record: Mapping[str, Any]) -> None:
        body = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.time()}
        with contextlib.suppress(OSError), open(self.path, "w") as fh:
            fh.write(json.dumps({**body, **record}, sort_keys=True, default=str))

    def release(self) -> None:
        """Releases the lock, if held."""
        _stop_beating(self.path)
        if self.held:
            self._lock.release(force=True)


def _mtime(path: Path) -> int | None:
    try:
        return os.stat(path).st_mtime_ns
    except OSError:
        return None


def silent_for(path: str | Path) -> float:
    """Seconds since a lock's file was last touched by its holder (its heartbeat)."""
    mark = _mtime(Path(path))
    return 0.0 if mark is None else max(0.0, time.time() - mark / 1e9)


def stall_message(path: Path, silent: float, what: str = "") -> str:
    """Why a waiter stopped waiting for a lock whose holder went silent."""
    who = holder(path)
    pid = who.get("pid", "?")
    return (
        f"{what or path} is held by {describe_holder(who)}, which has shown no sign of "
        f"life for {silent:.0f} s (suspended, e.g. by Ctrl-Z or SIGSTOP?): resume it "
        f"(kill -CONT {pid}) or end it, then run again"
    )
