"""``make view WEB=1``: the web viewer served on 127.0.0.1 with the recording and its blueprint.

Runs what ``make view`` runs (``python -m replication.outputs.viewer --web``) on a small recording,
fetches the viewer page and both files over HTTP from the URL it prints, stops it, and
checks that nothing it started is left running or listening.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

from replication import controllers, env
from replication.outputs import recording, viewer

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    path = tmp_path_factory.mktemp("view") / "small.rrd"
    e = env.load("learnable", seed=0, max_iterations=20)
    with recording.Recording(path) as rec:
        rec.rollout("PID", e, controllers.PID(), seed=0)
    return path


def _get(url: str) -> tuple[int, bytes, dict]:
    with urllib.request.urlopen(url, timeout=60) as r:
        return r.status, r.read(), dict(r.headers)


def _listening(url: str) -> bool:
    try:
        urllib.request.urlopen(url, timeout=10).close()
    except urllib.error.HTTPError:
        return True
    except OSError:
        return False
    return True


def _processes_mentioning(text: str) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if text in cmd:
                out.append(int(d.name))
    return out


def test_make_view_web_serves_the_page_and_the_recording_then_stops(rrd):
    proc = subprocess.Popen(
        [sys.executable, "-m", "replication.outputs.viewer", "--web", "--port", "0", str(rrd)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "DISPLAY": ""},
    )
    try:
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("open "):
                break
        assert lines and lines[-1].startswith("open "), "".join(lines)
        url = lines[-1].split()[1]
        parts = urllib.parse.urlsplit(url)
        assert parts.hostname == "127.0.0.1"
        files = [v for k, v in urllib.parse.parse_qsl(parts.query) if k == "url"]
        assert [Path(urllib.parse.urlsplit(f).path).name for f in files] == [
            "small.rrd",
            "small.rbl",
        ]
        assert all(urllib.parse.urlsplit(f).hostname == "127.0.0.1" for f in files)
        status, page, _ = _get(url)
        assert status == 200 and b"<html" in page.lower() and b"re_viewer" in page
        status, body, headers = _get(files[0])
        assert status == 200 and body == rrd.read_bytes()
        assert headers.get("Access-Control-Allow-Origin") == "*"  # the page may fetch it
        status, body, _ = _get(files[1])
        assert body == rrd.with_suffix(".rbl").read_bytes()
        # Only those two files are served.
        with pytest.raises(urllib.error.HTTPError) as err:
            _get(urllib.parse.urljoin(files[0], "../../etc/passwd"))
        assert err.value.code == 404
        children = _processes_mentioning(files[0])
        assert children, "the rerun web server runs with the recording's URL"
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(60) == 0
    assert not _processes_mentioning(files[0])  # no rerun left behind
    assert not _listening(f"{parts.scheme}://{parts.netloc}/")
    assert not _listening(files[0])


def test_web_viewer_refuses_a_missing_recording(tmp_path):
    with pytest.raises(FileNotFoundError):
        viewer.WebViewer(tmp_path / "none.rrd")


def test_without_a_display_make_view_serves_the_web_viewer(rrd, monkeypatch):
    calls = []
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(viewer, "native", lambda p: calls.append(("native", p)) or 0)

    class Stub:
        def __init__(self, path, port):
            calls.append(("web", path))
            raise SystemExit(0)

    monkeypatch.setattr(viewer, "WebViewer", Stub)
    with pytest.raises(SystemExit):
        viewer.main([str(rrd)])
    assert calls == [("web", rrd)]
    monkeypatch.setenv("DISPLAY", ":0")
    assert viewer.main([str(rrd)]) == 0
    assert calls[-1] == ("native", rrd)
