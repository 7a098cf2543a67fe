"""Plot a cycle log (`armctl render run.jsonl --out run.png`): what the loop did, over time.

Five panels sharing the time axis (see `plot_log`): joint angles, commanded speeds and
accelerations against their limits, the tip error and the clearance against the margin. A log is
read by `armctl.loader.load_log` (JSON lines or CSV); docs/reference.md describes its records.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from armctl.control.log import read_log
from armctl.errors import InputError

LOG_SUFFIXES = (".jsonl", ".csv")  # what `CycleLog` writes (--log, control.log)


def is_cycle_log(path: str | os.PathLike[str]) -> bool:
    """True for a file named like a log (.jsonl, .csv) or whose first line is a cycle or loop
    event record: such a file is plotted as a log, and its faults are told as a log's."""
    if Path(path).suffix.lower() in LOG_SUFFIXES:
        return True
    try:
        with open(path, "rb") as f:
            first = f.readline(65536).decode("utf-8", errors="replace")
    except OSError:
        return False
    try:
        record = json.loads(first)
    except (json.JSONDecodeError, RecursionError):
        return False
    return isinstance(record, dict) and "t" in record and ("cycle" in record or "event" in record)


def _mm(value: Any) -> float:
    return value * 1000.0 if isinstance(value, (int, float)) else math.nan


def _positive(values: list[float]) -> list[float]:
    """For a log axis: an error of exactly 0 (or none) is not drawn rather than clipped."""
    return [v if v > 0 else math.nan for v in values]


def _limit(start: dict[str, Any] | None, key: str, joints: int) -> list[float] | None:
    """A per-joint limit from the log's start record (a number or one per joint), or None:
    a limit the log does not carry is not drawn (nothing guessed)."""
    if start is None or key not in start:
        return None
    value = start[key]
    values = value if isinstance(value, list) else [value] * joints
    if len(values) != joints or not all(isinstance(v, (int, float)) for v in values):
        return None
    return [float(v) for v in values]


# The logged command is what the servos were sent: whole ticks (0.088° on X series), so a
# cycle-to-cycle difference is mostly rounding (one tick a cycle² at 100 Hz is 15 rad/s²).
# Differences over this span keep the limits readable: rounding is then ~0.03 rad/s, ~0.6 rad/s².
DERIVATIVE_SPAN_S = 0.05


def _derivative(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """dy/dt over `DERIVATIVE_SPAN_S` (a whole number of samples), at the span's middle."""
    if len(t) < 2:
        return t[:0], y[:0]
    dt = float(np.median(np.diff(t)))
    k = max(1, round(DERIVATIVE_SPAN_S / dt)) if dt > 0 else 1
    k = min(k, len(t) - 1)
    span = t[k:] - t[:-k]
    ok = span > 0
    rate = ((y[k:] - y[:-k])[ok].T / span[ok]).T
    return ((t[k:] + t[:-k]) / 2)[ok], rate


def _draw_limit(ax: Any, values: list[float] | None, name: str, unit: str, colors: list) -> None:
    if values is None:
        ax.text(0.99, 0.95, f"{name}: not in the log", transform=ax.transAxes, ha="right",
                va="top", fontsize=7, color="grey")
        return
    if len(set(values)) == 1:
        for sign in (1, -1):
            ax.axhline(sign * values[0], color="tab:red", ls="--", lw=0.9,
                       label=f"±{name} {values[0]:g} {unit}" if sign > 0 else None)
        return
    for j, v in enumerate(values):
        for sign in (1, -1):
            ax.axhline(sign * v, color=colors[j], ls="--", lw=0.8,
                       label=f"±{name} joint {j + 1}: {v:g} {unit}" if sign > 0 else None)


def _number(value: Any) -> bool:
    """A record's time that can be plotted: a number, not a bool, a string or missing."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def plot_log(path: str | os.PathLike[str], out: str | os.PathLike[str],
             limits: dict[str, float] | None = None) -> str:
    """Draw the log at `path` into the image `out`; returns a one-line summary.

    Five panels over time: joint angles (present solid, commanded dashed), the commanded joint
    speeds and accelerations against the start record's `max_speed` / `max_accel`, the tip's
    position error (mm; with orientation targets also the worst error, mm or mrad: both are
    thousandths), and the clearance against the margin (when the start record carries it).
    Events (start, plan, stop) are labelled vertical lines. ``limits`` (`max_speed`,
    `max_accel`, `margin`; from the run's config, `render --config`) fill in what the log's
    start record does not carry; the legend says where each limit came from.
    """
    from armctl.render import require_matplotlib, save_figure

    plt = require_matplotlib()
    records = list(read_log(path))
    cycles = [r for r in records if "cycle" in r and isinstance(r.get("present"), list)
              and isinstance(r.get("command"), list) and _number(r.get("t"))]
    events = [r for r in records if "event" in r and _number(r.get("t"))]
    if not cycles:
        raise InputError(f"log {path}: no control cycles to plot")
    logged = next((r for r in events if r["event"] == "start"), None)
    start = {**{k: v for k, v in (limits or {}).items()}, **(logged or {})}
    source = {k: "log" if logged and k in logged else "config" for k in start}
    n = len(cycles[0]["present"])
    cycles = [r for r in cycles if len(r["present"]) == n and len(r["command"]) == n]

    def floats(rows: list, key: str) -> np.ndarray:
        return np.array([[v if isinstance(v, (int, float)) else math.nan for v in r[key]]
                         for r in rows], dtype=float)

    t = np.array([float(r["t"]) for r in cycles])
    present, command = floats(cycles, "present"), floats(cycles, "command")
    fig, axes = plt.subplots(5, 1, figsize=(8, 12), sharex=True)
    colors = [f"C{j % 10}" for j in range(n)]
    for j in range(n):
        axes[0].plot(t, np.degrees(present[:, j]), lw=1.2, color=colors[j],
                     label=f"joint {j + 1}")
        axes[0].plot(t, np.degrees(command[:, j]), "--", lw=0.8, color=colors[j])
    axes[0].plot([], [], "k--", lw=0.8, label="commanded (dashed)")
    axes[0].set_ylabel("joint angle (°)")
    tv, v = _derivative(t, command)
    ta, acc = _derivative(tv, v)
    for j in range(n):
        axes[1].plot(tv, v[:, j], lw=1.0, color=colors[j])
        axes[2].plot(ta, acc[:, j], lw=0.8, color=colors[j])
    span = f"over {DERIVATIVE_SPAN_S * 1e3:g} ms"
    axes[1].set_ylabel(f"commanded speed\n(rad/s, {span})")
    axes[2].set_ylabel(f"commanded accel.\n(rad/s², {span})")
    for ax, key, unit in ((axes[1], "max_speed", "rad/s"), (axes[2], "max_accel", "rad/s²")):
        name = key if source.get(key) != "config" else f"{key} (config)"
        _draw_limit(ax, _limit(start, key, n), name, unit, colors)

    position = []
    for r in cycles:
        goal, tip = (r.get("target") or [[None]])[0], r.get("tip")
        ok = (isinstance(goal, list) and len(goal) >= 2 and isinstance(tip, list)
              and all(isinstance(x, (int, float)) for x in (*goal[:2], *tip[:2])))
        position.append(math.hypot(goal[0] - tip[0], goal[1] - tip[1]) * 1e3 if ok else math.nan)
    axes[3].plot(t, _positive(position), color="tab:green", label="tip position error (mm)")
    oriented = any(isinstance(g, list) and len(g) > 2 and g[2] is not None
                   for r in cycles for g in (r.get("target") or []))
    if oriented:
        axes[3].plot(t, _positive([_mm(r.get("error")) for r in cycles]), color="tab:purple",
                     lw=0.8,
                     label="worst target error (mm, or mrad for an orientation)")
    axes[3].set_ylabel("tip error (mm)")
    axes[3].set_yscale("log")  # from metres away down to a few µm: only a log shows both
    clear = [_mm(r.get("present_clearance", r.get("clearance"))) for r in cycles]
    if all(math.isnan(c) for c in clear):
        axes[4].text(0.5, 0.5, "no obstacles: no clearance", transform=axes[4].transAxes,
                     ha="center", va="center", color="grey")
    else:
        axes[4].plot(t, clear, color="tab:red", label="clearance of the pose read")
        margin = start.get("margin")
        if isinstance(margin, (int, float)):
            where = " (config)" if source.get("margin") == "config" else ""
            axes[4].axhline(margin * 1e3, color="black", ls="--", lw=0.9,
                            label=f"margin {margin * 1e3:g} mm{where}")
        else:
            axes[4].text(0.99, 0.95, "margin: not in the log", transform=axes[4].transAxes,
                         ha="right", va="top", fontsize=7, color="grey")
    axes[4].set_ylabel("clearance (mm)")
    axes[4].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, lw=0.3, alpha=0.5)
        for e in events:
            ax.axvline(e["t"], color="grey", lw=0.7, ls=":")
    for e in events:
        what = str(e["event"])
        if "status" in e:
            what += f": {e['status']}"
        axes[0].annotate(what[:40], (e["t"], 1.0), xycoords=("data", "axes fraction"),
                         rotation=90, va="top", ha="right", fontsize=7, color="dimgrey")
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    duration = float(t[-1] - t[0])
    stop = next((e for e in reversed(events) if e["event"] == "stop"), None)
    ended = f"; stopped: {str(stop.get('reason', ''))[:70]}" if stop else ""
    axes[0].set_title(f"{Path(path).name}: {len(cycles)} cycles over {duration:.2f} s{ended}",
                      fontsize=9)
    fig.align_ylabels(axes)
    save_figure(fig, out, dpi=110, bbox_inches="tight")
    return f"wrote {out} ({len(cycles)} cycles over {duration:.2f} s, {len(events)} events)"
