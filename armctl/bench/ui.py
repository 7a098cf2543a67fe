"""`armctl bench ui`: the browser UI's goals, measured in a real headless chromium.

- latency: a synthetic mouse move in the page (its `mousemove` handler stamps the drag with
  `Date.now()`) to the goal write of the control cycle that first used it (the cycle's start
  plus its work, in which the sync write happens); goal: at most one control period + 20 ms on
  the simulated arm. The wait for the next cycle is up to a period by design, so the median is
  about half a period plus the websocket's hop.
- frames: the page's `requestAnimationFrame` draws per second while a 12-link arm moves, every
  frame drawing the whole scene from the newest snapshot; goal >= 30 frames/s.
"""

from __future__ import annotations

import argparse
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

GOAL_FPS = 30.0
LATENCY_SLACK_MS = 20.0
CHROME_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-component-update", "--disable-sync", "--no-first-run"]


def twelve_link_config() -> Any:
    """A 12-link serial arm on simulated XL430s (0.04 m links, two posts): the frame-rate
    benchmark's scene."""
    from armctl.config import config_from_dict

    data = {
        "name": "twelve_links",
        "arm": {"links": [{"name": f"l{i + 1}", "length": 0.04, "limits": [-2.0, 2.0],
                           "radius": 0.006} for i in range(12)]},
        "obstacles": [{"center": [0.30, 0.10], "radius": 0.03},
                      {"center": [-0.15, 0.25], "radius": 0.04}],
        "servos": [{"id": i + 1, "model": "XL430-W250"} for i in range(12)],
        "bus": {"port": "sim", "baudrate": 4000000, "latency_timer_ms": 1},
        "control": {"rate_hz": 100, "on_exit": "hold",
                    "home": [0.3] + [0.15] * 11},
    }
    return config_from_dict(data, Path("<bench ui>") / "twelve_links.yaml")


def find_chromium() -> str | None:
    """The system's chromium (ARMCTL_CHROMIUM overrides), or None."""
    return (os.environ.get("ARMCTL_CHROMIUM") or shutil.which("chromium")
            or shutil.which("chromium-browser"))


def open_page(browser: Any, url: str, width: int = 1200, height: int = 720) -> Any:
    """A tab on `armctl ui`'s page, once it has its first snapshot."""
    page = browser.new_page(viewport={"width": width, "height": height})
    page.goto(url)
    page.wait_for_function("window.armctl && window.armctl.state && window.armctl.state.live "
                           "&& window.armctl.frames > 0")
    return page


def page_point(page: Any, x: float, y: float) -> tuple[float, float]:
    """The page (viewport) pixel of the world point (x, y) m, through the page's transform."""
    return page.evaluate(
        """([x, y]) => { const [cx, cy] = window.armctl.toScreen(x, y);
        const c = document.getElementById('view'); const r = c.getBoundingClientRect();
        return [r.left + cx * r.width / c.width, r.top + cy * r.height / c.height]; }""",
        [x, y])


def _circle_drag(page: Any, centre: tuple[float, float], radius: float, moves: int,
                 pause_s: float, start: tuple[float, float]) -> None:
    """Press on `start` (the tip) and move the mouse around a circle, `moves` events."""
    page.mouse.move(*page_point(page, *start))
    page.mouse.down()
    for k in range(moves):
        a = 2 * np.pi * k / max(moves, 1)
        page.mouse.move(*page_point(page, centre[0] + radius * np.cos(a),
                                  centre[1] + radius * np.sin(a)))
        time.sleep(pause_s)
    page.mouse.up()


def latency(browser: Any, moves: int) -> dict[str, Any]:
    from armctl.config import default_config
    from armctl.ui.server import start_background

    run = start_background(default_config())
    try:
        page = open_page(browser, run.url)
        tip = tuple(run.live.command_tip())
        _circle_drag(page, (0.13, -0.05), 0.04, moves, 0.03, tip)
        time.sleep(0.2)
        parts = np.asarray(run.hub.latencies_ms).reshape(-1, 2)
        lat = parts.sum(axis=1)
        period_ms = run.live.period * 1000
        page.close()
    finally:
        run.stop("benchmark over")
    return {"moves": int(lat.size), "period_ms": period_ms,
            "median_ms": float(np.median(lat)), "p95_ms": float(np.percentile(lat, 95)),
            "max_ms": float(lat.max()), "goal_ms": period_ms + LATENCY_SLACK_MS,
            "hop_median_ms": float(np.median(parts[:, 0])),
            "hop_p95_ms": float(np.percentile(parts[:, 0], 95)),
            "wait_median_ms": float(np.median(parts[:, 1])),
            "wait_p95_ms": float(np.percentile(parts[:, 1], 95))}


def frames(browser: Any, seconds: float) -> dict[str, Any]:
    from armctl.ui.server import start_background

    config = twelve_link_config()
    run = start_background(config)
    try:
        page = open_page(browser, run.url)
        tip = tuple(run.live.command_tip())
        page.mouse.move(*page_point(page, *tip))
        page.mouse.down()
        page.mouse.move(*page_point(page, 0.15, 0.30), steps=10)
        page.mouse.up()
        fps = page.evaluate(
            """(ms) => new Promise((done) => { const f0 = window.armctl.frames;
            const t0 = performance.now(); setTimeout(() => done((window.armctl.frames - f0)
            * 1000 / (performance.now() - t0)), ms); })""", seconds * 1000)
        page.close()
    finally:
        run.stop("benchmark over")
    return {"links": config.arm.n, "fps": float(fps), "goal_fps": GOAL_FPS}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ui", help="browser UI: mouse-to-goal latency and page frame rate (needs chromium)",
        description="Drive armctl ui's page in headless chromium: the time from a mouse move to "
        "the goal write that used it (goal: one control period + 20 ms), and the page's frame "
        "rate with a 12-link arm (goal: 30 frames/s).",
        epilog="examples:\n  armctl bench ui\n  armctl bench ui --moves 500 --seconds 5",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--moves", type=int, default=200, help="mouse moves for the latency")
    p.add_argument("--seconds", type=float, default=3.0, help="seconds of frames counted")
    p.set_defaults(func=cmd_bench_ui)


def cmd_bench_ui(args: argparse.Namespace) -> int:
    from armctl.errors import InputError

    chromium = find_chromium()
    if chromium is None:
        raise InputError("armctl bench ui needs chromium (Debian: apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise InputError("armctl bench ui needs playwright: pip install 'armctl[test]' "
                         "(it drives the system chromium; no `playwright install`)") from None
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROME_ARGS, headless=True)
        try:
            lat = latency(browser, args.moves)
            fr = frames(browser, args.seconds)
        finally:
            browser.close()
    ok_lat = lat["p95_ms"] <= lat["goal_ms"]
    ok_fps = fr["fps"] >= GOAL_FPS
    print(f"mouse move -> goal write ({lat['moves']} moves, {lat['period_ms']:.0f} ms cycle): "
          f"median {lat['median_ms']:.1f} ms, p95 {lat['p95_ms']:.1f} ms, max "
          f"{lat['max_ms']:.1f} ms; goal <= {lat['goal_ms']:.0f} ms "
          f"{'ok' if ok_lat else 'MISSED'}")
    print(f"  page -> server: median {lat['hop_median_ms']:.1f} ms, p95 {lat['hop_p95_ms']:.1f} ms;"
          f" server -> goal write: median {lat['wait_median_ms']:.1f} ms, p95 "
          f"{lat['wait_p95_ms']:.1f} ms (the wait for the next cycle is up to one)")
    print(f"page frame rate, {fr['links']} links moving: {fr['fps']:.1f} frames/s; goal >= "
          f"{GOAL_FPS:.0f} {'ok' if ok_fps else 'MISSED'}")
    return 0 if ok_lat and ok_fps else 1
