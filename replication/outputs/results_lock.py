"""One results directory, one pipeline at a time -- or several of one identity.

Figures, data tables, recordings, ``pipeline.json`` and ``REPORT.md`` have fixed names,
so two pipelines of different settings or code writing one results directory would mix
their outputs, the last writer winning file by file. :class:`ResultsLock` lets a pipeline
write only while every other pipeline writing there has its :func:`identity`: the same
settings, the same code version of the runs and the same source. Those share the work
(their runs are keyed, their outputs identical); any other is refused, with a message
naming the pipeline that holds the directory (or waits for it, if asked to).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from replication import files, paths
from replication.runs.code_version import CODE_VERSION
from replication.validation import BusyError


def source_digest() -> str:
    """16 hex digits of the SHA-256 of the package's and the notebooks' source: what makes
    the outputs (figures, tables, the report), beyond the runs' code version."""
    h = hashlib.sha256()
    for p in sorted(
        [*paths.REPO_ROOT.joinpath("replication").rglob("*.py"), *paths.NOTEBOOKS.glob("*.py")]
    ):
        h.update(p.relative_to(paths.REPO_ROOT).as_posix().encode() + b"\0" + p.read_bytes())
    return h.hexdigest()[:16]


def identity(settings: Mapping[str, Any]) -> dict[str, Any]:
    """What two pipelines must share to write one results directory at once: the settings,
    the runs' code version and the source (:func:`source_digest`)."""
    keys = ("scenario", "seeds", "episodes", "iterations")
    return {
        "settings": {k: settings[k] for k in keys},
        "code_version": CODE_VERSION,
        "source": source_digest(),
    }


class ResultsLock:
    """One results directory, one pipeline at a time -- or several of one :func:`identity`
    (they write the same files and share the runs).

    Each pipeline holds the lock of a member file of its own in
    ``<results>/.replication-pipelines/`` (its identity written in it); a new one, under
    that directory's guard lock, looks at the live members (a member whose lock can be
    taken is gone: its file is removed) and joins only if every one has its identity.
    """

    DIR = ".replication-pipelines"

    def __init__(self, results: Path, ident: Mapping[str, Any], token: str):
        self.results = Path(results)
        self.dir = self.results / self.DIR
        self.ident = dict(ident)
        self.guard = files.FileLock(self.dir / "guard")
        self.mine = files.FileLock(self.dir / f"member-{token}")

    def _conflicts(self) -> list[Path]:
        """The live members of another identity (under the guard)."""
        out = []
        for p in sorted(self.dir.glob("member-*")):
            if p == self.mine.path:
                continue
            if not files.is_held(p):
                p.unlink(missing_ok=True)  # its pipeline ended
            elif files.holder(p).get("identity") != json.loads(json.dumps(self.ident)):
                out.append(p)
        return out

    def _try(self) -> Path | None:
        """Joins (returns None) or returns a conflicting member's file."""
        self.guard.acquire(what=f"the results directory {self.results}")
        try:
            conflicts = self._conflicts()
            if not conflicts:
                self.mine.acquire(blocking=False, record={"identity": self.ident})
                return None
            return conflicts[0]
        finally:
            self.guard.release()

    def acquire(self, wait: bool = False) -> None:
        """Joins the pipelines writing this results directory.

        Raises:
            BusyError: a pipeline of other settings or code holds it (at once unless
                ``wait``; waiting, once that pipeline shows no sign of life for
                :data:`replication.files.STALL_S` s).
        """
        seen, since, told = None, time.monotonic(), False
        while (other := self._try()) is not None:
            if not wait:
                raise BusyError(self.refusal(other))
            if not told:
                print(f"waiting: {self.refusal(other, waiting=True)}", flush=True)
                told = True
            mark = (other, other.stat().st_mtime_ns if other.exists() else None)
            if mark != seen:
                seen, since = mark, time.monotonic()
            elif time.monotonic() - since > files.STALL_S:
                what = f"the results directory {self.results}"
                raise BusyError(files.stall_message(other, time.monotonic() - since, what))
            time.sleep(1.0)

    def refusal(self, other: Path, waiting: bool = False) -> str:
        """Why this pipeline may not write now, naming the one that does."""
        who = files.holder(other)
        theirs = who.get("identity") or {}
        differs = [
            k for k in ("settings", "code_version", "source") if theirs.get(k) != self.ident[k]
        ]
        silent = files.silent_for(other)
        quiet = (
            f"; no sign of life for {silent:.0f} s: suspended?"
            if silent > 3 * files.HEARTBEAT_S
            else ""
        )
        text = (
            f"the results directory {self.results} is in use by the pipeline of "
            f"{files.describe_holder(who)} (settings {theirs.get('settings')}, code version "
            f"{theirs.get('code_version')}, source {theirs.get('source')}{quiet}); this one's "
            f"{' and '.join(differs) or 'identity'} differ"
        )
        if waiting:
            return text
        return (
            f"{text}. One results directory takes one pipeline at a time (or several of "
            "the same settings and code): wait for it (--wait, make replicate WAIT=1) or set "
            "REPLICATION_RESULTS to another directory"
        )

    def release(self) -> None:
        """Leaves: its member file is removed, then its lock released."""
        self.mine.path.unlink(missing_ok=True)
        self.mine.release()
