"""``make view WEB=1``: the web viewer served on 127.0.0.1 with the recording and its blueprint.

Runs what ``make view`` runs (``python -m replication.outputs.viewer --web``) on a small recording,
fetches the viewer page and both files over HTTP from the URL it prints, stops it, and
checks that nothing it started is left running or listening.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import rerun.blueprint as rrb

from replication import controllers, env, paths
from replication.outputs import blueprint, lab, recording, viewer

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    path = tmp_path_factory.mktemp("view") / "small.rrd"
    e = env.load("learnable", seed=0, max_iterations=20)
    with recording.Recording(path) as rec:
        rec.rollout("PID", e, controllers.PID(), seed=0)
    return path


def _interruptible() -> None:
    """In the child: Ctrl-C as at a terminal, even when the tests run as a background job
    (whose shell starts every child with SIGINT ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _get(url: str, origin: str | None = None, method: str = "GET") -> tuple[int, bytes, dict]:
    headers = {"Origin": origin} if origin else {}
    req = urllib.request.Request(url, headers=headers, method=method)
    with urllib.request.urlopen(req, timeout=60) as r:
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
        preexec_fn=_interruptible,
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
        status, body, headers = _get(files[0], origin=f"{parts.scheme}://{parts.netloc}")
        assert status == 200 and body == rrd.read_bytes()
        # The viewer's page may fetch it, and only the viewer's page.
        assert headers.get("Access-Control-Allow-Origin") == f"{parts.scheme}://{parts.netloc}"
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


# --- the file server: one origin, bounded threads ---------------------------------------------
@pytest.fixture
def served(tmp_path):
    path = tmp_path / "x.rrd"
    path.write_bytes(b"recording bytes")
    server = viewer.FileServer([path], max_connections=3, threads=2)
    server.allow("http://127.0.0.1:9090")  # the viewer page's origin
    yield server, server.url(path)
    server.stop()


def test_only_the_viewer_pages_origin_may_read_the_files(served):
    server, url = served
    for origin in ("http://127.0.0.1:9090", "http://localhost:9090"):  # one page, two names
        status, body, headers = _get(url, origin=origin)
        assert status == 200 and body == b"recording bytes"
        assert headers["Access-Control-Allow-Origin"] == origin
    for origin in ("http://evil.example", "http://127.0.0.1:9091", "null"):
        for method in ("GET", "OPTIONS"):
            with pytest.raises(urllib.error.HTTPError) as err:
                _get(url, origin=origin, method=method)
            assert err.value.code == 403
            assert "Access-Control-Allow-Origin" not in err.value.headers
    status, body, headers = _get(url)  # not from a web page (curl, the native viewer)
    assert status == 200 and "Access-Control-Allow-Origin" not in headers


def _connect(url: str) -> socket.socket:
    parts = urllib.parse.urlsplit(url)
    return socket.create_connection((parts.hostname, parts.port), timeout=10)


def test_the_file_server_holds_a_bounded_number_of_connections_and_threads(served):
    server, url = served
    threads = threading.active_count()
    idle = [_connect(url) for _ in range(3)]  # connected, sending nothing: each holds a slot
    try:
        time.sleep(0.5)
        with _connect(url) as extra:  # a fourth is refused at once
            assert extra.recv(100).startswith(b"HTTP/1.0 503")
        many = [_connect(url) for _ in range(40)]
        for s in many:
            assert s.recv(100).startswith(b"HTTP/1.0 503")
            s.close()
        assert threading.active_count() <= threads + 2  # the pool's two threads, no more
    finally:
        for s in idle:
            s.close()
    deadline = time.monotonic() + 10
    while True:  # the slots come back once the idle clients leave
        try:
            status, body, _ = _get(url)
            break
        except urllib.error.HTTPError as err:
            assert err.code == 503 and time.monotonic() < deadline
            time.sleep(0.1)
    assert status == 200 and body == b"recording bytes"


def test_an_idle_connection_is_closed_after_the_timeout(tmp_path, monkeypatch):
    monkeypatch.setattr(viewer._Handler, "timeout", 0.5)
    path = tmp_path / "x.rrd"
    path.write_bytes(b"x")
    server = viewer.FileServer([path], max_connections=1, threads=1)
    try:
        with _connect(server.url(path)) as idle:
            idle.settimeout(10)
            start = time.monotonic()
            assert idle.recv(100) == b""  # closed by the server, not by us
            assert time.monotonic() - start < 5
        assert _get(server.url(path))[0] == 200  # its slot is free again
    finally:
        server.stop()


# --- make view: any path, the results tree of $REPLICATION_RESULTS ------------------------------
def _make_view(env: dict, *args: str) -> tuple[str, list[str]]:
    """Runs ``make view WEB=1 PORT=0 ...``, returns the served file names, stops it."""
    proc = subprocess.Popen(
        ["make", "-s", "-o", ".venv/.installed", f"PY={sys.executable}", "view", "WEB=1",
         "PORT=0", *args],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, "DISPLAY": "", **env}, start_new_session=True,
        preexec_fn=_interruptible,
    )  # fmt: skip
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("open "):
                break
        assert lines and lines[-1].startswith("open "), "".join(lines)
        query = urllib.parse.urlsplit(lines[-1].split()[1]).query
        files = [v for k, v in urllib.parse.parse_qsl(query) if k == "url"]
        served = next(line for line in lines if line.startswith("serving "))
        return served, [urllib.parse.unquote(urllib.parse.urlsplit(f).path) for f in files]
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(60)


@pytest.fixture(scope="module")
def spaced(rrd, tmp_path_factory):
    """A results tree whose path has a space in it, with the small recording in it."""
    root = tmp_path_factory.mktemp("view") / "my results"
    (root / "recordings").mkdir(parents=True)
    for suffix in (".rrd", ".rbl"):
        (root / "recordings" / f"b{suffix}").write_bytes(rrd.with_suffix(suffix).read_bytes())
    return root


def test_make_view_takes_a_path_with_spaces(spaced):
    rrd = spaced / "recordings" / "b.rrd"
    served, files = _make_view({}, f"RRD={rrd}")
    assert served.strip() == f"serving {rrd}, {rrd.with_suffix('.rbl')}"
    assert files == ["/b.rrd", "/b.rbl"]


def test_make_view_finds_the_recordings_of_replication_results(spaced):
    served, files = _make_view({paths.RESULTS_ENV: str(spaced)})
    assert served.strip().startswith(f"serving {spaced / 'recordings' / 'b.rrd'}")
    assert files == ["/b.rrd", "/b.rbl"]
    empty = spaced.parent / "no recordings"
    empty.mkdir()
    proc = subprocess.run(
        ["make", "-s", "-o", ".venv/.installed", f"PY={sys.executable}", "view", "WEB=1"],
        cwd=REPO, capture_output=True, text=True, timeout=120,
        env={**os.environ, "DISPLAY": "", paths.RESULTS_ENV: str(empty)},
    )  # fmt: skip
    assert proc.returncode != 0
    assert f"no recording in {empty / 'recordings'}" in proc.stderr


# --- make lab as root ---------------------------------------------------------------------------
def test_make_lab_says_so_when_it_adds_allow_root(capsys):
    assert lab.root_options(["--port=1"], euid=0) == ["--port=1", "--allow-root"]
    assert "running as root: passing --allow-root" in capsys.readouterr().err
    assert lab.root_options(["--port=1"], euid=1000) == ["--port=1"]
    assert lab.root_options(["--allow-root"], euid=0) == ["--allow-root"]
    assert capsys.readouterr().err == ""  # nothing added, nothing said
    dry = subprocess.run(
        ["make", "-n", "-o", ".venv/.installed", "lab"], cwd=REPO, capture_output=True, text=True
    )
    assert "-m replication.outputs.lab" in dry.stdout and "--allow-root" not in dry.stdout


def test_make_lab_as_root_passes_the_option_it_announced(monkeypatch, capsys):
    monkeypatch.setattr(lab.os, "geteuid", lambda: 0)
    monkeypatch.setattr(lab, "write_overrides", lambda: False)
    ran = []
    monkeypatch.setattr(lab.os, "execv", lambda path, argv: ran.append(argv))
    lab.main(["--no-browser"])
    assert ran and ran[0][-2:] == ["--no-browser", "--allow-root"]
    assert "--allow-root" in capsys.readouterr().err


# --- make check-viewer's measurements, on pictures drawn here --------------------------------
sys.path.insert(0, str(REPO / "tools"))
import check_viewer  # noqa: E402

#: The viewport of Rerun 0.41's web viewer in a 1600 x 1000 page (top bar above, collapsed
#: time panel below), and a legend row's height there, px (measured on its screenshots).
VIEWPORT = check_viewer.Rect(0, 36, 1600, 971)
LEGEND_ROW = 23


def _page() -> np.ndarray:
    img = np.full((1000, 1600, 3), 255, dtype=np.int16)
    img[35] = img[971] = 223  # the top bar's and the time panel's separators
    return img


def test_the_viewport_lies_between_the_top_bar_and_the_time_panel():
    assert check_viewer.viewport(_page()) == VIEWPORT


def test_tab_titles_are_told_apart_by_their_gaps():
    img = _page()
    bar = check_viewer.Rect(0, 36, 1600, 64)
    for a, b in ((10, 40), (44, 120), (140, 260), (278, 300)):  # a word gap of 4 px in one
        img[44:56, a:b] = 90
    assert check_viewer.tab_titles(img, bar) == [(10, 119), (140, 259), (278, 299)]


def test_a_plot_with_lines_is_told_from_an_empty_one():
    view = check_viewer.Rect(900, 64, 1600, 366)
    empty = _page()
    empty[100:360:20, 940:1590] = 230  # grid lines
    empty[100:360, 960:1590:40] = 230
    empty[300:312, 905:950] = 80  # axis labels
    assert check_viewer.line_share(empty, view) == 0.0
    legend = empty.copy()
    legend[110:118, 1500:1508] = (31, 119, 180)  # a legend's swatch alone
    assert check_viewer.line_share(legend, view) < 0.05
    drawn = empty.copy()
    xs = np.arange(950, 1590)
    ys = (230 + 60 * np.sin(xs / 40)).astype(int)
    drawn[ys, xs] = (31, 119, 180)
    assert check_viewer.line_share(drawn, view) > 0.9


def _q_plot_height(shares, tmp_path) -> int:
    panel = blueprint.PolicyPanel(entity="Q", label="Q · gazebo", limit=9.75, q_values=True)
    path = tmp_path / "q.rbl"
    blueprint.save(blueprint.rollouts([panel]), "replication", path)
    root, _ = blueprint.read(path)
    column = root.children[0].children[1]
    column.shares = list(shares)
    (q,) = [r for v, r in check_viewer.layout(root, VIEWPORT) if v.name == "Q value per action"]
    inset = check_viewer.PLOT_INSET
    return q.y1 - q.y0 - check_viewer.VIEW_TITLE - inset["top"] - inset["bottom"]


def test_the_q_legend_fits_its_plot(tmp_path):
    legend = 10 * LEGEND_ROW + 12  # ten actions, and the legend's frame
    assert _q_plot_height(blueprint.PLOT_SHARES, tmp_path) >= legend
    assert _q_plot_height([1, 1, 1, 1], tmp_path) < legend  # four equal plots: cut off, as it was


# --- make check-viewer itself, in headless Chromium (minutes: `make test-slow`) ---------------
def _curves(tmp_path, name: str) -> Path:
    table = pd.DataFrame(
        {
            "key": ["a"] * 40 + ["b"] * 40,
            "kind": "qlearning",
            "scenario": "gazebo",
            "alpha": [0.7] * 40 + [0.8] * 40,
            "seed": 0,
            "episode": list(range(40)) * 2,
            "return": np.r_[np.linspace(0, 300, 40), np.linspace(0, 100, 40)],
            "length": 1,
            "epsilon": 1.0,
        }
    )
    path = tmp_path / f"{name}.rrd"
    with recording.Recording(path) as rec:
        rec.learning_curves(table, moving_average=5)
    return path


@pytest.mark.slow
@pytest.mark.skipif(not shutil.which("chromium"), reason="needs Debian's chromium")
def test_check_viewer_fails_on_the_old_curve_layout_and_passes_on_the_new(tmp_path, monkeypatch):
    new = _curves(tmp_path, "new")

    def old_view(c):  # the layout before: a filter Rerun 0.41 matches nothing with
        origin = "/" + c.series[0].rsplit("/", 2)[0]
        return rrb.TimeSeriesView(origin=origin, contents=["+ $origin/**/return_ma"], name=c.label)

    monkeypatch.setattr(blueprint, "_curve_view", old_view)
    old = _curves(tmp_path, "old")
    out = tmp_path / "shots"
    assert check_viewer.main([str(old), "--out-dir", str(out)]) == 1
    assert check_viewer.main([str(new), "--out-dir", str(out)]) == 0
    assert sorted(p.name for p in (out / "new").glob("*.png")) == ["01_learning_curves.png"]
