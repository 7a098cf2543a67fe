"""Every command's bad-input paths: one line on stderr, exit 2 (bad input) or 1 (runtime), never
a traceback, and nothing moved (each case fails before a servo is commanded). Last, an odd but
valid input (a huge orientation) that must mean what it says."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from armctl.cli import main


def run(capsys, argv: list[str]) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> bool:
    return err.count("\n") == 1 and err.endswith("\n") and "Traceback" not in err


# (argv, exit code, text the line must contain); {tmp} is a scratch directory.
ARGPARSE = [
    (["scan", "--baud", "abc"], 2, "invalid int value: 'abc'"),
    (["sim", "serve", "--baud", "fast"], 2, "invalid int value: 'fast'"),
    (["move", "0.1"], 2, "required: y"),
    (["move", "abc", "0.1"], 2, "invalid float value: 'abc'"),
    (["home", "--timeout", "soon"], 2, "invalid float value"),
    ([], 2, "required: COMMAND"),
    (["sim"], 2, "required: SIM_COMMAND"),
    (["teleop", "--nope"], 2, "unrecognized arguments: --nope"),
]


def ids(cases) -> list[str]:
    return [" ".join(argv) or "(no command)" for argv, *_ in cases]


@pytest.mark.parametrize(("argv", "code", "text"), ARGPARSE, ids=ids(ARGPARSE))
def test_bad_flags_are_one_line(capsys, argv, code, text):
    got, _, err = run(capsys, argv)
    assert got == code and text in err and one_line(err), err
    assert "(see armctl" in err  # where to look instead of the usage block


def scratch(tmp_path: Path) -> dict[str, str]:
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("not a directory\n")
    return {"tmp": str(tmp_path)}


PROBLEM = str(Path(__file__).parents[2] / "config" / "problems" / "reach.yaml")

OUT = [
    (["demo", "--out", "{tmp}/demo.txt"], 2, "ending in .png"),
    (["demo", "--out", "{tmp}/adir"], 2, "ending in .png"),
    (["demo", "--out", "{tmp}/afile/demo.png"], 2, "not an existing directory"),
    (["demo", "--out", "{tmp}/missing/demo.png"], 2, "not an existing directory"),
    (["render", PROBLEM, "--out", "{tmp}/scene"], 2, "ending in .png"),
    (["render", PROBLEM, "--out", "{tmp}/afile/scene.png"], 2, "not an existing directory"),
]


@pytest.mark.parametrize(("argv", "code", "text"), OUT, ids=ids(OUT))
def test_an_image_path_that_cannot_be_written_fails_before_the_work(capsys, tmp_path, argv, code,
                                                                    text):
    where = scratch(tmp_path)
    argv = [a.format(**where) for a in argv]
    got, out, err = run(capsys, argv)
    assert got == code and text in err and one_line(err), err
    assert out == ""  # no tour driven, nothing solved


NUMBERS = [
    (["move", "nan", "0.1"], 2, "x must be a finite number"),
    (["move", "0.1", "inf"], 2, "y must be a finite number"),
    (["move", "0.1", "0.1", "--orientation", "nan"], 2, "orientation must be a finite"),
    (["move", "150", "100"], 2, "X Y are metres"),  # millimetres typed for metres
    (["move", "1e308", "1e308"], 2, "X Y are metres"),
    (["move", "0.1", "0.1", "--timeout", "nan"], 2, "--timeout must be a finite number"),
    (["move", "0.1", "0.1", "--timeout", "inf"], 2, "--timeout must be a finite number"),
    (["move", "0.1", "0.1", "--timeout", "0"], 2, "--timeout must be"),
    (["home", "--timeout", "-1"], 2, "--timeout must be"),
]


@pytest.mark.parametrize(("argv", "code", "text"), NUMBERS, ids=ids(NUMBERS))
def test_bad_numbers_are_refused_before_the_arm_moves(capsys, argv, code, text):
    got, out, err = run(capsys, argv)
    assert got == code and text in err and one_line(err), err
    assert out == ""  # no session was started


CALIBRATED = str(Path(__file__).parents[2] / "config" / "xl430_3link.yaml")

PORTS = [
    ("{tmp}/adir", 2, "is a directory, not a serial device"),
    ("{tmp}/afile", 2, "is a file, not a serial device"),
    ("/dev/null", 2, "not a serial port"),
    ("", 2, "--port is empty; give a serial device"),
    ("/dev/nonexistent-armctl", 1, "no such device"),  # maybe an unplugged adapter: runtime
]


@pytest.mark.parametrize("command", [["scan"], ["calibrate"], ["move", "0.1", "0.1"], ["home"]])
@pytest.mark.parametrize(("port", "code", "text"), PORTS, ids=[p for p, *_ in PORTS])
def test_a_port_that_is_no_serial_device_is_one_line(capsys, tmp_path, command, port, code,
                                                     text):
    argv = [*command, "--config", CALIBRATED, "--port", port.format(**scratch(tmp_path))]
    got, out, err = run(capsys, argv)
    assert got == code and text in err and one_line(err), err
    assert "calibrate --config" not in err  # no advice to calibrate the packaged arm


CONFIGS = {
    "missing": (None, "no such file"),
    "empty": ("", "the file is empty"),
    "garbage": ("arm: [\n", "not valid YAML"),
    "not a mapping": ("just words\n", "expected a mapping"),
    "zero rate": ("RATE 0", "control.rate_hz: must be > 0"),
    "negative rate": ("RATE -100", "control.rate_hz: must be > 0"),
    "too slow": ("RATE 1e-6", "control.rate_hz: 1e-06 Hz is outside"),
}
COMMANDS = [["scan"], ["calibrate"], ["move", "0.1", "0.1"], ["home"], ["demo"],
            ["sim", "serve"]]


def config_file(tmp_path: Path, text: str | None) -> str:
    path = tmp_path / "arm.yaml"
    if text is not None and text.startswith("RATE "):
        default = Path(__file__).parents[2] / "armctl" / "data" / "default_arm.yaml"
        text = default.read_text().replace("rate_hz: 100", f"rate_hz: {text[5:]}")
    if text is not None:
        path.write_text(text, encoding="utf-8")
    return str(path)


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
@pytest.mark.parametrize("case", list(CONFIGS))
def test_a_bad_config_file_is_one_line_exit_2(capsys, tmp_path, command, case):
    text, message = CONFIGS[case]
    got, out, err = run(capsys, [*command, "--config", config_file(tmp_path, text)])
    assert got == 2 and message in err and one_line(err), err


BENCH = [
    (["bench", "avoid", "--scale", "nan"], 2, "--scale must be a finite number > 0"),
    (["bench", "avoid", "--scale", "0"], 2, "--scale must be a finite number > 0"),
    (["bench", "control", "--seconds", "nan"], 2, "--seconds finite and > 0"),
    (["bench", "control", "--cycles", "0"], 2, "--cycles must be >= 10"),
    (["bench", "bus", "--servos", "0"], 2, "--servos 0: the benchmark's buses hold 1..30"),
    (["bench", "bus", "--cycles", "-5"], 2, "--cycles must be >= 1"),
]


@pytest.mark.parametrize(("argv", "code", "text"), BENCH, ids=ids(BENCH))
def test_bad_bench_settings_are_one_line(capsys, argv, code, text):
    got, out, err = run(capsys, argv)
    assert got == code and text in err and one_line(err), err


HARDWARE = [
    (["scan", "--reboot", "300"], 2, "--reboot 300: a servo ID is 0..252"),
    (["scan", "--reboot", "-1"], 2, "--reboot -1: a servo ID is 0..252"),
    (["calibrate", "--out", "{tmp}/adir"], 2, "is a directory"),
    (["calibrate", "--out", "{tmp}/afile/arm.yaml"], 2, "is a file, not a directory"),
    (["sim", "serve", "--latency-ms", "nan"], 2, "--latency-ms must be a finite number"),
    (["sim", "serve", "--latency-ms", "-1"], 2, "--latency-ms must be a finite number"),
    (["sim", "serve", "--drop", "2"], 2, "--drop is a fraction"),
    (["sim", "serve", "--corrupt", "nan"], 2, "--corrupt is a fraction"),
    (["sim", "serve", "--baud", "12345"], 2, "no Dynamixel baud-rate register value"),
]


@pytest.mark.parametrize(("argv", "code", "text"), HARDWARE, ids=ids(HARDWARE))
def test_bad_scan_calibrate_and_sim_settings_fail_before_any_work(capsys, tmp_path, argv, code,
                                                                 text):
    where = scratch(tmp_path)
    got, out, err = run(capsys, [a.format(**where) for a in argv])
    assert got == code and text in err and one_line(err), err
    assert out == ""  # no prompt shown, nothing served


LOGS = [
    (["move", "0.1", "0.1", "--log", "{tmp}/adir"], 2, "cannot open for appending"),
    (["home", "--log", "{tmp}/afile/run.jsonl"], 2, "cannot open for appending"),
    (["demo", "--out", "none", "--log", "{tmp}/adir"], 2, "cannot open for appending"),
    (["move", "0.1", "0.1", "--log", "{tmp}/no/such/dir/x.jsonl"], 2, "does not exist"),
]


@pytest.mark.parametrize(("argv", "code", "text"), LOGS, ids=ids(LOGS))
def test_a_log_that_cannot_be_opened_stops_before_torque(capsys, tmp_path, argv, code, text):
    where = scratch(tmp_path)
    got, _, err = run(capsys, [a.format(**where) for a in argv])
    assert got == code and text in err and one_line(err), err
    assert not (tmp_path / "no").exists()  # a mistyped log path creates no directories


def test_a_huge_orientation_is_the_angle_it_wraps_to(capsys):
    """1e20 degrees is -80 degrees (exactly, wrapped in degrees); converted to radians first it
    was no angle at all and the arm chased a meaningless orientation."""
    outs = []
    for deg in ("1e20", "-80"):
        code, out, _ = run(capsys, ["move", "0.1", "0.12", "--orientation", deg,
                                    "--timeout", "1"])
        outs.append((code, out.splitlines()[0].rsplit(",", 1)[0]))  # without the time
    assert outs[0] == outs[1]


ISSUE_11 = [
    (["move", "-inf", "0"], 2, "x must be a finite number, got -inf"),
    (["move", "0.1", "-nan"], 2, "y must be a finite number, got nan"),
    (["move", "0.1", "0.1", "--port", ""], 2, "--port is empty"),
    (["home", "--port", " "], 2, "--port is empty"),
    (["move", "0.1", "0.1", "--port", "/dev/ttyUSB7"], 2,
     "the packaged arm is a simulated example"),
    (["sim", "serve", "--servos", "1:NOPE"], 2, "known: "),
    (["bench", "bus", "--servos", "0"], 2, "--servos 0: "),
    (["bench", "bus", "--cycles", "0"], 2, "--cycles must be >= 1"),
]


@pytest.mark.parametrize(("argv", "code", "text"), ISSUE_11, ids=ids(ISSUE_11))
def test_messages_say_what_was_wrong(capsys, argv, code, text):
    got, _, err = run(capsys, argv)
    assert got == code and text in err and one_line(err), err
    assert "known_models()" not in err and "required: y" not in err


@pytest.mark.parametrize(("links", "text"), [
    ("[{name: a, length: 0.1, parent: a}]", "link 'a' cannot be its own parent"),
    ("[{name: a, length: 0.1, parent: b}, {name: b, length: 0.1, parent: a}]",
     "the parents form a loop (a -> b -> a)"),
    ("[{name: a, length: 0.1}, {name: b, length: 0.1, parent: c},"
     " {name: c, length: 0.1, parent: a}]",
     "parent 'c' is listed after 'b'; list parents first"),
])
def test_a_bad_parent_says_which_kind(capsys, tmp_path, links, text):
    path = tmp_path / "p.yaml"
    path.write_text(f"arm: {{links: {links}}}\ntargets: [{{position: [0.1, 0.1]}}]\n")
    got, _, err = run(capsys, ["solve", str(path)])
    assert got == 2 and text in err and one_line(err), err


def test_a_huge_arm_is_refused_before_anything_is_allocated(capsys, tmp_path):
    path = tmp_path / "big.yaml"
    path.write_text("arm: {links: [" + ", ".join(["0.01"] * 10_000) + "]}\n"
                    "obstacles: [{center: [0.5, 0.5], radius: 0.1}]\n"
                    "targets: [{position: [1, 1]}]\n")
    got, _, err = run(capsys, ["solve", str(path)])
    assert got == 2 and "10000 links; armctl handles at most 2000" in err and one_line(err), err


def test_calibrate_with_no_movement_is_a_runtime_outcome(capsys, monkeypatch, tmp_path):
    import io

    monkeypatch.setattr("sys.stdin", io.StringIO("\n\ny\ny\ny\n"))
    got, _, err = run(capsys, ["calibrate", "--port", "sim", "--out", str(tmp_path / "c.yaml")])
    assert got == 1 and "moved only 0 ticks" in err, err


def test_a_missing_calibration_on_sim_gets_a_note(capsys, tmp_path):
    text = Path(CALIBRATED).read_text().replace("../calib/xl430_3link.yaml",
                                                str(tmp_path / "nope.yaml"))
    config = tmp_path / "arm.yaml"
    config.write_text(text)
    got, out, err = run(capsys, ["move", "0.05", "0.15", "--config", str(config), "--port", "sim"])
    assert got == 0, err
    assert "nope.yaml not found; on the simulated bus the nominal calibration is used" in err


def test_version_and_help_explain_every_command(capsys):
    import armctl
    from armctl.cli import build_parser

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"armctl {armctl.__version__}"

    def commands(parser, path=()):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    yield (*path, name), child
                    yield from commands(child, (*path, name))

    found = dict(commands(build_parser()))
    assert {("move",), ("teleop",), ("sim", "serve"), ("bench", "ik")} <= set(found)
    for path, parser in found.items():
        text = parser.format_help()
        assert parser.description, path
        assert "examples:\n  armctl " + " ".join(path) in text, path
        for action in parser._actions:
            if not isinstance(action, argparse._SubParsersAction):
                assert action.help, (path, action.dest)  # every flag says what it does
    teleop = found[("teleop",)].format_help()
    assert all(key in teleop for key in ("arrows", "space holds", "q quits", "t toggles torque"))
    assert "plot" in found[("render",)].format_help()
