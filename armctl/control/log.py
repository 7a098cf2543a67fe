"""The cycle log: one JSON object per control cycle, appended and flushed so a crash loses nothing.

Each line is self-contained (time, target, commanded and present angles and ticks, clearance,
errors), so a log cut short by a power cut or kill -9 is still a valid JSON-lines file up to its
last complete line; `read_log` skips a torn final line instead of failing on it. A path ending in
``.csv`` gets the same records as CSV rows for a spreadsheet (lists spread over numbered columns,
the columns fixed by the first cycle; events and refusals in a trailing ``note`` column).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from armctl.errors import InputError


def _clean(value: Any) -> Any:
    """JSON has no NaN/inf: write them as null so every line parses everywhere."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "tolist"):
        return _clean(value.tolist())
    return value


class CycleLog:
    """An append-only JSON-lines file; `write` flushes (and with `fsync=True` syncs) each record."""

    def __init__(self, path: str | os.PathLike[str], *, fsync: bool = False) -> None:
        self.path = Path(path)
        self._fsync = fsync
        self._columns: list[str] | None = None
        self._pending: list[dict[str, Any]] = []
        if not self.path.parent.exists():  # a typo must not create directories
            raise InputError(f"log {self.path}: the directory {self.path.parent} does not exist; "
                             "create it first or log elsewhere")
        try:
            self._file: IO[str] | None = open(self.path, "a", encoding="utf-8")
        except OSError as exc:
            raise InputError(
                f"log {self.path}: cannot open for appending ({exc.strerror})"
            ) from None

    def write(self, record: dict[str, Any]) -> None:
        if self._file is None:
            return
        record = _clean(record)
        if self.path.suffix.lower() == ".csv":
            self._file.write(self._csv_row(record))
        else:
            self._file.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    def _csv_row(self, record: dict[str, Any]) -> str:
        flat = _flatten(record)
        header = ""
        if self._columns is None:
            if "cycle" not in record:
                self._pending.append(record)  # events before the first cycle: wait for columns
                return ""
            self._columns = [k for k in flat if k not in NOTE_KEYS] + ["note"]
            if self.path.stat().st_size == 0:
                header = _csv_line(self._columns)
            pending, self._pending = self._pending, []
            header += "".join(self._csv_row(r) for r in pending)
        note = {k: v for k, v in record.items() if k in NOTE_KEYS or k == "event"}
        if "event" in record:
            note = {k: v for k, v in record.items() if k != "t"}
        flat["note"] = json.dumps(note, separators=(",", ":")) if note else ""
        return header + _csv_line([flat.get(c, "") for c in self._columns])

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> CycleLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


NOTE_KEYS = ("refused", "event", "reason")


def _flatten(record: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in record.items():
        name = f"{prefix}{key}"
        if isinstance(value, list):
            for i, item in enumerate(value):
                out.update(_flatten({str(i): item}, f"{name}_"))
        else:
            out[name] = "" if value is None else value
    return out


def _csv_line(values: list[Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(values)
    return buf.getvalue()


def read_log(path: str | os.PathLike[str]) -> Iterator[dict[str, Any]]:
    """The records of a log (JSON lines, or CSV for a .csv path), oldest first; a torn last
    line (a crash mid-write) is skipped. Read by `armctl.loader.load_log`."""
    from armctl.loader import load_log

    yield from load_log(path)


def columns(records: Sequence[dict[str, Any]], key: str) -> list[Any]:
    """One field of every record (None where it is missing), for plotting."""
    return [r.get(key) for r in records]


def cycle_record(cycle: Any, targets: Sequence[Any], holding: bool, refused: str = "",
                 present_ticks: Any = None, command_ticks: Any = None) -> dict[str, Any]:
    """One cycle (`armctl.control.loop.Cycle`) as its log record. The ticks are the ones the
    HAL really read and sent: converting the angles back would do the write's conversion twice
    a cycle and clamp a reading just past a limit into the range, hiding it."""
    record: dict[str, Any] = {
        "t": round(cycle.t, 6), "cycle": cycle.index,
        "target": [[*(t.position or (None, None)), t.orientation] for t in targets],
        "holding": holding,
        "present": cycle.present, "command": cycle.command,
        "tip": cycle.tip, "error": cycle.error, "orientation_error": cycle.orientation_error,
        "clearance": cycle.clearance,
        "present_clearance": cycle.present_clearance,
        "work_ms": round(cycle.work_s * 1000, 4),
    }
    if refused:
        record["refused"] = refused
    if present_ticks is not None:
        record["present_ticks"] = present_ticks
        record["command_ticks"] = command_ticks
    return record
