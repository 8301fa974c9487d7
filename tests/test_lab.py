"""``make lab``: a fresh JupyterLab server opening every notebook logs no error.

One server is started as ``make lab`` starts it (:func:`replication.outputs.lab.lab_command`), on a
free port with a token. For each notebook it does what JupyterLab's first load of it does
on the wire: the page, the notebook through jupytext's contents manager, a session with
the ``replication`` kernel, a kernel websocket closed before its handshake (the race
behind the first page load's 500 from jupyter_server), and a
kernel websocket that completes a ``kernel_info`` round trip. Then the server's whole log
must hold no error, no traceback and no kernel warning. Run with ``make test-lab``.
"""

from __future__ import annotations

import asyncio
import base64
import json
import os
import socket
import subprocess
import time
import urllib.request
import uuid
from pathlib import Path

import pytest
from tornado.websocket import websocket_connect

from replication import paths
from replication.outputs import lab

#: A real server and seven kernels: 40 s on an idle 2-core machine, minutes on a loaded
#: one, so these run in ``make test-lab`` (marker ``lab``), not in ``make test``.
LAB = pytest.mark.lab

NOTEBOOKS = sorted(p.name for p in paths.NOTEBOOKS.glob("[0-9]*.py"))
TOKEN = uuid.uuid4().hex


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, port: int, log: Path):
        self.port, self.log = port, log
        self.base = f"http://127.0.0.1:{port}"

    def request(self, method: str, path: str, body=None, raw: bool = False):
        data = None if body is None else json.dumps(body).encode()
        headers = {"Authorization": f"token {TOKEN}", "Content-Type": "application/json"}
        req = urllib.request.Request(self.base + path, data=data, method=method, headers=headers)
        with urllib.request.urlopen(req, timeout=60) as r:
            payload = r.read()
            return (r.status, payload) if raw else json.loads(payload or b"null")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lab")
    port, log = _free_port(), tmp / "server.log"
    options = [
        f"--port={port}",
        "--ip=127.0.0.1",
        "--no-browser",
        f"--IdentityProvider.token={TOKEN}",
        f"--ServerApp.root_dir={paths.NOTEBOOKS}",
    ]
    if os.geteuid() == 0:
        options.append("--allow-root")
    env = dict(os.environ, JUPYTER_RUNTIME_DIR=str(tmp / "runtime"))
    with log.open("w") as out:
        proc = subprocess.Popen(
            lab.lab_command(*options), stdout=out, stderr=subprocess.STDOUT, cwd=tmp, env=env
        )
    s = Server(port, log)
    try:
        deadline = time.monotonic() + 180
        while True:
            try:
                s.request("GET", "/api/status")
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"the server did not start:\n{log.read_text()}") from None
                time.sleep(0.2)
        yield s
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _close_before_handshake(server: Server, kernel_id: str) -> None:
    """Sends a websocket upgrade for the kernel's channels and hangs up at once."""
    key = base64.b64encode(os.urandom(16)).decode()
    request = (
        f"GET /api/kernels/{kernel_id}/channels?session_id={uuid.uuid4().hex}&token={TOKEN} "
        f"HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\nUpgrade: websocket\r\n"
        f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
        "Sec-WebSocket-Protocol: v1.kernel.websocket.jupyter.org\r\n\r\n"
    )
    with socket.create_connection(("127.0.0.1", server.port)) as sock:
        sock.sendall(request.encode())


async def _kernel_info(server: Server, kernel_id: str) -> dict:
    """A kernel_info round trip over the kernel websocket (the JSON protocol)."""
    session = uuid.uuid4().hex
    url = f"ws://127.0.0.1:{server.port}/api/kernels/{kernel_id}/channels"
    ws = await websocket_connect(f"{url}?session_id={session}&token={TOKEN}")
    msg_id = uuid.uuid4().hex
    header = {
        "msg_id": msg_id,
        "msg_type": "kernel_info_request",
        "session": session,
        "username": "test",
        "version": "5.3",
        "date": "",
    }
    msg = {"header": header, "parent_header": {}, "metadata": {}, "content": {}}
    await ws.write_message(json.dumps({**msg, "channel": "shell"}))
    try:
        while True:
            reply = json.loads(await asyncio.wait_for(ws.read_message(), timeout=60))
            if reply.get("parent_header", {}).get("msg_id") == msg_id and (
                reply["header"]["msg_type"] == "kernel_info_reply"
            ):
                return reply["content"]
    finally:
        ws.close()


@pytest.fixture(scope="module")
def opened(server):
    """Every notebook opened as JupyterLab's first load opens it; then the server log."""
    contents, languages = {}, {}
    for name in NOTEBOOKS:
        status, page = server.request("GET", f"/lab/tree/{name}", raw=True)
        assert status == 200 and b"jupyter-config-data" in page
        contents[name] = server.request("GET", f"/api/contents/{name}?type=notebook&content=1")
        session = server.request(
            "POST",
            "/api/sessions",
            {"path": name, "name": name, "type": "notebook", "kernel": {"name": "replication"}},
        )
        kernel_id = session["kernel"]["id"]
        _close_before_handshake(server, kernel_id)
        info = asyncio.run(_kernel_info(server, kernel_id))
        assert info["status"] == "ok" and info["language_info"]["name"] == "python"
        languages[name] = info["language_info"]
        server.request("DELETE", f"/api/sessions/{session['id']}", raw=True)
    time.sleep(1.0)  # let the server log the kernels' shutdowns
    specs = server.request("GET", "/api/kernelspecs")["kernelspecs"]
    return contents, server.log.read_text(), languages, specs


@LAB
def test_opening_a_notebook_changes_none_of_its_metadata(opened):
    """When its kernel starts, JupyterLab sets the notebook's ``kernelspec`` to the spec's
    (name, display_name, language) and its ``language_info`` to the kernel's
    ``kernel_info`` reply; @jupyter/ydoc's ``setMetadata`` does nothing for a value
    deep-equal to the current one. So a notebook whose jupytext header holds exactly those
    values is not marked modified on opening (and ``notebook_metadata_filter:
    language_info`` keeps them in the header when JupyterLab saves it)."""
    contents, _, languages, specs = opened
    spec = specs["replication"]["spec"]
    expected_spec = {"name": "replication", "display_name": spec["display_name"]}
    expected_spec["language"] = spec["language"]
    for name, model in contents.items():
        metadata = model["content"]["metadata"]
        assert metadata["kernelspec"] == expected_spec, name
        header, reported = dict(metadata["language_info"]), dict(languages[name])
        header_version, kernel_version = header.pop("version"), reported.pop("version")
        assert header == reported, name
        assert "language_info" in metadata["jupytext"]["notebook_metadata_filter"], name
        if header_version != kernel_version:
            pytest.skip(
                f"the headers' language_info.version {header_version} is not this "
                f"machine's Python {kernel_version}: JupyterLab marks the notebooks modified"
            )


@LAB
def test_the_notebooks_open_as_notebooks_with_the_replication_kernel(opened):
    contents = opened[0]
    assert len(contents) >= 7
    for name, model in contents.items():
        assert model["type"] == "notebook", name
        assert model["content"]["metadata"]["kernelspec"]["name"] == "replication", name


@LAB
def test_opening_every_notebook_logs_no_server_error(opened):
    log = opened[1]
    assert "Kernel started" in log
    bad = [
        line
        for line in log.splitlines()
        if line.startswith(("[E ", "[C "))
        or "Traceback" in line
        or "kernel_ws_protocol" in line
        or "Uncaught exception" in line
        or " 500 " in line
    ]
    assert not bad, log


@LAB
def test_kernels_start_without_the_tcp_warning(opened):
    """The server provisions CurveZMQ keys (``transport_encryption=auto``), so IPKernelApp
    does not warn that it runs over TCP without encryption; nor does it warn otherwise.
    (The server's one remaining warning, tornado 6.6's "websocket_ping_timeout cannot be
    longer than the websocket_ping_interval", is about jupyter_server's ping settings in
    milliseconds and is not a kernel's.)"""
    log = opened[1]
    assert "IPKernelApp" not in log and "without encryption" not in log, log


def test_overrides_are_written_only_when_they_differ(tmp_path):
    path = tmp_path / "settings" / "overrides.json"
    assert lab.write_overrides(path)
    assert json.loads(path.read_text()) == lab.LAB_OVERRIDES
    os.utime(path, ns=(1_000_000_000, 1_000_000_000))
    assert not lab.write_overrides(path)
    assert path.stat().st_mtime_ns == 1_000_000_000
    path.write_text("{}\n")
    assert lab.write_overrides(path)
    assert json.loads(path.read_text()) == lab.LAB_OVERRIDES
