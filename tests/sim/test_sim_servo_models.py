"""servo_models: facts come from the SDK's shipped control tables, lookups forgive spelling."""

from __future__ import annotations

import math

import pytest

from armctl.errors import ConfigError
from armctl.servo_models import ControlItem, known_models, model_by_name, model_by_number


@pytest.mark.parametrize("spelling", ["XL430-W250", "xl430_w250", "Xl430-w250", " xl430w250 "])
def test_lookup_accepts_common_spellings(spelling: str) -> None:
    model = model_by_name(spelling)
    assert model.name == "XL430-W250"
    assert model.number == 1060


def test_x_series_facts_match_the_e_manual() -> None:
    model = model_by_name("XM430-W210")
    assert model_by_number(1030) == model
    assert model.item("Goal Position") == ControlItem(116, 4)
    assert model.item("Present Position") == ControlItem(132, 4)
    assert model.item("Torque Enable") == ControlItem(64, 1)
    assert model.item("Bus Watchdog") == ControlItem(98, 1)
    assert model.item("Hardware Error Status") == ControlItem(70, 1)
    assert (model.zero_tick, model.min_tick, model.max_tick) == (2048, 0, 4095)
    assert math.isclose(model.rad_per_tick * 4095, 2 * math.pi, rel_tol=1e-6)


def test_xl330_and_xl430_are_known() -> None:
    names = {m.name for m in known_models()}
    assert {"XL430-W250", "XL330-M288", "XM430-W350"} <= names
    assert all(m.has_item("Goal Position") and m.has_item("Present Position")
               for m in known_models())


def test_unknown_model_names_close_matches() -> None:
    with pytest.raises(ConfigError, match="XL430-W250"):
        model_by_name("XL430-W25")
    with pytest.raises(ConfigError, match="1060"):
        model_by_number(1061)


def test_unknown_item_is_a_clear_error() -> None:
    with pytest.raises(ConfigError, match="Goal Position"):
        model_by_name("XL430-W250").item("Goal Positon")


def test_models_are_hashable_and_immutable() -> None:
    model = model_by_name("XL330-M288")
    assert model in {model}
    with pytest.raises(TypeError):
        model.items["Goal Position"] = ControlItem(0, 1)  # type: ignore[index]


def test_protocol1_tables_come_from_the_packaged_emanual_files() -> None:
    ax = model_by_name("AX-12A")
    assert (ax.number, ax.protocol) == (12, 1.0)
    assert (ax.zero_tick, ax.min_tick, ax.max_tick) == (512, 0, 1023)
    assert math.isclose(math.degrees(ax.rad_per_tick * 1023), 300.0, rel_tol=1e-6)
    assert ax.item("CW Angle Limit") == ControlItem(6, 2)
    assert ax.item("CCW Angle Limit") == ControlItem(8, 2)
    assert ax.item("Goal Position") == ControlItem(30, 2)
    assert ax.item("Present Position") == ControlItem(36, 2)
    assert ax.item("Torque Enable") == ControlItem(24, 1)
    assert math.isclose(ax.velocity_rad_s_per_unit, 0.111 * 2 * math.pi / 60, rel_tol=1e-6)
    assert ax.units["Present Load"].sign == "direction bit 10"
    assert ax.units["Present Voltage"].scale == 0.1
    mx = model_by_name("MX-28", protocol=1.0)
    assert (mx.name, mx.number, mx.max_tick) == ("MX-28-P1", 29, 4095)
    assert mx.item("Goal Acceleration") == ControlItem(73, 1)
    assert model_by_name("MX-28").protocol == 2.0  # the SDK's table keeps its name
    assert model_by_number(310).name == "MX-64-P1"
    assert model_by_number(320).item("Drive Mode") == ControlItem(10, 1)
    assert "Drive Mode" not in model_by_number(310).items


def test_protocol_mismatch_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="Protocol 1"):
        model_by_name("AX-12A", protocol=2.0)


def test_protocol1_error_bits_and_encodings() -> None:
    from armctl.servo_models import (
        decode_direction_bit,
        encode_direction_bit,
        protocol1_baud_matches,
        protocol1_baud_rate,
        protocol1_baud_register,
        protocol1_error_names,
    )

    assert protocol1_error_names(0x24) == ("overheating", "overload")  # the e-manual's example
    assert protocol1_error_names(0x7F) == ("input voltage", "angle limit", "overheating",
                                            "range", "checksum", "overload", "instruction")
    assert (decode_direction_bit(300), decode_direction_bit(1024 + 300)) == (300, -300)
    assert decode_direction_bit(1024) == 0
    assert encode_direction_bit(-300) == 1324 and encode_direction_bit(5000) == 1023
    assert protocol1_baud_register(57600) == 34 and protocol1_baud_register(1_000_000) == 1
    assert protocol1_baud_rate(1) == 1_000_000
    assert protocol1_baud_matches(34, 57600) and not protocol1_baud_matches(34, 115200)
    with pytest.raises(ConfigError, match="57600"):
        protocol1_baud_register(12345)
