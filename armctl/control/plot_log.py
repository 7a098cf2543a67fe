"""Plot a cycle log (`armctl render run.jsonl --out run.png`): what the loop did, over time.

Three panels sharing the time axis: joint angles (commanded dashed, present solid, degrees),
the tip's distance to the target, and the clearance to the nearest obstacle. Events (a planner
path, a stop) are marked as vertical lines.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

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


def plot_log(path: str | os.PathLike[str], out: str | os.PathLike[str]) -> str:
    """Draw the log at `path` into the image `out`; returns a one-line summary."""
    from armctl.render import require_matplotlib, save_figure

    plt = require_matplotlib()
    records = list(read_log(path))
    cycles = [r for r in records if "cycle" in r]
    events = [r for r in records if "event" in r]
    if not cycles:
        raise InputError(f"log {path}: no control cycles to plot")
    t = [r["t"] for r in cycles]
    n = len(cycles[0]["present"])
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for j in range(n):
        present = [math.degrees(r["present"][j]) for r in cycles]
        command = [math.degrees(r["command"][j]) for r in cycles]
        line, = axes[0].plot(t, present, lw=1.2, label=f"joint {j + 1}")
        axes[0].plot(t, command, "--", lw=0.8, color=line.get_color())
    axes[0].set_ylabel("angle (°)")
    axes[0].legend(loc="best", fontsize=7)
    axes[1].plot(t, [_mm(r.get("error")) for r in cycles], color="tab:green")
    axes[1].set_ylabel("tip error (mm)")
    axes[1].set_yscale("symlog", linthresh=1.0)
    axes[2].plot(t, [_mm(r.get("present_clearance", r.get("clearance"))) for r in cycles],
                 color="tab:red")
    axes[2].set_ylabel("clearance (mm)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, lw=0.3, alpha=0.5)
        for e in events:
            ax.axvline(e["t"], color="grey", lw=0.6, ls=":")
    axes[0].set_title(f"{Path(path).name}: {len(cycles)} cycles")
    save_figure(fig, out, dpi=110, bbox_inches="tight")
    span = t[-1] - t[0]
    return f"wrote {out} ({len(cycles)} cycles over {span:.2f} s, {len(events)} events)"
