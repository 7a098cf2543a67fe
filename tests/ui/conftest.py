"""A running `armctl ui` (the real server and control loop, on simulated servos) in a thread,
and a headless chromium for the end-to-end tests (skipped, with the reason, where none is)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

import pytest

from armctl.bench.ui import CHROME_ARGS, find_chromium
from armctl.config import ArmConfig, default_config
from armctl.ui.server import Background, start_background

CHROMIUM = find_chromium()


def start_ui(config: ArmConfig | None = None, host: str = "127.0.0.1") -> Background:
    return start_background(config if config is not None else default_config(), host)


@pytest.fixture
def ui_factory() -> Iterator[Callable[..., Background]]:
    started: list[Background] = []

    def make(config: ArmConfig | None = None, host: str = "127.0.0.1") -> Background:
        r = start_ui(config, host)
        started.append(r)
        return r

    yield make
    for r in started:
        if r.thread.is_alive():
            r.stop("test over")
            assert not r.thread.is_alive(), "armctl ui did not stop"


def torque_off_config() -> ArmConfig:
    config = default_config()
    return replace(config, control=replace(config.control, on_exit="torque_off"))


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    if CHROMIUM is None:
        pytest.skip("no chromium on this machine (apt-get install chromium; .ci/run does): "
                    "the browser tests need a real headless browser")
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="playwright (the test extra) is not installed")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROME_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


# CPython 3.11 can corrupt its parser's recursion counter when two threads parse source at
# once (a numba compile in the ui's loop thread while pytest imports hypothesis lazily for its
# summary: "SystemError: AST constructor recursion depth mismatch"); import it up front.
import hypothesis  # noqa: E402, F401
