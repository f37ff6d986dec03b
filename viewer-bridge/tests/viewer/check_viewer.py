"""Open a slimdog recording in the stock Rerun web viewer and check what a person would see.

    python check_viewer.py RECORDING.rrd --views views.json --out DIR [--timeout-s 300]

1. The dataframe check (the pinned rerun-sdk's dataframe API, through a local Rerun server):
   every entity query of every view in `views.json` (written by the bridge's
   `blueprint::views`) has rows on the timeline the recording opens on.
2. The viewer check: `rerun --serve-web RECORDING.rrd`, headless Chromium (Debian's, through
   Playwright with `executable_path`: no browser is downloaded) loads it; once two screenshots
   a few seconds apart are the same (the viewer has loaded and drawn everything), the whole
   window is saved as DIR/viewer.png and each view as DIR/view-<n>.png; the browser console is
   searched for the viewer's errors and warnings about the data (a view that cannot show its
   entities says so there).

Prints one JSON object; exits 1 when a check fails, 2 when something it needs is missing.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Console lines at warning or error level that are the machine's or the web page's, not the
# recording's, with why each is one.
BENIGN = (
    # No GPU here: WebGPU has no adapter and the viewer falls back to WebGL on SwiftShader.
    "no available adapters",
    "software rasterizer",
    "swiftshader",
    "wgpu",
    "naga",
    # The closed network: the welcome screen's examples and the analytics cannot be fetched.
    "failed to fetch",
    "failed to load examples",
    "failed to load resource",
    "net::err",
    "analytics",
    # The web page's own start-up (its URL has no notebook or persist options).
    "deprecated parameters for the initialization function",
    'values for "notebook" query',
    'values for "persist" query',
    # eframe's web backend ignores window commands (theme, decorations, attention).
    "not implemented in web backend",
    # The layout names its timeline before the recording's first chunk has arrived.
    'timeline "device_time" not found',
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def dataframe_check(rrd: Path, views: list[dict], timeline: str) -> list[str]:
    import pyarrow.compute as pc
    import rerun as rr

    def rows(dataset, query: str, index: str | None) -> int:
        table = dataset.filter_contents([query]).reader(index=index).to_arrow_table()
        data = [c for c in table.column_names if ":" in c and not c.startswith("rerun_")]
        return max((len(table) - table.column(c).null_count for c in data), default=0)

    problems = []
    with rr.server.Server(host="127.0.0.1", datasets={"run": [str(rrd)]}) as server:
        dataset = server.client().get_dataset("run")
        for view in views:
            filled = 0
            for query in view["contents"]:
                # Static data (the ground, the parts' shapes) shows on every timeline.
                n = rows(dataset, query, timeline) or rows(dataset, query, None)
                filled += n > 0
                # Events (falls) have rows only when they happened.
                if n == 0 and query not in view.get("events", []):
                    problems.append(f"view {view['title']!r}: {query} has no rows on {timeline}")
            if filled == 0:
                problems.append(f"view {view['title']!r} shows nothing on {timeline}")
    return problems


def stop_group(proc: subprocess.Popen) -> None:
    """SIGTERM to the process's whole session, then SIGKILL to what is left after 10 s."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        proc.poll()
        time.sleep(0.2)
    else:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.wait()


def screenshot_stable(page, out: Path, timeout_s: float) -> float:
    """Screenshots every 3 s until two in a row are the same; returns the seconds it took."""
    start = time.monotonic()
    last = None
    while time.monotonic() - start < timeout_s:
        time.sleep(3)
        shot = page.screenshot()
        if last is not None and shot == last:
            out.write_bytes(shot)
            return time.monotonic() - start
        last = shot
    if last is not None:
        out.write_bytes(last)
    return float("inf")


def view_boxes(width: int, height: int) -> list[tuple[int, int, int, int]]:
    """The views' boxes in the window, from the layout's shares (blueprint.rs) inside the area
    the stock viewer leaves them with its panels open: the blueprint panel on the left, the
    selection panel on the right, the time panel below."""
    left, right, top, bottom = 200, width - 300, 30, height - 150
    w, h = right - left, bottom - top
    top_h = int(h * 0.62)
    cols = [0.45, 0.22, 0.33]
    boxes = []
    x = left
    for k, share in enumerate(cols):
        cw = int(w * share)
        if k == 0:
            boxes.append((x, top, cw, top_h))
        elif k == 1:
            boxes.append((x, top, cw, int(top_h * 0.35)))
            boxes.append((x, top + int(top_h * 0.35), cw, top_h - int(top_h * 0.35)))
        else:
            third = top_h // 3
            for r in range(3):
                boxes.append((x, top + r * third, cw, third))
        x += cw
    x = left
    for share in [0.36, 0.36, 0.28]:
        cw = int(w * share)
        boxes.append((x, top + top_h, cw, h - top_h))
        x += cw
    return boxes


def viewer_check(rrd: Path, out: Path, views: list[dict], chromium: str, timeout_s: float):
    from playwright.sync_api import sync_playwright

    web, grpc = free_port(), free_port()
    rerun_bin = Path(sys.executable).with_name("rerun")
    env = dict(os.environ, RERUN_ANALYTICS="0")
    server = subprocess.Popen(
        [str(rerun_bin), "--serve-web", "--web-viewer-port", str(web), "--port", str(grpc),
         "--bind", "127.0.0.1", str(rrd)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env,
        # `rerun` is a Python wrapper that starts the native viewer as its child: a session of
        # their own, so that both are stopped (a stopped wrapper leaves its child serving).
        start_new_session=True,
    )
    console: list[str] = []
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                socket.create_connection(("127.0.0.1", web), timeout=1).close()
                break
            except OSError:
                if server.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("rerun --serve-web did not start: "
                                       + (server.stdout.read().decode() if server.stdout else ""))
                time.sleep(0.2)
        with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
            browser = p.chromium.launch_persistent_context(
                profile,
                executable_path=chromium,
                headless=True,
                viewport={"width": 1920, "height": 1080},
                args=["--no-sandbox", "--disable-background-networking",
                      "--disable-component-update", "--disable-sync", "--no-first-run",
                      "--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
            )
            page = browser.new_page()
            page.on("console", lambda m: console.append(f"{m.type}: {m.text}")
                    if m.type in ("error", "warning") else None)
            page.on("pageerror", lambda e: console.append(f"pageerror: {e}"))
            url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
            page.goto(url)
            took = screenshot_stable(page, out / "viewer.png", timeout_s)
            for k, (x, y, w, h) in enumerate(view_boxes(1920, 1080)):
                page.screenshot(path=str(out / f"view-{k}.png"),
                                clip={"x": x, "y": y, "width": w, "height": h})
            browser.close()
    finally:
        stop_group(server)
    reported = [c for c in console if not any(b in c.lower() for b in BENIGN)]
    return took, reported


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("rrd", type=Path)
    ap.add_argument("--views", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--chromium", default=os.environ.get("SLIMDOG_CHROMIUM", "/usr/bin/chromium"))
    ap.add_argument("--timeout-s", type=float, default=300.0)
    args = ap.parse_args()
    spec = json.loads(args.views.read_text())
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        import playwright  # noqa: F401
        import rerun  # noqa: F401
    except ImportError as e:
        print(json.dumps({"missing": str(e)}))
        return 2
    if not Path(args.chromium).exists():
        print(json.dumps({"missing": f"no Chromium at {args.chromium}"}))
        return 2
    problems = dataframe_check(args.rrd, spec["views"], spec["timeline"])
    took, reported = viewer_check(args.rrd, args.out, spec["views"], args.chromium, args.timeout_s)
    result = {
        "rrd": str(args.rrd),
        "rrd_bytes": args.rrd.stat().st_size,
        "loaded_and_drawn_s": round(took, 1),
        "dataframe_problems": problems,
        "viewer_reports": reported,
        "screenshots": sorted(p.name for p in args.out.glob("*.png")),
    }
    print(json.dumps(result, indent=1))
    still_drawing = took == float("inf")
    if still_drawing:
        result["loaded_and_drawn_s"] = f"still drawing after {args.timeout_s:.0f} s"
        print(json.dumps(result["loaded_and_drawn_s"]))
    return 1 if problems or reported or still_drawing else 0


if __name__ == "__main__":
    sys.exit(main())
