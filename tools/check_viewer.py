"""``make check-viewer``: Rerun's web viewer on a recording, screenshotted in headless Chromium.

The real-browser check of the recordings and their blueprints: serves the recording with
:class:`replication.outputs.viewer.WebViewer`, opens the page in Debian's ``chromium`` (headless,
software GL: ``--use-angle=swiftshader --enable-unsafe-swiftshader``), drives it over the
Chrome DevTools protocol (``--remote-debugging-port``), and saves a screenshot once the
viewer has drawn and the picture has settled. It fails when the canvas is blank: the
screenshot's pixel standard deviation below ``--min-std``, or its share of distinct
colours too small, as the page is before the viewer draws.

    python tools/check_viewer.py results/recordings/04_controllers.rrd --out build/viewer.png

Prints the screenshot's path, its statistics, and the viewer's console warnings and errors.
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from replication import lifetime  # noqa: E402
from replication.outputs import viewer  # noqa: E402

CHROMIUM_FLAGS = (
    "--headless",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-sandbox",  # root in a container
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-background-networking",
    "--disable-extensions",
    "--mute-audio",
    # A headless page counts as hidden: without these it may stop drawing frames.
    "--disable-renderer-backgrounding",
    "--disable-background-timer-throttling",
    "--disable-backgrounding-occluded-windows",
)


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    raise SystemExit("no chromium: apt-get install -y chromium (make check-viewer does)")


def image_stats(png: bytes) -> dict[str, float]:
    """Pixel statistics of a screenshot: grey-level standard deviation, distinct colours."""
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.float64)
    grey = img.mean(axis=2)
    colours = np.unique(img.reshape(-1, 3).astype(np.uint8), axis=0)
    return {"std": float(grey.std()), "colours": float(len(colours))}


def _difference(a: bytes, b: bytes) -> float:
    """Mean absolute grey-level difference of two screenshots of one size."""
    x, y = (np.asarray(Image.open(io.BytesIO(v)).convert("L"), dtype=np.float64) for v in (a, b))
    return float(np.abs(x - y).mean()) if x.shape == y.shape else float("inf")


class DevTools:
    """A minimal Chrome DevTools protocol client over one page's websocket."""

    def __init__(self, ws_url: str):
        import websocket  # websocket-client

        self.ws = websocket.create_connection(ws_url, timeout=120, suppress_origin=True)
        self.next_id = 0
        self.events: list[dict] = []

    def call(self, method: str, **params):
        self.next_id += 1
        my_id = self.next_id
        self.ws.send(json.dumps({"id": my_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if len(self.events) < 10_000:
                self.events.append(msg)
            if msg.get("id") == my_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def close(self) -> None:
        self.ws.close()


def _page_websocket(port: int, timeout: float = 60.0) -> str:
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise RuntimeError("chromium's DevTools endpoint did not come up")
        time.sleep(0.5)


def _devtools_port(profile: Path, proc: subprocess.Popen, timeout: float = 60.0) -> int:
    marker = profile / "DevToolsActivePort"
    deadline = time.monotonic() + timeout
    while not marker.is_file() or not marker.read_text().strip():
        if proc.poll() is not None:
            raise RuntimeError(f"chromium exited with {proc.returncode}")
        if time.monotonic() > deadline:
            raise RuntimeError("chromium did not report its DevTools port")
        time.sleep(0.2)
    return int(marker.read_text().split()[0])


def screenshot(
    url: str,
    out: Path,
    size: tuple[int, int] = (1600, 1000),
    settle: float = 8.0,
    timeout: float = 240.0,
    min_std: float = 12.0,
) -> tuple[dict[str, float], list[str]]:
    """Loads ``url`` in headless Chromium and writes a screenshot to ``out`` once the page
    is not blank and two screenshots ``settle`` s apart agree (or at ``timeout``).

    Returns the screenshot's :func:`image_stats` and the page's console warnings/errors.
    """
    with tempfile.TemporaryDirectory(prefix="check-viewer-") as profile:
        proc = subprocess.Popen(
            [
                chromium(),
                *CHROMIUM_FLAGS,
                f"--user-data-dir={profile}",
                f"--window-size={size[0]},{size[1]}",
                "--remote-debugging-port=0",
                "about:blank",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=lifetime.set_parent_death_signal,
        )
        try:
            port = _devtools_port(Path(profile), proc)
            dt = DevTools(_page_websocket(port))
            dt.call("Runtime.enable")
            dt.call("Log.enable")
            dt.call(
                "Emulation.setDeviceMetricsOverride",
                width=size[0],
                height=size[1],
                deviceScaleFactor=1,
                mobile=False,
            )
            dt.call("Page.bringToFront")
            dt.call("Page.navigate", url=url)
            start = time.monotonic()
            previous = None
            png = b""
            while True:
                time.sleep(settle)
                png = base64.b64decode(dt.call("Page.captureScreenshot", format="png")["data"])
                std = image_stats(png)["std"]
                drawn = std >= min_std
                diff = _difference(previous, png) if previous is not None else float("nan")
                print(
                    f"  {time.monotonic() - start:5.0f} s: pixel std {std:.1f}, change {diff:.2f}",
                    file=sys.stderr,
                    flush=True,
                )
                if drawn and previous is not None and diff < 0.5:
                    break
                previous = png if drawn else None
                if time.monotonic() - start > timeout:
                    break
            messages = _console(dt.events)
            dt.close()
        finally:
            proc.terminate()
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(png)
    return image_stats(png), messages


def _console(events: list[dict]) -> list[str]:
    """The page's console warnings and errors, first lines only, each once (with a count)."""
    out = []
    for e in events:
        if e.get("method") == "Runtime.consoleAPICalled":
            p = e["params"]
            if p.get("type") in ("warning", "error"):
                text = " ".join(str(a.get("value", a.get("description", ""))) for a in p["args"])
                out.append(f"{p['type']}: {text}")
        elif e.get("method") == "Log.entryAdded":
            entry = e["params"]["entry"]
            if entry.get("level") in ("warning", "error"):
                out.append(f"{entry['level']}: {entry.get('text', '')}")
    counts: dict[str, int] = {}
    for m in out:
        first = m.strip().splitlines()[0] if m.strip() else m
        counts[first] = counts.get(first, 0) + 1
    return [m if n == 1 else f"{m}  (x{n})" for m, n in counts.items()]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("rrd", nargs="?", help="the recording (default: the first in results)")
    p.add_argument("--out", default="build/check-viewer.png", help="the screenshot (PNG)")
    p.add_argument("--width", type=int, default=1600)
    p.add_argument("--height", type=int, default=1000)
    p.add_argument("--min-std", type=float, default=12.0, help="blank below this pixel std")
    p.add_argument("--min-colours", type=int, default=64, help="blank below this many colours")
    p.add_argument("--timeout", type=float, default=240.0, help="seconds to wait for a picture")
    args = p.parse_args(argv)
    rrd = Path(args.rrd) if args.rrd else viewer.default_recording()
    if rrd is None:
        raise SystemExit("no recording: run 'make replicate' first or pass RRD=path.rrd")
    out = Path(args.out)
    with viewer.WebViewer(rrd, port=0) as v:
        print(f"viewer: {v.url}")
        stats, messages = screenshot(
            v.url, out, (args.width, args.height), timeout=args.timeout, min_std=args.min_std
        )
    print(f"screenshot: {out}  (pixel std {stats['std']:.1f}, {stats['colours']:.0f} colours)")
    for m in messages:
        print(f"  console {m}")
    if stats["std"] < args.min_std or stats["colours"] < args.min_colours:
        print(
            f"BLANK: pixel std {stats['std']:.1f} < {args.min_std} or "
            f"{stats['colours']:.0f} colours < {args.min_colours}"
        )
        return 1
    print("not blank")
    return 0


if __name__ == "__main__":
    sys.exit(main())
