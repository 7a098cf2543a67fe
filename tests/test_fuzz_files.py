"""Fuzzing every kind of file armctl reads: mutated arm configs, problem files, calibrations and
logs either load or fail with one `ArmctlError` line (exit code 2) naming the file, within 5 s;
never another exception (a traceback at the command line), never a hang.

A bounded number of examples runs in `make test`; `pytest -m slow` runs many more.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from armctl.cli import main
from armctl.config import load_config
from armctl.errors import ArmctlError
from armctl.hal.calibration import load_calibration
from armctl.loader import load_log
from armctl.problem import load_problems

ROOT = Path(__file__).resolve().parents[1]

# What a user's editor, a bad copy-paste or a disk error puts into a file.
NASTY = ["nan", ".nan", "-.inf", "1e999", "1e-4", "-0", "0x1F", "1:20", "yes", "null", "~", "''",
         "[]", "{}", "[1, 2, 3]", "{a: 1}", "-1", "999999999999999999999", "true", "&a x",
         "*a", "!!python/object:os.system", "\t", "- ", ": ", "[", "]", "{", "}", '"', "'",
         "#", "%YAML 1.1", "---", "...", "|", ">", "@", "`", "\\", "é", "\u202e", "\x00",
         "hold", "base", "upper", "XL430-W250", "sim", "/dev/ttyUSB0"]


def _sample_log(tmp_path_factory) -> str:
    from armctl.control.log import CycleLog

    path = tmp_path_factory.mktemp("log") / "run.jsonl"
    with CycleLog(path) as log:
        log.write({"t": 0.0, "event": "start", "max_speed": [1.5, 1.5], "max_accel": [8, 8]})
        for i in range(4):
            log.write({"t": 0.01 * i, "cycle": i, "target": [[0.1, 0.1, None]],
                       "holding": False, "present": [0.1 * i, 0.2], "command": [0.1 * i, 0.2],
                       "tip": [0.1, 0.05], "error": 0.01, "clearance": 0.02,
                       "present_clearance": 0.02})
        log.write({"t": 0.05, "event": "stop", "reason": "interrupted"})
    return path.read_text(encoding="utf-8")


SEEDS = {
    "config": (ROOT / "config" / "xl430_3link.yaml", ".yaml"),
    "problem": (ROOT / "config" / "problems" / "reach.yaml", ".yaml"),
    "scene": (ROOT / "config" / "problems" / "a2-scene.json", ".json"),
    "calibration": (ROOT / "calib" / "xl430_3link.yaml", ".yaml"),
}


def _load(kind: str, path: Path) -> None:
    if kind == "config":
        load_config(path)
    elif kind == "problem":
        load_problems(path)
    elif kind == "scene":
        load_problems(path, drag="4", to=(560.0, 320.0))
    elif kind == "calibration":
        load_calibration(path)
    else:
        load_log(path)


@st.composite
def mutated(draw, text: str) -> bytes:
    """A few edits of `text`: a token swapped for a nasty one, lines dropped, doubled or cut,
    characters inserted, bytes flipped, the end torn off."""
    lines = text.splitlines(keepends=True)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["token", "drop", "double", "insert", "truncate"]))
        i = draw(st.integers(0, max(len(lines) - 1, 0)))
        if not lines:
            lines = [draw(st.sampled_from(NASTY))]
            continue
        line = lines[i]
        if op == "token":
            words = line.replace(",", " ").replace(":", " ").split()
            if words:
                old = draw(st.sampled_from(words))
                line = line.replace(old, draw(st.sampled_from(NASTY)), 1)
            lines[i] = line
        elif op == "drop":
            del lines[i]
        elif op == "double":
            lines.insert(i, line)
        elif op == "insert":
            at = draw(st.integers(0, len(line)))
            extra = draw(st.one_of(st.sampled_from(NASTY), st.text(max_size=6)))
            lines[i] = line[:at] + extra + line[at:]
        else:
            lines = lines[: i + 1]
            lines[-1] = lines[-1][: draw(st.integers(0, len(lines[-1])))]
    data = "".join(lines).encode("utf-8", errors="surrogatepass")
    if draw(st.booleans()) and data:
        k = draw(st.integers(0, len(data) - 1))
        data = data[:k] + bytes([draw(st.integers(0, 255))]) + data[k + 1:]
    return data


def _check(kind: str, tmp: Path, data: bytes, suffix: str) -> None:
    path = tmp / f"fuzzed{suffix}"
    path.write_bytes(data)
    try:
        _load(kind, path)
    except ArmctlError as exc:
        message = str(exc)
        assert exc.exit_code == 2, (kind, message)  # a bad file is bad input
        assert "\n" not in message and str(path) in message, (kind, message)


def _cases(kinds, examples: int):
    def wrap(test):
        test = settings(max_examples=examples, deadline=5000,
                        suppress_health_check=[HealthCheck.function_scoped_fixture,
                                               HealthCheck.too_slow])(test)
        return pytest.mark.parametrize("kind", kinds)(test)
    return wrap


FILES = list(SEEDS)


@_cases(FILES, 40)
@given(data=st.data())
def test_mutated_files_load_or_fail_in_one_line(kind, data, tmp_path):
    seed, suffix = SEEDS[kind]
    _check(kind, tmp_path, data.draw(mutated(seed.read_text(encoding="utf-8"))), suffix)


@pytest.mark.slow
@_cases(FILES, 600)
@given(data=st.data())
def test_many_mutated_files_load_or_fail_in_one_line(kind, data, tmp_path):
    seed, suffix = SEEDS[kind]
    _check(kind, tmp_path, data.draw(mutated(seed.read_text(encoding="utf-8"))), suffix)


@pytest.fixture(scope="module")
def log_text(tmp_path_factory) -> dict[str, str]:
    """The sample log as JSON lines and as the CSV CycleLog writes for a .csv path."""
    from armctl.control.log import CycleLog

    jsonl = _sample_log(tmp_path_factory)
    path = tmp_path_factory.mktemp("csv") / "seed.csv"
    with CycleLog(path) as log:
        for line in jsonl.splitlines():
            log.write(json.loads(line))
    return {".jsonl": jsonl, ".csv": path.read_text(encoding="utf-8")}


@settings(max_examples=40, deadline=5000,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), suffix=st.sampled_from([".jsonl", ".csv"]))
def test_mutated_logs_load_or_fail_in_one_line(log_text, data, suffix, tmp_path):
    _check("log", tmp_path, data.draw(mutated(log_text[suffix])), suffix)


@pytest.mark.slow
@settings(max_examples=150, deadline=10_000,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_logs_render_or_fail_in_one_line(log_text, data, tmp_path, capsys):
    """Through the CLI, plotting included: exit 0 (a picture) or 2 (one line)."""
    pytest.importorskip("matplotlib")
    path = tmp_path / "run.jsonl"
    path.write_bytes(data.draw(mutated(log_text[".jsonl"])))
    code = main(["render", str(path), "--out", str(tmp_path / "run.png")])
    err = capsys.readouterr().err
    assert code in (0, 2) and "Traceback" not in err, err
    if code == 2:
        assert err.count("\n") == 1, err


@settings(max_examples=25, deadline=5000,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_configs_through_the_cli_exit_2_in_one_line(data, tmp_path, capsys,
                                                            monkeypatch):
    """`armctl calibrate` reads the config first and prompts after: with no answers on stdin a
    valid mutation ends 'input ended' (exit 2 as well), an invalid one in its one line."""
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    path = tmp_path / "arm.yaml"
    path.write_bytes(data.draw(mutated(SEEDS["config"][0].read_text(encoding="utf-8"))))
    code = main(["calibrate", "--config", str(path), "--port", "sim",
                 "--out", str(tmp_path / "c.yaml")])
    out, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, (code, err)
