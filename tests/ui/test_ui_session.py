"""The UI's adapter to the controller: a slow start-up must not leave the simulated arm dead."""

from __future__ import annotations

import time

import numpy as np

import armctl.control.loop as loop
from armctl.config import default_config
from armctl.ui.session import live_session


def test_a_start_up_longer_than_the_watchdog_still_leaves_a_working_arm(monkeypatch) -> None:
    warm = loop.warm_cycle

    def slow_warm_cycle(*args, **kwargs):  # a loaded machine, a cold compile
        time.sleep(0.8)  # longer than the servos' 0.5 s bus watchdog
        return warm(*args, **kwargs)

    monkeypatch.setattr(loop, "warm_cycle", slow_warm_cycle)
    config = default_config()
    with live_session(config) as live:
        live.drag(2, 0.18, -0.06)
        for _ in range(60):
            live.tick()
        chain = live.sim_chain
        assert not any(chain.servo(i).watchdog_tripped for i in config.ids)
        assert np.max(np.abs(live.c.last.present)) > 0.1  # the servos follow the goals


def test_the_page_gets_overruns_and_bus_bound_cycles_apart() -> None:
    with live_session(default_config()) as live:
        for _ in range(5):
            live.tick()
        state = live.snapshot(with_stats=True)
    assert {"overruns", "bus_bound", "stalled", "cycles", "rate_hz"} <= set(state)
    assert state["cycles"] >= 5
    assert all(isinstance(state[k], int) and state[k] >= 0
               for k in ("overruns", "bus_bound", "stalled"))
