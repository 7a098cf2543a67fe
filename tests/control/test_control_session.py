"""A session paced to the wall clock (teleop and the UI on `--port sim`) survives a slow start."""

from __future__ import annotations

import time

import numpy as np

import armctl.control.loop as loop
from armctl.config import default_config
from armctl.control.session import session
from armctl.kinematics.targets import Target


def test_a_warm_up_longer_than_the_watchdog_does_not_trip_it(monkeypatch) -> None:
    warm = loop.warm_cycle

    def slow_warm_cycle(*args, **kwargs):  # a cold compile on a loaded machine
        time.sleep(0.8)  # longer than the servos' 0.5 s bus watchdog
        return warm(*args, **kwargs)

    monkeypatch.setattr(loop, "warm_cycle", slow_warm_cycle)
    config = default_config()
    with session(config, realtime=True) as ctl:
        ctl.set_targets([Target(config.arm.n - 1, (0.18, -0.06))])
        ctl.run(60)
        chain = ctl.joints.port.chain
        assert not any(chain.servo(i).watchdog_tripped for i in config.ids)
        assert np.max(np.abs(ctl.last.present)) > 0.05  # the servos follow the goals
