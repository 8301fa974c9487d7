"""``make check-viewer``: every tab of each recording clicked in Rerun's web viewer, and a
check that every time-series view drew lines.

For each recording (those named, else every ``recordings/*.rrd`` of the results tree):

1. its blueprint (``<name>.rbl``) is read back (:func:`replication.outputs.blueprint.read`):
   the tabs, depth first, and the views of each, with the shares that place them;
2. Rerun's web viewer serves it (:class:`replication.outputs.viewer.WebViewer`), loaded in
   Debian's ``chromium`` (headless, software GL: ``--use-angle=swiftshader``) and driven over
   the Chrome DevTools protocol;
3. each tab is found in its tab bar (the title's pixel columns), clicked, and screenshotted
   once the picture has settled: ``<out-dir>/<recording>/<NN>_<tab>.png``;
4. in each time-series view of the tab, placed as the viewer places it (:func:`layout`),
   the plot area's share of pixel columns that hold a coloured pixel is measured. A drawn
   line spans the plot; an empty plot has none (its grid, axes and text are grey, and
   without data it has no legend). Below ``--min-lines`` the view is blank.

Exits 1 if any time-series view is blank, a tab is not found in its bar, or a recording
has no blueprint. Software GL is slow: a recording takes minutes.

    python tools/check_viewer.py results/recordings/02_qlearning.rrd --out-dir build/check-viewer
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from replication import lifetime, paths  # noqa: E402
from replication.outputs import blueprint, viewer  # noqa: E402

CHROMIUM_FLAGS = (
    "--headless",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-sandbox",  # root in a container
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--mute-audio",
    # A headless page counts as hidden: without these it may stop drawing frames.
    "--disable-renderer-backgrounding",
    "--disable-background-timer-throttling",
    "--disable-backgrounding-occluded-windows",
)
#: Rerun 0.41's web viewer at device scale 1, measured on its screenshots: a tab bar's
#: height, a view's title bar, and the plot's axes inside a time-series view, px.
TAB_BAR = 28
VIEW_TITLE = 24
PLOT_INSET = {"left": 40, "right": 4, "top": 2, "bottom": 20}
#: Two tab titles are this many pixel columns apart at least (words of one title: fewer).
TAB_GAP = 10


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    raise SystemExit("no chromium: apt-get install -y chromium (make check-viewer does)")


def _image(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _difference(a: np.ndarray, b: np.ndarray) -> float:
    """Mean absolute difference of two screenshots of one size."""
    return float(np.abs(a - b).mean()) if a.shape == b.shape else float("inf")


# --- where the viewer puts things -------------------------------------------------------------
@dataclass(frozen=True)
class Rect:
    x0: int
    y0: int
    x1: int
    y1: int

    def inset(self, left=0, top=0, right=0, bottom=0) -> Rect:
        return Rect(self.x0 + left, self.y0 + top, self.x1 - right, self.y1 - bottom)


def viewport(img: np.ndarray) -> Rect:
    """The area between the top bar and the (collapsed) time panel: between the first and
    the last full-width grey separator row."""
    rows = [
        y
        for y in range(img.shape[0])
        if (img[y] == img[y, 0]).all(axis=1).mean() > 0.97 and 120 < img[y, 0].mean() < 250
    ]
    if len(rows) < 2:
        raise RuntimeError("the viewer's top bar and time panel were not found")
    return Rect(0, rows[0] + 1, img.shape[1], rows[-1])


def _split(lo: int, hi: int, shares: list[float]) -> list[tuple[int, int]]:
    """Consecutive spans of [lo, hi) in proportion to ``shares``, 1 px separators between."""
    total = hi - lo - (len(shares) - 1)
    edges, at = [], float(lo)
    for s in shares:
        size = total * s / sum(shares)
        edges.append((round(at), round(at + size)))
        at += size + 1
    return edges


def layout(node: blueprint.Node, rect: Rect) -> list[tuple[blueprint.Node, Rect]]:
    """Every view under ``node`` with its rectangle, as the viewer lays out ``rect`` (tabs
    show their first child, under a :data:`TAB_BAR`)."""
    if node.is_view:
        return [(node, rect)]
    kids = node.children
    if node.kind == "tabs":
        return layout(kids[0], rect.inset(top=TAB_BAR)) if kids else []
    shares = node.shares if len(node.shares) == len(kids) else [1.0] * len(kids)
    out = []
    if node.kind == "horizontal":
        for kid, (a, b) in zip(kids, _split(rect.x0, rect.x1, shares), strict=True):
            out += layout(kid, Rect(a, rect.y0, b, rect.y1))
    elif node.kind == "vertical":
        for kid, (a, b) in zip(kids, _split(rect.y0, rect.y1, shares), strict=True):
            out += layout(kid, Rect(rect.x0, a, rect.x1, b))
    else:  # grid
        cols = node.grid_columns or int(np.ceil(np.sqrt(len(kids))))
        rows = int(np.ceil(len(kids) / cols))
        xs, ys = _split(rect.x0, rect.x1, [1.0] * cols), _split(rect.y0, rect.y1, [1.0] * rows)
        for k, kid in enumerate(kids):
            (a, b), (c, d) = xs[k % cols], ys[k // cols]
            out += layout(kid, Rect(a, c, b, d))
    return out


def tab_titles(img: np.ndarray, bar: Rect) -> list[tuple[int, int]]:
    """The pixel-column spans of the titles in a tab bar (ink differing from its background)."""
    band = img[bar.y0 + 4 : bar.y1 - 4, bar.x0 : bar.x1]
    background = np.median(band.reshape(-1, 3), axis=0)
    ink = np.flatnonzero((np.abs(band - background).sum(axis=2) > 60).any(axis=0))
    spans: list[list[int]] = []
    for x in ink:
        if spans and x - spans[-1][1] <= TAB_GAP:
            spans[-1][1] = x
        else:
            spans.append([x, x])
    return [(int(bar.x0 + a), int(bar.x0 + b)) for a, b in spans]


def line_share(img: np.ndarray, view: Rect) -> float:
    """The share of the plot area's pixel columns that hold a coloured (drawn) pixel."""
    plot = view.inset(top=VIEW_TITLE).inset(**PLOT_INSET)
    if plot.x1 <= plot.x0 or plot.y1 <= plot.y0:
        return 0.0
    area = img[plot.y0 : plot.y1, plot.x0 : plot.x1]
    coloured = (area.max(axis=2) - area.min(axis=2)) >= 30  # grid, axes and text are grey
    return float(coloured.any(axis=0).mean())


# --- the browser ------------------------------------------------------------------------------
_CLICK_JS = """
((x, y, px, py) => {
  const at = (kind, cx, cy, buttons) => {
    const target = document.elementFromPoint(cx, cy) || document.body;
    const init = {clientX: cx, clientY: cy, bubbles: true, cancelable: true, button: 0,
                  buttons: buttons, pointerId: 1, pointerType: "mouse", isPrimary: true};
    target.dispatchEvent(new PointerEvent("pointer" + kind, init));
    target.dispatchEvent(new MouseEvent("mouse" + kind, init));
  };
  at("move", x, y, 0); at("down", x, y, 1); at("up", x, y, 0); at("move", px, py, 0);
})(%d, %d, %d, %d)
"""


class DevTools:
    """A minimal Chrome DevTools protocol client over one page's websocket."""

    def __init__(self, ws_url: str):
        import websocket  # websocket-client

        self.ws = websocket.create_connection(ws_url, timeout=300, suppress_origin=True)
        self.next_id = 0

    def call(self, method: str, **params):
        self.next_id += 1
        my_id = self.next_id
        self.ws.send(json.dumps({"id": my_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == my_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def screenshot(self) -> np.ndarray:
        return _image(base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"]))

    def click(self, x: int, y: int, park: tuple[int, int]) -> None:
        """A left click at (x, y), then the pointer parked at ``park`` (no hover left).

        The events are dispatched by the page itself in one task, so the viewer sees the
        press and the release in one frame: with software GL a frame can take longer than
        egui's longest click (0.8 s), and a press and a release a frame apart are no click.
        """
        self.call("Runtime.evaluate", expression=_CLICK_JS % (x, y, park[0], park[1]))

    def settled(self, timeout: float, every: float = 3.0) -> np.ndarray:
        """A screenshot once two taken ``every`` s apart agree (or at ``timeout``)."""
        deadline = time.monotonic() + timeout
        previous = None
        while True:
            time.sleep(every)
            img = self.screenshot()
            drawn = img.std() > 12  # the page before the viewer draws is plain
            if drawn and previous is not None and _difference(previous, img) < 0.3:
                return img
            previous = img if drawn else None
            if time.monotonic() > deadline:
                return img


class Browser:
    """Headless chromium with a DevTools port (a context manager yielding a :class:`DevTools`)."""

    def __init__(self, width: int, height: int):
        self.size = (width, height)

    def __enter__(self) -> DevTools:
        self.profile = tempfile.TemporaryDirectory(prefix="check-viewer-")
        self.proc = subprocess.Popen(
            [
                chromium(),
                *CHROMIUM_FLAGS,
                f"--user-data-dir={self.profile.name}",
                f"--window-size={self.size[0]},{self.size[1]}",
                "--remote-debugging-port=0",
                "about:blank",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=lifetime.set_parent_death_signal,
        )
        marker = Path(self.profile.name) / "DevToolsActivePort"
        deadline = time.monotonic() + 60
        while not (marker.is_file() and marker.read_text().strip()):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.__exit__()
                raise RuntimeError("chromium did not report its DevTools port")
            time.sleep(0.2)
        port = int(marker.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            page = next(t for t in json.load(r) if t.get("type") == "page")
        self.devtools = DevTools(page["webSocketDebuggerUrl"])
        w, h = self.size
        self.devtools.call(
            "Emulation.setDeviceMetricsOverride",
            width=w,
            height=h,
            deviceScaleFactor=1,
            mobile=False,
        )
        return self.devtools

    def __exit__(self, *exc) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.profile.cleanup()


# --- the check --------------------------------------------------------------------------------
@dataclass
class Result:
    """One time-series view of one tab: its share of plot columns with a drawn line."""

    tab: str
    view: str
    lines: float
    blank: bool


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_")[:80] or "tab"


class Checker:
    """Clicks through one recording's tabs in a loaded page and measures each view."""

    def __init__(self, dt: DevTools, out: Path, min_lines: float, timeout: float):
        self.dt, self.out, self.min_lines, self.timeout = dt, out, min_lines, timeout
        self.results: list[Result] = []
        self.problems: list[str] = []
        self.shots = 0
        self.park = (2, 2)

    def tabs(self, node: blueprint.Node, rect: Rect, trail: list[str]) -> None:
        """Clicks each tab of a tabs container shown in ``rect`` and checks what it shows."""
        bar = Rect(rect.x0, rect.y0, rect.x1, rect.y0 + TAB_BAR)
        titles = tab_titles(self.dt.screenshot(), bar)
        names = [k.name or k.kind for k in node.children]
        if len(titles) < len(names):
            where = " › ".join(trail) or "the root"
            self.problems.append(
                f"tab bar of {where}: {len(titles)} titles found for {len(names)} tabs "
                f"({', '.join(names)}); do they overflow the window (--width)?"
            )
            return
        for kid, name, (a, b) in zip(node.children, names, titles, strict=False):
            self.dt.click((a + b) // 2, (bar.y0 + bar.y1) // 2, self.park)
            inner = rect.inset(top=TAB_BAR)
            if kid.kind == "tabs":
                self.dt.settled(self.timeout)
                self.tabs(kid, inner, [*trail, name])
            else:
                self.measure(kid, inner, [*trail, name])

    def measure(self, node: blueprint.Node, rect: Rect, trail: list[str]) -> None:
        """Screenshots the settled page and measures every time-series view under ``node``."""
        img = self.dt.settled(self.timeout)
        self.shots += 1
        name = " › ".join(trail) or node.name or "layout"
        path = self.out / f"{self.shots:02d}_{_slug(name)}.png"
        Image.fromarray(img.astype(np.uint8)).save(path)
        series = [(v, r) for v, r in layout(node, rect) if v.kind == "TimeSeries"]
        for view, r in series:
            share = line_share(img, r)
            self.results.append(Result(name, view.name, share, share < self.min_lines))
        print(f"  {path.name}: {len(series)} time-series views", flush=True)


def check(rrd: Path, out_dir: Path, args) -> tuple[list[Result], list[str]]:
    """Loads ``rrd`` in the web viewer and checks every tab of its blueprint."""
    rbl = rrd.with_suffix(".rbl")
    if not rbl.is_file():
        return [], [f"{rrd.name}: no blueprint {rbl.name} beside it"]
    root, _timeline = blueprint.read(rbl)
    out = out_dir / rrd.stem
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    with viewer.WebViewer(rrd, port=0) as v, Browser(args.width, args.height) as dt:
        print(f"{rrd.name}: {v.url}", flush=True)
        dt.call("Page.navigate", url=v.url + "&persist=0")
        img = dt.settled(args.timeout, every=5)
        c = Checker(dt, out, args.min_lines, args.tab_timeout)
        c.park = (2, img.shape[0] - 2)
        try:
            rect = viewport(img)
        except RuntimeError as err:
            Image.fromarray(img.astype(np.uint8)).save(out / "page.png")
            return [], [f"{rrd.name}: {err} (see {out / 'page.png'})"]
        if root.kind == "tabs":
            c.tabs(root, rect, [])
        else:
            c.measure(root, rect, [])
    json.dump([r.__dict__ for r in c.results], (out / "views.json").open("w"), indent=1)
    return c.results, c.problems


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("rrd", nargs="*", help="recordings (default: every one in the results tree)")
    p.add_argument("--out-dir", default="build/check-viewer", help="screenshots go here")
    p.add_argument("--width", type=int, default=1600)
    p.add_argument("--height", type=int, default=1000)
    p.add_argument(
        "--min-lines", type=float, default=0.3, help="blank below this share of plot columns"
    )
    p.add_argument("--timeout", type=float, default=900.0, help="seconds to load a recording")
    p.add_argument("--tab-timeout", type=float, default=240.0, help="seconds to draw a tab")
    args = p.parse_args(argv)
    rrds = [Path(r) for r in args.rrd] or sorted(paths.recordings(create=False).glob("*.rrd"))
    if not rrds:
        raise SystemExit("no recording: run 'make replicate' first or pass RRD=path.rrd")
    problems, results = [], []
    for rrd in rrds:
        if not rrd.is_file():
            problems.append(f"no recording at {rrd}")
            continue
        got, trouble = check(rrd, Path(args.out_dir), args)
        results += [(rrd.name, r) for r in got]
        problems += trouble
    for name, r in results:
        verdict = "BLANK" if r.blank else "lines"
        print(f"{verdict:5}  {r.lines:4.2f}  {name} › {r.tab} › {r.view}")
    problems += [f"{n} › {r.tab} › {r.view}: no lines drawn" for n, r in results if r.blank]
    for m in problems:
        print(f"FAIL: {m}")
    counted = f"{len(results)} time-series views in {len(rrds)} recordings"
    print(f"{'FAILED' if problems else 'passed'}: {counted}; screenshots in {args.out_dir}/")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
