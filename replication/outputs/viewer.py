"""Looking at a recording: Rerun's native viewer, or its web viewer served on 127.0.0.1.

``make view`` runs ``python -m replication.outputs.viewer``. With a display it starts the native
viewer on the recording and its blueprint (``<name>.rbl`` beside ``<name>.rrd``). With
``--web`` (``make view WEB=1``), or when there is no ``$DISPLAY``, it serves instead:

* the recording and its blueprint over plain HTTP, from a small file server that serves
  those two files and nothing else (:class:`FileServer`, on ``127.0.0.1``): at most
  :data:`MAX_CONNECTIONS` connections at once on :data:`THREADS` threads (one more is
  answered 503 at once; an idle connection is closed after :data:`IDLE_TIMEOUT` s), and
  cross-origin reads allowed only to the viewer page's own origin (a request from any
  other page's origin is refused with 403);
* Rerun's web viewer (``rerun --serve-web --bind 127.0.0.1``), told to load both URLs;

and prints the page's URL (:attr:`WebViewer.url`). Forward the two ports over ssh to look
from another machine. The ``rerun`` child dies with this process (a parent-death signal),
so stopping it (Ctrl-C) leaves nothing running.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import http.server
import importlib.util
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
from pathlib import Path

from replication import lifetime, paths

#: Where both servers listen.
HOST = "127.0.0.1"
#: The web viewer's default port (Rerun's own default).
WEB_PORT = 9090
#: How long to wait for ``rerun`` to report its web server, s.
START_TIMEOUT = 60.0
#: The file server's worker threads, and the connections it holds at once (the rest: 503).
THREADS = 4
MAX_CONNECTIONS = 16
#: The file server closes a connection idle for this long, s.
IDLE_TIMEOUT = 30.0
_HOSTING = re.compile(r"Hosting a web-viewer at (http://[^\s]+)")


def rerun_executable() -> str:
    """The ``rerun`` binary itself: the one ``rerun-sdk`` ships in ``rerun_cli`` (the venv's
    ``bin/rerun`` is a Python wrapper that runs it as a grandchild, which a signal to the
    wrapper would leave running), else ``$RERUN_CLI_PATH``, else ``rerun`` on ``PATH``."""
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        binary = Path(spec.origin).parent / "rerun"
        if binary.is_file():
            return str(binary)
    return shutil.which("rerun") or "rerun"


def blueprint_path(rrd: str | Path) -> Path:
    """The blueprint file of a recording: the same stem, suffix ``.rbl``."""
    return Path(rrd).with_suffix(".rbl")


def default_recording() -> Path | None:
    """The first recording (by name) under the results tree's ``recordings/``, if any."""
    found = sorted(paths.recordings(create=False).glob("*.rrd"))
    return found[0] if found else None


class _Handler(http.server.BaseHTTPRequestHandler):
    server: FileServer
    timeout = IDLE_TIMEOUT  # socket timeout of each connection (StreamRequestHandler)

    def do_GET(self) -> None:  # noqa: N802 - the stdlib's name
        self._send(body=True)

    def do_HEAD(self) -> None:  # noqa: N802
        self._send(body=False)

    def do_OPTIONS(self) -> None:  # noqa: N802 - a CORS preflight
        if self._origin_refused():
            return
        self.send_response(204)
        self._cors()
        self.end_headers()

    def _origin_refused(self) -> bool:
        """Answers 403 to a request from a page of another origin than the viewer's."""
        origin = self.headers.get("Origin")
        if origin is None or origin in self.server.allowed_origins:
            return False
        self.send_error(403, "origin not allowed")
        return True

    def _cors(self) -> None:
        origin = self.headers.get("Origin")
        if origin is not None and origin in self.server.allowed_origins:
            self.send_header("Access-Control-Allow-Origin", origin)
            self.send_header("Access-Control-Allow-Methods", "GET, HEAD, OPTIONS")
            self.send_header("Access-Control-Allow-Headers", "Range")
        self.send_header("Vary", "Origin")

    def _send(self, body: bool) -> None:
        if self._origin_refused():
            return
        name = urllib.parse.unquote(urllib.parse.urlsplit(self.path).path.lstrip("/"))
        path = self.server.files.get(name)
        if path is None or not path.is_file():
            self.send_error(404, "not served here")
            return
        data = path.read_bytes()  # recordings are a few MB
        self.send_response(200)
        self._cors()
        self.send_header("Content-Type", "application/octet-stream")
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        if body:
            self.wfile.write(data)

    def log_message(self, format: str, *args) -> None:  # noqa: A002 - quiet
        pass


_BUSY = b"HTTP/1.0 503 Service Unavailable\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"


class FileServer(http.server.HTTPServer):
    """Serves exactly the given files, by name, at ``http://127.0.0.1:<port>/<name>``, on
    a pool of :data:`THREADS` threads, holding at most ``max_connections`` connections.

    :meth:`allow` names the viewer page's origin, the one whose pages may read the files
    (as ``127.0.0.1`` or ``localhost``, its port); requests without an ``Origin`` header (not
    from a web page) are served, requests from any other origin get 403.
    """

    def __init__(
        self,
        files: list[Path],
        host: str = HOST,
        port: int = 0,
        max_connections: int = MAX_CONNECTIONS,
        threads: int = THREADS,
    ):
        super().__init__((host, port), _Handler)
        self.files = {p.name: Path(p) for p in files}
        self.allowed_origins: frozenset[str] = frozenset()
        self._slots = threading.BoundedSemaphore(max_connections)
        self._open: set[socket.socket] = set()  # connections held, closed by stop()
        self._lock = threading.Lock()
        self._pool = concurrent.futures.ThreadPoolExecutor(threads, thread_name_prefix="rrd-files")
        self._thread = threading.Thread(target=self.serve_forever, name="rrd-files", daemon=True)
        self._thread.start()

    def process_request(self, request, client_address) -> None:
        """Hands the connection to the pool, or answers 503 when ``max_connections`` are held."""
        if not self._slots.acquire(blocking=False):
            try:
                request.sendall(_BUSY)
            except OSError:
                pass
            self.shutdown_request(request)
            return
        with self._lock:
            self._open.add(request)
        self._pool.submit(self._serve, request, client_address)

    def _serve(self, request, client_address) -> None:
        try:
            self.finish_request(request, client_address)
        except Exception:
            self.handle_error(request, client_address)
        finally:
            with self._lock:
                self._open.discard(request)
            self._slots.release()  # before the close: a client that saw it may come back
            self.shutdown_request(request)

    def handle_error(self, request, client_address) -> None:
        pass  # a client that went away, or timed out: nothing to report

    def allow(self, page_url: str) -> None:
        """Lets pages served from ``page_url``'s origin read the files."""
        parts = urllib.parse.urlsplit(page_url)
        hosts = {
            parts.hostname,
            *(("127.0.0.1", "localhost") if parts.hostname in (HOST, "localhost") else ()),
        }
        self.allowed_origins = frozenset(f"{parts.scheme}://{h}:{parts.port}" for h in hosts)

    def url(self, path: Path) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/{urllib.parse.quote(path.name)}"

    def stop(self) -> None:
        """Stops serving, ends the connections still held, and joins every thread."""
        self.shutdown()
        self.server_close()
        self._thread.join()
        with self._lock:
            held = list(self._open)
        for request in held:
            try:
                request.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._pool.shutdown(wait=True, cancel_futures=True)


class WebViewer:
    """Rerun's web viewer on a recording (and its blueprint), served on ``127.0.0.1``.

    A context manager: ``with WebViewer(rrd) as v: print(v.url)``. ``port`` 0 picks a free
    port for the viewer page (the file server always picks one).
    """

    def __init__(self, rrd: str | Path, port: int = WEB_PORT, host: str = HOST):
        self.rrd = Path(rrd)
        if not self.rrd.is_file():
            raise FileNotFoundError(f"no recording at {self.rrd}")
        rbl = blueprint_path(self.rrd)
        self.files = [self.rrd] + ([rbl] if rbl.is_file() else [])
        self.host = host
        self.port = int(port)
        self.files_server: FileServer | None = None
        self.process: subprocess.Popen | None = None
        self.viewer_root: str | None = None
        self.url: str | None = None
        self._log: list[str] = []

    def file_urls(self) -> list[str]:
        """The HTTP URLs of the recording and its blueprint."""
        assert self.files_server is not None, "not started"
        return [self.files_server.url(p) for p in self.files]

    def start(self) -> WebViewer:
        self.files_server = FileServer(self.files, self.host)
        urls = self.file_urls()
        cmd = [
            rerun_executable(),
            "--serve-web",
            "--bind",
            self.host,
            "--web-viewer-port",
            str(self.port),
            *urls,
        ]
        self.process = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            preexec_fn=lifetime.set_parent_death_signal,
        )
        found = threading.Event()

        def read(stream) -> None:
            for line in stream:
                self._log.append(line.rstrip())
                m = _HOSTING.search(re.sub(r"\x1b\[[0-9;]*m", "", line))
                if m and not found.is_set():
                    self.viewer_root = m.group(1).rstrip("/")
                    found.set()

        threading.Thread(target=read, args=(self.process.stdout,), daemon=True).start()
        deadline = time.monotonic() + START_TIMEOUT
        while not found.wait(0.1):
            if self.process.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError("rerun did not start its web viewer:\n" + "\n".join(self._log))
        self.files_server.allow(self.viewer_root)
        query = urllib.parse.urlencode([("url", u) for u in urls])
        self.url = f"{self.viewer_root}/?{query}"
        return self

    def log_tail(self, lines: int) -> list[str]:
        """The last ``lines`` lines the ``rerun`` child printed."""
        return self._log[-lines:]

    def stop(self) -> None:
        """Stops the ``rerun`` child (and waits for it) and the file server."""
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if self.files_server is not None:
            self.files_server.stop()
            self.files_server = None

    def __enter__(self) -> WebViewer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def native(rrd: Path) -> int:
    """Runs the native viewer on the recording and its blueprint; its exit code."""
    rbl = blueprint_path(rrd)
    cmd = [rerun_executable(), str(rrd), *([str(rbl)] if rbl.is_file() else [])]
    return subprocess.call(cmd)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m replication.outputs.viewer",
        description="Open a recording in Rerun's viewer: native with a display, else (or "
        "with --web) the web viewer served on 127.0.0.1.",
    )
    parser.add_argument(
        "rrd",
        nargs="?",
        help="the recording (default: the first in the results tree's recordings/)",
    )
    parser.add_argument("--web", action="store_true", help="serve the web viewer")
    parser.add_argument("--port", type=int, default=WEB_PORT, help="the web viewer's port")
    args = parser.parse_args(argv)
    rrd = Path(args.rrd) if args.rrd else default_recording()
    if rrd is None:
        where = paths.recordings(create=False)
        parser.error(f"no recording in {where}: run 'make replicate' first or pass RRD=path.rrd")
    if not rrd.is_file():
        parser.error(f"no recording at {rrd}")
    if not (args.web or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("no display: serving the web viewer instead (make view WEB=1)")
        args.web = True
    if not args.web:
        return native(rrd)
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        with WebViewer(rrd, port=args.port) as v:
            print(f"serving {', '.join(str(p) for p in v.files)}")
            print(f"open {v.url}", flush=True)
            print("(Ctrl-C stops it; from another machine forward both ports with ssh -L)")
            try:
                while not stop.wait(0.5):
                    if v.process is not None and v.process.poll() is not None:
                        print("rerun exited:\n" + "\n".join(v.log_tail(20)), file=sys.stderr)
                        return 1
            except KeyboardInterrupt:
                pass
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


if __name__ == "__main__":
    sys.exit(main())
