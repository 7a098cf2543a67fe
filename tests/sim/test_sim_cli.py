"""`armctl sim serve` argument handling: which servos get simulated, one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from armctl.cli.sim import _servos_from_config, parse_servos
from armctl.errors import ConfigError, InputError


def test_servos_flag_accepts_any_model_spelling() -> None:
    assert parse_servos("1:xl430_w250, 2:XL330-M288") == [(1, "XL430-W250"), (2, "XL330-M288")]


@pytest.mark.parametrize(
    ("text", "message"),
    [("foo", "ID:MODEL"), ("1:XL430-W250,1:XL430-W250", "twice"), ("300:XL430-W250", "0..252"),
     ("", "at least one")],
)
def test_servos_flag_errors_say_what_to_fix(text: str, message: str) -> None:
    with pytest.raises(InputError, match=message):
        parse_servos(text)


def test_unknown_model_suggests_close_names() -> None:
    with pytest.raises(ConfigError, match="XL430-W250"):
        parse_servos("1:XL430-W25")


def test_the_config_supplies_the_servos_and_their_baud_rate() -> None:
    # The packaged arm: three XL430-W250 at IDs 1..3 on 1 Mbaud; a config file's own servos and
    # baud rate otherwise (the shipped XL330 arm: IDs 11..13 at 4 Mbaud).
    assert _servos_from_config(None) == ([(i, "XL430-W250") for i in (1, 2, 3)], 1_000_000)
    xl330 = Path(__file__).resolve().parents[2] / "config" / "xl330_3link.yaml"
    assert _servos_from_config(str(xl330)) == ([(i, "XL330-M288") for i in (11, 12, 13)],
                                               4_000_000)


def test_hot_and_starved_servos_from_the_command_line(sim_serve) -> None:
    from dynamixel_sdk import PacketHandler, PortHandler

    from armctl.servo_models import protocol1_error_names

    ph = PacketHandler(1.0)
    with sim_serve("--servos", "1:AX-12A,2:AX-12A", "--temperature", "2:80",
                   "--voltage", "5.5") as (_, path):
        port = PortHandler(path)
        assert port.openPort() and port.setBaudRate(1_000_000)
        try:
            value, _, error = ph.read1ByteTxRx(port, 2, 43)
            assert value == 80 and "overheating" in protocol1_error_names(error)
            value, _, error = ph.read1ByteTxRx(port, 1, 42)
            assert value == 55 and protocol1_error_names(error) == ("input voltage",)
        finally:
            port.closePort()


def test_sim_commands_and_places_say_what_is_wrong() -> None:
    from armctl.cli.sim import _temperatures, run_command
    from armctl.sim import SimChain

    chain = SimChain.factory_fresh(["XL430-W250"] * 3)
    assert run_command(chain, "only 2") == "plugged in: 2"
    assert run_command(chain, "connect 3") == "plugged in: 2, 3"
    assert run_command(chain, "disconnect 2") == "plugged in: 3"
    assert run_command(chain, "all") == "plugged in: 1, 2, 3"
    for bad, message in (("connect 4", "1..3"), ("plug 1", "unknown command"),
                         ("only x", "1..3")):
        with pytest.raises(InputError, match=message):
            run_command(chain, bad)
    with pytest.raises(InputError, match="ID:CELSIUS"):
        _temperatures("2=80")
