"""Arm configs: the shipped ones load, and each mistake a user makes gets one line naming the
file, the key and the fix."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from armctl.config import ArmConfig, default_config, load_config
from armctl.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]

GOOD = {
    "name": "t3",
    "arm": {"links": [{"name": "a", "length": 0.1, "limits": [-2.0, 2.0]},
                      {"name": "b", "length": 0.1, "limits": [-2.0, 2.0]}]},
    "obstacles": [{"center": [0.1, 0.1], "radius": 0.02}],
    "servos": [{"id": 1, "model": "XL430-W250"}, {"id": 2, "model": "xl430_w250"}],
    "bus": {"port": "sim"},
    "control": {"home": [0.1, 0.2]},
}


def write(tmp_path: Path, data: dict, name: str = "arm.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def error_of(tmp_path: Path, data: dict) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(write(tmp_path, data))
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(tmp_path / "arm.yaml"))
    return message


def changed(**sections) -> dict:
    data = {k: (dict(v) if isinstance(v, dict) else list(v) if isinstance(v, list) else v)
            for k, v in GOOD.items()}
    data.update(sections)
    return data


@pytest.mark.parametrize("name", ["xl430_3link", "xl330_3link"])
def test_shipped_examples_load_with_their_calibration(name: str) -> None:
    config = load_config(ROOT / "config" / f"{name}.yaml")
    assert config.name == name
    assert len(config.servos) == config.arm.n == 3
    assert config.calibration == ROOT / "calib" / f"{name}.yaml"
    assert config.calibration.is_file()
    assert config.obstacles


def test_default_config_is_the_packaged_three_link_xl430_arm() -> None:
    config = default_config()
    assert isinstance(config, ArmConfig)
    assert config.arm.n == 3
    assert {s.model.name for s in config.servos} == {"XL430-W250"}
    assert config.bus.is_sim and config.calibration is None
    assert all(abs(lim) <= 2.6 for link in config.arm.links for lim in (link.lower, link.upper))
    assert len(config.obstacles) >= 2
    assert config.arm.within_limits(__import__("numpy").array(config.home()))


def test_defaults_fill_what_a_config_leaves_out(tmp_path: Path) -> None:
    config = load_config(write(tmp_path, GOOD))
    assert config.bus.baudrate == 1_000_000 and config.bus.protocol == 2.0
    assert config.control.rate_hz == 100 and config.control.method == "dls"
    assert config.control.on_exit == "hold" and config.control.margin == 0.01
    assert config.home() == (0.1, 0.2)
    assert [s.link for s in config.servos] == ["a", "b"]
    settings = config.control.solver_settings()
    assert settings.method == "dls" and settings.avoidance == "constraint"


def test_unknown_key_suggests_the_close_match(tmp_path: Path) -> None:
    message = error_of(tmp_path, changed(control={"rate_hs": 50}))
    assert "control" in message and "'rate_hs'" in message and "'rate_hz'" in message


def test_unknown_top_level_key(tmp_path: Path) -> None:
    message = error_of(tmp_path, changed(servo=GOOD["servos"]))
    assert "'servo'" in message and "'servos'" in message


def test_duplicate_servo_id(tmp_path: Path) -> None:
    message = error_of(tmp_path, changed(servos=[{"id": 3, "model": "XL430-W250"},
                                                 {"id": 3, "model": "XL430-W250"}]))
    assert "servos[1].id" in message and "ID 3" in message


def test_unknown_model_lists_what_the_sdk_knows(tmp_path: Path) -> None:
    message = error_of(tmp_path, changed(servos=[{"id": 1, "model": "XL430-W25"},
                                                 {"id": 2, "model": "XL430-W250"}]))
    assert "servos[0].model" in message and "XL430-W250" in message and "XM430-W350" in message


def test_servo_count_must_match_link_count(tmp_path: Path) -> None:
    message = error_of(tmp_path, changed(servos=[{"id": 1, "model": "XL430-W250"}]))
    assert "servos" in message and "1 servos for 2 links" in message


def test_missing_calibration_file_for_hardware(tmp_path: Path) -> None:
    message = error_of(tmp_path, changed(bus={"port": "/dev/ttyUSB0"},
                                         calibration="calib/none.yaml"))
    assert "calibration" in message and "armctl calibrate" in message
    assert str(tmp_path / "calib" / "none.yaml") in message


def test_hardware_needs_a_calibration_key(tmp_path: Path) -> None:
    message = error_of(tmp_path, changed(bus={"port": "/dev/ttyUSB0"}))
    assert "calibration" in message


def test_sim_tolerates_a_missing_calibration_file(tmp_path: Path) -> None:
    config = load_config(write(tmp_path, changed(calibration="calib/later.yaml")))
    assert config.calibration == tmp_path / "calib" / "later.yaml"


def test_calibration_path_is_relative_to_the_config_file(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "sub").mkdir()
    path = write(tmp_path / "sub", changed(calibration="../c.yaml"), "x.yaml")
    monkeypatch.chdir(ROOT)
    assert load_config(path).calibration == tmp_path / "c.yaml"


@pytest.mark.parametrize(
    ("section", "fragment"),
    [
        ({"control": {"max_speed": float("nan")}}, "control.max_speed"),
        ({"control": {"rate_hz": "fast"}}, "control.rate_hz"),
        ({"control": {"rate_hz": -5}}, "control.rate_hz"),
        ({"control": {"rate_hz": 0.5}}, "control.rate_hz: 0.5 Hz is outside 5..4000"),
        ({"control": {"rate_hz": 1e7}}, "control.rate_hz: 1e+07 Hz is outside"),
        ({"control": {"home": [0.0]}}, "control.home"),
        ({"control": {"home": [0.0, 3.0]}}, "control.home[1]"),
        ({"control": {"method": "dsl"}}, "'dls'"),
        ({"control": {"on_exit": "off"}}, "control.on_exit"),
        ({"control": {"realtime_priority": 100}}, "control.realtime_priority: must be in 0..99"),
        ({"control": {"realtime_priority": True}}, "control.realtime_priority"),
        ({"bus": {"baudrate": 1_000_001}}, "bus.baudrate"),
        ({"bus": {"protocol": 1.0}}, "bus.protocol"),
        ({"bus": {"retries": True}}, "bus.retries"),
        ({"bus": {"port": 7}}, "bus.port"),
        ({"servos": [{"id": 1.5, "model": "XL430-W250"}, {"id": 2, "model": "XL430-W250"}]},
         "servos[0].id"),
        ({"servos": [{"id": 254, "model": "XL430-W250"}, {"id": 2, "model": "XL430-W250"}]},
         "servos[0].id"),
        ({"servos": [{"model": "XL430-W250"}, {"id": 2, "model": "XL430-W250"}]}, "servos[0]"),
        ({"arm": {"links": [{"name": "a", "length": float("nan")}, 0.1]}}, "arm.links[0].length"),
        ({"obstacles": [{"center": [0.1, "x"], "radius": 0.1}]}, "obstacles[0].center[1]"),
    ],
)
def test_bad_values_name_their_key(tmp_path: Path, section: dict, fragment: str) -> None:
    assert fragment in error_of(tmp_path, changed(**section))


def test_yaml_duplicate_key_is_an_error_not_a_silent_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "arm.yaml"
    path.write_text(yaml.safe_dump(GOOD) + "bus: {port: sim}\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="'bus' appears twice"):
        load_config(path)


def test_broken_yaml_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "arm.yaml"
    path.write_text("arm:\n  links: [0.1, 0.1\nservos: []\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"arm.yaml: not valid YAML \(line \d+"):
        load_config(path)


@pytest.mark.parametrize(("text", "value"), [("1e-3", 1e-3), ("1.5E+1", 15.0), ("2.0e1", 20.0),
                                           ("0.01", 0.01), ("3", 3.0)])
def test_exponent_numbers_are_numbers_not_yaml_1_1_strings(tmp_path: Path, text: str,
                                                            value: float) -> None:
    data = {**GOOD, "control": {**GOOD["control"], "tolerance": "TOL"}}
    path = tmp_path / "arm.yaml"
    path.write_text(yaml.safe_dump(data).replace("TOL", text), encoding="utf-8")
    assert load_config(path).control.tolerance == pytest.approx(value)


def test_an_empty_config_says_so(tmp_path: Path) -> None:
    path = tmp_path / "arm.yaml"
    path.write_text("# nothing yet\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="arm.yaml: the file is empty"):
        load_config(path)


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "nope.yaml")


def test_with_port_overrides_only_the_port(tmp_path: Path) -> None:
    config = load_config(write(tmp_path, GOOD))
    moved = config.with_port("/dev/ttyUSB1")
    assert moved.bus.port == "/dev/ttyUSB1" and moved.bus.baudrate == config.bus.baudrate
    assert config.with_port(None) is config
    assert math.isclose(moved.control.max_speed, config.control.max_speed)
