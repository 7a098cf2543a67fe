"""The curses front end of teleop: key codes in, the screen model's lines out.

Only the terminal lives here (curses reads keys from the tty, so it works over SSH, on Wayland
and on a bare console; no X keyboard hooks). Keys are read without blocking once a cycle, so a
press reaches the controller before its next cycle; the screen is repainted every few cycles
(25 Hz at 100 Hz). Everything else is `armctl.control.teleop`.
"""

from __future__ import annotations

import contextlib
import curses
import os
import time
from collections.abc import Callable
from pathlib import Path

from armctl.config import ArmConfig
from armctl.control.session import session
from armctl.control.teleop import Teleop, render, run_session

_NAMED = {
    curses.KEY_UP: "up", curses.KEY_DOWN: "down", curses.KEY_LEFT: "left",
    curses.KEY_RIGHT: "right",
}


def key_name(code: int) -> str | None:
    """A curses key code as the name `Teleop.press` takes (None for keys it ignores)."""
    if code in _NAMED:
        return _NAMED[code]
    if 0 <= code < 256:
        ch = chr(code)
        return ch.lower() if ch.isalpha() else ch
    return None


# Arrow keys as raw bytes, for terminals whose arrows curses does not translate (an xterm
# in normal cursor mode sends ESC [ A although its terminfo entry says ESC O A).
_ARROW_FINALS = {ord("A"): "up", ord("B"): "down", ord("C"): "right", ord("D"): "left"}


def _pending_keys(screen: curses.window) -> list[str]:
    keys = []
    while True:
        code = screen.getch()
        if code == -1:
            return keys
        if code == 27:  # ESC: an untranslated arrow sequence, or a lone Esc (ignored)
            second = screen.getch()
            if second in (ord("["), ord("O")):
                final = screen.getch()
                if final in _ARROW_FINALS:
                    keys.append(_ARROW_FINALS[final])
            continue
        name = key_name(code)
        if name is not None:
            keys.append(name)


def _paint(screen: curses.window, t: Teleop) -> None:
    height, width = screen.getmaxyx()
    lines = render(t, max(20, width - 1), max(8, height))
    screen.erase()
    for row, line in enumerate(lines[:height]):
        try:
            screen.addstr(row, 0, line[: width - 1])
        except curses.error:
            pass  # a terminal shrunk mid-paint; the next frame fits again
    screen.refresh()


def _wrapper(main: Callable[[curses.window], int]) -> int:
    """`curses.wrapper`, except that restoring a terminal that hung up (SIGHUP: the SSH session
    dropped) is not an error: its `curses.error` would replace the reason the run ended."""
    screen = curses.initscr()
    try:
        curses.noecho()
        curses.cbreak()
        screen.keypad(True)
        with contextlib.suppress(curses.error):
            curses.start_color()
        return main(screen)
    finally:
        for restore in (lambda: screen.keypad(False), curses.echo, curses.nocbreak,
                        curses.endwin):
            with contextlib.suppress(curses.error):
                restore()


def run_curses(config: ArmConfig, port: str | None = None, *,
               log_path: str | Path | None = None) -> int:
    """Teleop until `q`; the arm ends in ``control.on_exit`` state whatever happens."""
    os.environ.setdefault("ESCDELAY", "25")  # a lone Esc should not stall the loop for 1 s
    with session(config, port, log_path=log_path, realtime=True, switchable=True) as ctl:
        status = getattr(ctl.joints, "status", None)

        painted = [0]
        started = time.monotonic()

        def paint(screen: curses.window, t: Teleop) -> None:
            _paint(screen, t)
            painted[0] += 1

        def main(screen: curses.window) -> int:
            with contextlib.suppress(curses.error):  # some terminals cannot hide the cursor
                curses.curs_set(0)
            screen.nodelay(True)
            screen.keypad(True)
            t = Teleop(ctl, config.home(), status=status, tolerance=config.control.tolerance)
            run_session(t, lambda: _pending_keys(screen), lambda tt: paint(screen, tt))
            return t.keys_handled

        keys = _wrapper(main)
        stats = ctl.stats()
        wall = time.monotonic() - started
    print(f"teleop: {keys} keys, {stats.cycles} cycles at {stats.rate_hz:.1f} Hz, worst cycle "
          f"{stats.worst_cycle_s * 1000:.2f} ms, {stats.overruns} overruns, {stats.bus_bound} "
          f"bus-bound, {stats.stalled} stalled, {painted[0]} redraws "
          f"({painted[0] / wall if wall > 0 else 0.0:.1f} Hz)")
    return 0
