"""The one loader: every file armctl reads goes through it, so each kind of bad file gets the same
one-line answer wherever it is read (config, problem, calibration, log)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from armctl.cli import main
from armctl.config import load_config
from armctl.errors import ConfigError
from armctl.hal.calibration import load_calibration
from armctl.loader import (
    MAX_DOCUMENT_BYTES,
    load_document,
    load_log,
    load_yaml,
    parse_json,
    parse_yaml,
)
from armctl.problem import load_problems

ROOT = Path(__file__).resolve().parents[1]
READERS = {
    "config": load_config,
    "problem": load_problems,
    "calibration": load_calibration,
    "log": load_log,
}


def one_line_error(reader, path: Path) -> str:
    with pytest.raises(ConfigError) as info:
        reader(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(str(path)), message
    return message


@pytest.mark.parametrize("kind", READERS)
def test_binary_and_non_utf8_files_are_one_line_everywhere(tmp_path, kind):
    latin = tmp_path / "latin1.yaml"
    latin.write_bytes("name: caf\xe9\n".encode("latin-1"))
    assert "not UTF-8 text (byte 0xe9 at offset 9)" in one_line_error(READERS[kind], latin)
    binary = tmp_path / "blob.yaml"
    binary.write_bytes(b"\x7fELF\x02\x01\x01\x00\x00")
    assert "binary data (a NUL byte at offset 7)" in one_line_error(READERS[kind], binary)


@pytest.mark.parametrize("kind", READERS)
def test_a_directory_or_a_missing_file_is_one_line(tmp_path, kind):
    assert "is a directory" in one_line_error(READERS[kind], tmp_path)
    if kind != "calibration":  # its own message says how to create one
        assert "no such file" in one_line_error(READERS[kind], tmp_path / "nope.yaml")


def test_an_endless_device_is_refused_at_the_size_limit_not_read_to_the_end():
    start = time.perf_counter()
    with pytest.raises(ConfigError, match=r"/dev/zero: larger than 4 MiB"):
        load_problems("/dev/zero")
    assert time.perf_counter() - start < 5.0


def test_a_file_over_the_limit_is_refused(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_bytes(b"# " + b"x" * MAX_DOCUMENT_BYTES + b"\n")
    assert "larger than 4 MiB" in one_line_error(load_config, big)


@pytest.mark.parametrize(("text", "value"), [
    ("1e-4", 1e-4), ("1e308", 1e308), ("-2.5E+3", -2500.0), ("1.", 1.0), (".5", 0.5),
    ("0x1F", 31), ("0o17", 15), ("010", 10), (".inf", float("inf")),
])
def test_yaml_12_numbers_are_numbers(text, value):
    assert parse_yaml(f"v: {text}\n", "t.yaml") == {"v": value}


@pytest.mark.parametrize("text", ["yes", "no", "on", "off", "1:20", "2024-01-01", "0b101"])
def test_yaml_11_oddities_stay_strings_as_in_yaml_12(text):
    assert parse_yaml(f"v: {text}\n", "t.yaml") == {"v": text}


def test_a_duplicate_key_is_named_with_both_lines(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("arm: {links: [0.1]}\ntargets: [{position: [0.1, 0]}]\n"
                    "targets: [{position: [0, 0.1]}]\n", encoding="utf-8")
    message = one_line_error(load_problems, path)
    assert "line 3: key 'targets' appears twice (first on line 2)" in message


def test_a_merge_key_is_not_a_duplicate():
    text = "base: &b {length: 0.1, radius: 0.01}\nlink: {<<: *b, length: 0.2}\n"
    assert parse_yaml(text, "t.yaml")["link"] == {"length": 0.2, "radius": 0.01}


def test_json_duplicates_and_syntax_errors_name_the_line():
    with pytest.raises(ConfigError, match=r"line 3: key 'a' appears twice"):
        parse_json('{\n"a": 1,\n"a": 2}', "s.json")
    with pytest.raises(ConfigError, match=r"s.json: not valid JSON \(line 2: "):
        parse_json('{"a": 1,\n}', "s.json")


def test_an_alias_bomb_is_refused_before_it_is_expanded():
    layers = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    layers += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]
    start = time.perf_counter()
    with pytest.raises(ConfigError, match="aliases expand it past"):
        parse_yaml("\n".join(layers) + "\n", "bomb.yaml")
    assert time.perf_counter() - start < 2.0


def test_deep_nesting_is_one_line_not_a_recursion_error():
    with pytest.raises(ConfigError, match="nested too deeply|not valid YAML"):
        parse_yaml("[" * 100_000, "deep.yaml")
    with pytest.raises(ConfigError, match="nested too deeply"):
        parse_json("[" * 100_000, "deep.json")


def test_a_bom_is_dropped_and_json_files_are_read_as_json(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_bytes(b"\xef\xbb\xbfa: 1\n")
    assert load_yaml(path) == {"a": 1}
    js = tmp_path / "p.json"
    js.write_text('{"a": NaN}', encoding="utf-8")
    assert load_document(js)["a"] != load_document(js)["a"]  # NaN: rejected later by the keys


def test_a_csv_log_reads_back_as_the_records_the_jsonl_log_holds(tmp_path):
    from armctl.control.log import CycleLog

    records = [
        {"t": 0.0, "event": "plan", "status": "reached", "waypoints": 3},
        {"t": 0.01, "cycle": 0, "target": [[0.1, 0.2, None]], "holding": False,
         "present": [0.0, 0.5], "command": [0.1, 0.6], "error": 0.002, "clearance": None},
        {"t": 0.02, "cycle": 1, "target": [[0.1, 0.2, None]], "holding": True,
         "present": [0.1, 0.6], "command": [0.1, 0.6], "error": 0.001, "clearance": 0.03,
         "refused": "too close"},
        {"t": 0.03, "event": "stop", "reason": "interrupted"},
    ]
    for name in ("run.csv", "run.jsonl"):
        with CycleLog(tmp_path / name) as log:
            for r in records:
                log.write(r)
    back = load_log(tmp_path / "run.csv")
    assert back == load_log(tmp_path / "run.jsonl") == records


def test_torn_empty_and_foreign_logs(tmp_path):
    torn = tmp_path / "torn.jsonl"
    torn.write_text('{"t": 0.0, "cycle": 0}\n{"t": 0.01, "cy', encoding="utf-8")
    assert load_log(torn) == [{"t": 0.0, "cycle": 0}]
    empty = tmp_path / "empty.jsonl"
    empty.write_text("", encoding="utf-8")
    assert "the log is empty" in one_line_error(load_log, empty)
    broken = tmp_path / "broken.jsonl"
    broken.write_text('{"t": 0}\nnot json\n{"t": 1}\n', encoding="utf-8")
    assert "line 2 is not a JSON record" in one_line_error(load_log, broken)
    sheet = tmp_path / "sheet.csv"
    sheet.write_text("a,b\n1,2\n", encoding="utf-8")
    assert "no 't' column" in one_line_error(load_log, sheet)


@pytest.mark.parametrize(("name", "text", "message"), [
    ("empty.jsonl", "", "the log is empty"),
    ("torn.jsonl", '{"t": 0.0, "cyc', "no control cycles to plot"),
    ("run.csv", "t,cycle,present_0,command_0,error,note\n", "no control cycles to plot"),
])
def test_render_answers_a_bad_log_with_a_log_message(capsys, tmp_path, name, text, message):
    pytest.importorskip("matplotlib")
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    assert main(["render", str(path), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert message in err and "YAML" not in err and "problem" not in err, err


def test_numbers_yaml_users_write_are_accepted_in_problem_files(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("arm: {links: [0.1, 0.1]}\ntargets: [{position: [0.1, 0.1]}]\n"
                    "solver: {tolerance: 1e-4, rest_step: 1E-7, damping: 5e-2}\n",
                    encoding="utf-8")
    (problem,) = load_problems(path)
    assert problem.solver.tolerance == 1e-4 and problem.solver.rest_step == 1e-7
    assert problem.solver.damping == 0.05


def test_a_scene_saved_as_json_keeps_working(tmp_path):
    scene = {"joints": [{"id": "0", "pos_x": 0, "pos_y": 0, "locked": False},
                        {"id": "1", "pos_x": 100, "pos_y": 0, "locked": False}],
             "links": [{"id": "l", "first_joint_id": "0", "second_joint_id": "1"}],
             "obstacles": []}
    path = tmp_path / "s.json"
    path.write_text(json.dumps(scene), encoding="utf-8")
    (problem,) = load_problems(path, drag="1", to=(50.0, 50.0))
    assert problem.arm.n == 1
