"""`armctl setup` on simulated factory-fresh servos: every servo ends with the config's ID and baud
rate, one connected at a time; anything ambiguous is refused with nothing written."""

from __future__ import annotations

import io

import pytest

from armctl.cli import main
from armctl.config import load_config
from armctl.errors import CommError, HardwareError
from armctl.hal.port import open_port
from armctl.hal.setup import run_setup
from armctl.sim.chain import SimChain

ENTER = lambda prompt: ""  # noqa: E731 - the user presses Enter at every prompt


def bench(config, models=None, connected=()):
    """A port with factory-fresh simulated servos of ``models`` (default: the config's),
    ``connected`` the places plugged in."""
    models = models or [s.model.name for s in config.servos]
    port = open_port("sim", config.bus.baudrate, latency_timer_ms=1.0, protocol=config.bus.protocol,
                     servos=[(s.id, s.model.name) for s in config.servos])
    chain = SimChain.factory_fresh(models, clock=port.chain.clock, connected=connected,
                                   protocol=config.bus.protocol)
    port.chain = chain
    return port, chain


def plug_into(chain):
    def plug(place):
        if place is None:
            for k in range(len(chain.servos)):
                chain.connect(k)
        else:
            chain.connect_only(place)
    return plug


@pytest.mark.parametrize("config_path, factory_baud", [("config/xl430_3link.yaml", 57600),
                                                        ("config/ax12a_3link.yaml", 1_000_000)])
def test_three_factory_fresh_servos_end_as_ids_1_2_3_at_1_mbaud(config_path, factory_baud):
    config = load_config(config_path, require_calibration=False)
    port, chain = bench(config)
    assert [(s.id, s.baudrate) for s in chain.servos] == [(1, factory_baud)] * 3
    said = []
    steps = run_setup(port, config, ENTER, said.append, plug_into(chain))
    assert [(s.id, s.baudrate) for s in chain.servos] == [(1, 1_000_000), (2, 1_000_000),
                                                          (3, 1_000_000)]
    assert [s.before.baudrate for s in steps] == [factory_baud] * 3
    assert said[-1].startswith("All 3 servos answer at 1000000 baud as IDs 1, 2, 3")


def test_an_mx_servo_on_protocol_1_firmware_gets_its_id_and_baud(config_factory):
    config = config_factory(
        arm={"links": [{"name": "a", "length": 0.1}, {"name": "b", "length": 0.1}]},
        servos=[{"id": 5, "model": "MX-28"}, {"id": 6, "model": "MX-28"}],
        bus={"port": "sim", "protocol": 1.0, "baudrate": 1_000_000, "latency_timer_ms": 1.0})
    port, chain = bench(config)
    run_setup(port, config, ENTER, lambda s: None, plug_into(chain))
    assert [(s.id, s.baudrate) for s in chain.servos] == [(5, 1_000_000), (6, 1_000_000)]


def test_two_servos_sharing_id_1_are_refused_and_nothing_is_written():
    config = load_config("config/xl430_3link.yaml", require_calibration=False)
    port, chain = bench(config)
    with pytest.raises(HardwareError, match=r"more than one servo answers at 57600 baud, "
                                            r"Protocol 2\.0 \(their answers collide"):
        run_setup(port, config, ENTER, lambda s: None, lambda place: chain.connect_only(0, 1))
    assert [(s.id, s.baudrate) for s in chain.servos] == [(1, 57600)] * 3


def test_a_set_up_servo_left_on_the_bus_is_refused():
    config = load_config("config/xl430_3link.yaml", require_calibration=False)
    port, chain = bench(config)
    run_setup_first = config.servos[:1]
    from dataclasses import replace

    run_setup(port, replace(config, servos=run_setup_first), ENTER, lambda s: None,
              plug_into(chain))  # servo 0 is now ID 1 at 1 Mbaud
    with pytest.raises(HardwareError, match=r"2 servos answer \(ID 1 .* at 57600 baud.*; ID 1 "
                                            r".* at 1000000 baud"):
        run_setup(port, config, ENTER, lambda s: None, lambda place: chain.connect_only(0, 1))


def test_nothing_connected_is_a_comm_error_naming_what_was_tried():
    config = load_config("config/ax12a_3link.yaml", require_calibration=False)
    port, chain = bench(config)
    with pytest.raises(CommError, match=r"no servo answered \(Protocol 1\.0 at 1000000, 57600"):
        run_setup(port, config, ENTER, lambda s: None, lambda place: None)


def test_a_servo_of_another_model_is_refused():
    config = load_config("config/xl430_3link.yaml", require_calibration=False)
    port, chain = bench(config, models=["XL330-M288"] * 3)
    with pytest.raises(HardwareError, match="found XL330-M288 .* servo for link 'upper' is "
                                            "XL430-W250"):
        run_setup(port, config, ENTER, lambda s: None, plug_into(chain))
    assert chain.servos[0].id == 1 and chain.servos[0].baudrate == 57600


def test_an_mx_on_the_other_protocol_is_refused_with_the_way_out(config_factory):
    config = config_factory(
        arm={"links": [{"name": "a", "length": 0.1}]}, servos=[{"id": 2, "model": "MX-28"}],
        bus={"port": "sim", "protocol": 1.0, "latency_timer_ms": 1.0})
    port = open_port("sim", latency_timer_ms=1.0, servos=[(1, "MX-28")], protocol=2.0)
    port.chain = SimChain.factory_fresh(["MX-28"], clock=port.chain.clock)  # Protocol 2.0 firmware
    with pytest.raises(HardwareError, match=r"answers in Protocol 2\.0 .*Dynamixel Wizard"):
        run_setup(port, config, ENTER, lambda s: None, None)


def test_cli_setup_on_the_simulated_bench_reads_enters_from_stdin(monkeypatch, capsys):
    monkeypatch.setattr("sys.stdin", io.StringIO("\n" * 4))
    assert main(["setup", "--config", "config/xl430_3link.yaml", "--port", "sim"]) == 0
    out = capsys.readouterr().out
    assert "servo 3 (hand): ID 1 (XL430-W250, firmware 52) at 57600 baud, Protocol 2.0: now " \
           "ID 3 at 1000000 baud, verified" in out
    assert "All 3 servos answer at 1000000 baud as IDs 1, 2, 3" in out


def test_cli_setup_with_too_few_answers_exits_2_in_one_line(monkeypatch, capsys):
    monkeypatch.setattr("sys.stdin", io.StringIO("\n"))
    assert main(["setup", "--config", "config/ax12a_3link.yaml", "--port", "sim"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('armctl setup: no answer to "Connect only servo 2 of 3')
    assert "\n" not in err
