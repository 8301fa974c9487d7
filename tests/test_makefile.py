"""The Makefile's venv stamp follows environment.lock's content, not its mtime.

``make -n`` in a temporary copy of the Makefile and the lock, with a venv stamp in place:
it plans no rebuild after ``touch environment.lock``, and plans one (``rm -rf .venv``) once
the lock's content changes.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs make")


def _plan(where: Path, target: str = "venv") -> str:
    proc = subprocess.run(
        ["make", "-n", target], cwd=where, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def _installed(where: Path) -> Path:
    """A venv that make considers built for the lock as it is now."""
    digest = hashlib.sha256((where / "environment.lock").read_bytes()).hexdigest()[:16]
    stamp = where / ".venv" / f".installed-{digest}"
    config = where / ".venv/etc/ipython/ipython_kernel_config.py"
    config.parent.mkdir(parents=True, exist_ok=True)
    stamp.touch()
    config.touch()
    past = time.time() - 3600
    os.utime(stamp, (past, past))  # the kernel config is newer than the stamp, as make leaves it
    return stamp


def test_the_venv_stamp_is_keyed_on_the_locks_content_not_its_mtime(tmp_path):
    shutil.copy(REPO / "Makefile", tmp_path / "Makefile")
    lock = tmp_path / "environment.lock"
    shutil.copy(REPO / "environment.lock", lock)
    stamp = _installed(tmp_path)
    assert "rm -rf .venv" not in _plan(tmp_path)
    future = time.time() + 3600  # a checkout that rewrote the lock: newer than every stamp
    os.utime(lock, (future, future))
    assert "rm -rf .venv" not in _plan(tmp_path)
    assert "rm -rf .venv" not in _plan(tmp_path, "test")
    lock.write_text(lock.read_text() + "extra-package==1.0\n")
    plan = _plan(tmp_path)
    assert "rm -rf .venv" in plan and "pip install" in plan
    digest = hashlib.sha256(lock.read_bytes()).hexdigest()[:16]
    assert f"touch .venv/.installed-{digest}" in plan and digest not in stamp.name


def test_make_lab_passes_the_port_and_opens_the_results_folder_on_request():
    plan = _plan(REPO, "lab")
    assert "replication.outputs.lab --notebook-dir=notebooks --port=8888" in plan
    plan = subprocess.run(
        ["make", "-n", "lab", "PORT=8899", "RESULTS=1"], cwd=REPO, capture_output=True, text=True
    ).stdout
    assert "replication.outputs.lab --results --port=8899" in plan
    assert "--port 9090" in _plan(REPO, "view")  # the viewer keeps its own default


def test_the_results_folder_links_the_sources_and_the_executed_notebooks(tmp_path, monkeypatch):
    from replication import paths
    from replication.outputs import lab

    results = tmp_path / "results"
    (results / "notebooks").mkdir(parents=True)
    (results / "notebooks" / "02_qlearning.ipynb").write_text("{}")
    monkeypatch.setenv(paths.RESULTS_ENV, str(results))
    folder = lab.results_folder(tmp_path / "lab")
    assert (folder / "notebooks" / "02_qlearning.py").is_file()  # the source
    assert (folder / "executed" / "02_qlearning.ipynb").read_text() == "{}"  # with outputs
    moved = tmp_path / "other"
    (moved / "notebooks").mkdir(parents=True)
    monkeypatch.setenv(paths.RESULTS_ENV, str(moved))
    lab.results_folder(tmp_path / "lab")  # links replaced, not refused
    assert (folder / "executed").resolve() == (moved / "notebooks").resolve()
    monkeypatch.setattr(lab, "results_folder", lambda: tmp_path / "lab")
    options = lab.lab_options(["--results", "--notebook-dir=notebooks", "--port=8899"])
    assert options == ["--port=8899", f"--notebook-dir={tmp_path / 'lab'}"]
    assert lab.lab_options(["--notebook-dir=notebooks"]) == ["--notebook-dir=notebooks"]
