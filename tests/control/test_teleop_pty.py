"""The real curses program in a pseudo-terminal: it draws, takes keys, and quits cleanly on q."""

from __future__ import annotations

import fcntl
import os
import pty
import re
import select
import struct
import sys
import termios
import time

import pytest

ROWS, COLS = 32, 110
ANSI = re.compile(rb"\x1b\[[0-9;?]*[A-Za-z]|\x1b[()][A-Z0-9]|\x1b[=>]")


def read_until(fd: int, pattern: bytes, seen: bytearray, timeout: float = 60.0) -> bool:
    """Read the terminal output until `pattern` shows up in its text (escapes stripped)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pattern in ANSI.sub(b"", bytes(seen)):
            return True
        ready, _, _ = select.select([fd], [], [], 0.2)
        if ready:
            try:
                chunk = os.read(fd, 65536)
            except OSError:  # the child closed the terminal
                return pattern in ANSI.sub(b"", bytes(seen))
            if not chunk:
                break
            seen.extend(chunk)
    return pattern in ANSI.sub(b"", bytes(seen))


def spawn_teleop(log, rows: int = ROWS, cols: int = COLS) -> tuple[int, int]:
    pid, fd = pty.fork()
    if pid == 0:  # the child: armctl teleop on the terminal
        os.environ["TERM"] = "xterm"
        os.execv(sys.executable, [sys.executable, "-c",
                                  "import sys; from armctl.cli import main; "
                                  "sys.exit(main(sys.argv[1:]))",
                                  "teleop", "--log", str(log)])
    fcntl.ioctl(fd, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
    return pid, fd


@pytest.mark.skipif(sys.platform == "win32", reason="needs a POSIX pty")
def test_curses_teleop_in_a_pty(tmp_path):
    log = tmp_path / "teleop.jsonl"
    pid, fd = spawn_teleop(log)
    seen = bytearray()
    try:
        assert read_until(fd, b"armctl teleop", seen), bytes(seen)[-2000:]
        assert read_until(fd, b"ready: arrows/WASD", seen)
        os.write(fd, b"+")
        assert read_until(fd, b"step 10 mm", seen)
        os.write(fd, b"\x1b[A")  # arrow up, as an xterm in normal cursor mode sends it
        os.write(fd, b"\x1bOA")  # and in application mode
        os.write(fd, b"m")
        assert read_until(fd, b"IK method", seen)
        for text in (b"tip    (", b"clearance", b"loop", b"Hz", b"ticks", b"id 1"):
            assert read_until(fd, text, seen, timeout=10), text
        os.write(fd, b"q")
        # Drain the terminal before waiting, so the child never blocks on a full pty.
        assert read_until(fd, b"teleop: ", seen, timeout=30)
        read_until(fd, b"redraws (", seen, timeout=5)
        _, status = os.waitpid(pid, 0)
        pid = 0
    finally:
        if pid:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
        os.close(fd)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, bytes(seen)[-2000:]
    summary = re.search(rb"teleop: (\d+) keys, (\d+) cycles .* (\d+) redraws", bytes(seen))
    assert summary and int(summary[1]) == 5 and int(summary[3]) > 0, bytes(seen)[-500:]
    from armctl.control.log import read_log

    targets = [r["target"][0] for r in read_log(log) if "cycle" in r]
    assert targets[-1][1] > targets[0][1] + 0.015  # both arrow-up forms moved the target up


@pytest.mark.skipif(sys.platform == "win32", reason="needs a POSIX pty")
def test_ctrl_c_in_a_small_terminal_ends_holding_with_one_line(tmp_path):
    from armctl.control.log import read_log

    log = tmp_path / "interrupted.jsonl"
    pid, fd = spawn_teleop(log, rows=24, cols=80)
    seen = bytearray()
    try:
        assert read_until(fd, b"ready: arrows/WASD", seen), bytes(seen)[-2000:]
        os.write(fd, b"wwww")
        assert read_until(fd, b"clearance", seen)
        os.write(fd, b"\x03")  # Ctrl-C
        assert read_until(fd, b"interrupted", seen, timeout=30)
        _, status = os.waitpid(pid, 0)
        pid = 0
    finally:
        if pid:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
        os.close(fd)
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 130
    assert b"Traceback" not in bytes(seen)
    last = list(read_log(log))[-1]
    assert last["event"] == "stop" and last["reason"] == "interrupted (SIGINT)"


@pytest.mark.skipif(sys.platform == "win32", reason="needs a POSIX pty")
def test_a_terminal_that_hangs_up_ends_holding_with_a_stop_record(tmp_path):
    """The SSH session of a teleop drops: the kernel sends SIGHUP when the terminal goes away.
    The exit policy still runs (hold), the log says why, and the process is gone within 2 s."""
    from armctl.control.log import read_log

    log = tmp_path / "hup.jsonl"
    pid, fd = spawn_teleop(log)
    seen = bytearray()
    try:
        assert read_until(fd, b"ready: arrows/WASD", seen), bytes(seen)[-2000:]
        os.write(fd, b"wwww")
        assert read_until(fd, b"clearance", seen)
        os.close(fd)  # hang up
        fd = -1
        hung_up = time.monotonic()
        while time.monotonic() - hung_up < 5:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                break
            time.sleep(0.02)
        gone = time.monotonic() - hung_up
        if done:
            pid = 0
    finally:
        if pid:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
        if fd >= 0:
            os.close(fd)
    assert pid == 0 and gone < 2.0
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 1
    last = list(read_log(log))[-1]
    assert last["event"] == "stop" and last["reason"] == "stopped by SIGHUP"
    assert last["done"] == "holding"
