"""`armctl bench control`'s breakdown of a paced cycle: the stages add up to the period."""

from __future__ import annotations

import pytest

from armctl.bench.control import STAGES, _stages

US = 1e-6


def _cycle(t0: float, line_busy: float = 0.0) -> tuple[list, list, list]:
    """One cycle's client writes and reads and server trace, starting at ``t0`` (µs)."""
    writes = [((t0) * US, 14), ((t0 + 770 + line_busy) * US, 31)]
    reads = [((t0 + 300 + line_busy) * US, 11), ((t0 + 670 + line_busy) * US, 4)]
    start = t0 + 20 + line_busy
    trace = [("in", (t0 + 20) * US, start * US),
             ("out", (start + 290) * US, (start + 300) * US),
             ("out", (start + 590) * US, (start + 620) * US),
             ("in", (t0 + 790 + line_busy) * US, (t0 + 790 + line_busy) * US)]
    return writes, reads, trace


def test_each_stage_is_matched_and_they_add_up_to_the_period() -> None:
    w1, r1, t1 = _cycle(0.0)
    w2, r2, t2 = _cycle(820.0, line_busy=40.0)
    w3, r3, t3 = _cycle(1680.0)
    writes, reads, trace = w1 + w2 + w3, r1 + r2 + r3, t1 + t2 + t3
    marks = [(0, 0), (2, 2), (4, 4), (6, 6)]  # the last cycle has no next one: not counted
    out = _stages(writes, reads, marks, trace)
    assert out["cycles"] == 2
    assert out["period_us_median"] == pytest.approx((820 + 860) / 2)
    expected = {"server_hears": 20, "wire": 590, "server_late": 30, "client_wakes": 30,
                "host": 100, "after_write": 50}
    for name, value in expected.items():
        assert out[f"{name}_us_median"] == pytest.approx(value), name
    assert out["line_busy_us_mean"] == pytest.approx(20)
    assert sum(out[f"{k}_us_mean"] for k in STAGES) == pytest.approx(out["period_us_mean"])


def test_a_cycle_with_a_retry_is_left_out() -> None:
    w1, r1, t1 = _cycle(0.0)
    w2, r2, t2 = _cycle(820.0)
    writes = w1[:1] + [(300 * US, 14)] + w1[1:] + w2  # a re-sent sync read in the first cycle
    out = _stages(writes, r1 + r2, [(0, 0), (3, 2), (5, 4)], t1 + t2)
    assert out == {"error": "no cycle could be matched with the server's trace"}
