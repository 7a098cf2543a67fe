"""`armctl doctor`: each injected fault is named with its fix; a healthy arm passes."""

from __future__ import annotations

import os
import re

import pytest

from armctl.cli import main
from armctl.config import load_config
from armctl.hal.arm import connect
from armctl.hal.doctor import FAIL, OK, SKIP, bus_checks, check_latency, check_port
from armctl.hal.port import open_port
from armctl.sim.chain import SimChain
from armctl.sim.servo import SimServo

XL430 = "config/xl430_3link.yaml"
AX12A = "config/ax12a_3link.yaml"


@pytest.fixture(params=[XL430, AX12A])
def healthy(request):
    """A configured arm (EEPROM as armctl leaves it after a torque-on), torque off again."""
    config = load_config(request.param, require_calibration=False)
    arm = connect(config, quiet=True)
    arm.configure()
    yield config, arm
    arm.close(on_exit="torque_off")


def failures(checks):
    return {c.name: c for c in checks if c.status == FAIL}


def test_a_healthy_arm_passes_every_check(healthy):
    config, arm = healthy
    checks = bus_checks(arm.port, config, arm.calibration)
    assert failures(checks) == {}
    names = {c.name for c in checks}
    for part in ("", " voltage", " temperature", " errors", " EEPROM limits", " return delay"):
        assert f"ID 2 (fore){part}" in names
    assert any(c.name.startswith("firmware") and c.status == OK for c in checks)
    assert any(c.name == "scan" and c.status == OK for c in checks)


def test_a_servo_at_another_baud_rate_is_missed_and_found_by_the_scan(healthy):
    config, arm = healthy
    servo = arm.port.chain.servo(2)
    servo.set_value("Baud Rate", 34 if config.bus.protocol == 1.0 else 1)  # 57600 either way
    bad = failures(bus_checks(arm.port, config, arm.calibration))
    assert bad["ID 2 (fore)"].found == (f"no answer at 1000000 baud, Protocol "
                                        f"{config.bus.protocol:.1f}")
    stray = [c for name, c in bad.items() if name.startswith("scan ID 2 ") and "57600 baud" in name]
    assert stray and "armctl setup" in stray[0].fix


def test_a_missing_servo_is_named(healthy):
    config, arm = healthy
    arm.port.chain.disconnect(2)  # place 2: the third servo, ID 3
    bad = failures(bus_checks(arm.port, config, arm.calibration))
    assert set(bad) == {"ID 3 (hand)"} and "check its cable and power" in bad["ID 3 (hand)"].fix


def test_a_servo_of_another_model_is_named():
    config = load_config(XL430, require_calibration=False)
    port = open_port("sim", latency_timer_ms=1.0,
                     servos=[(1, "XL430-W250"), (2, "XL330-M288"), (3, "XL430-W250")])
    bad = failures(bus_checks(port, config, None))
    assert bad["ID 2 (fore)"].found == "answers as XL330-M288, the config says XL430-W250"
    assert "servos[1].model" in bad["ID 2 (fore)"].fix


def test_a_hot_servo_and_a_low_supply_are_named_against_its_own_limits(healthy):
    config, arm = healthy
    chain = arm.port.chain
    limit = chain.servo(1).value("Temperature Limit")
    chain.servo(1).set_temperature(limit - 5)  # hot, not yet shut down
    chain.servo(3).set_supply_voltage(5.0)  # under every model's Min Voltage Limit
    bad = failures(bus_checks(arm.port, config, arm.calibration))
    assert bad["ID 1 (upper) temperature"].found == f"{limit - 5} °C (shuts down at {limit} °C)"
    assert "let it cool" in bad["ID 1 (upper) temperature"].fix
    assert bad["ID 3 (hand) voltage"].found.startswith("5.0 V (its limits 6.0..")
    assert bad["ID 3 (hand) errors"].found == "input voltage"
    assert "ID 1 (upper) errors" not in bad


def test_eeprom_limits_and_return_delay_as_they_come_from_the_factory_fail():
    config = load_config(AX12A)
    with connect(config, quiet=True) as arm:  # never torqued: factory EEPROM
        bad = failures(bus_checks(arm.port, config, arm.calibration))
        assert bad["ID 1 (upper) EEPROM limits"].found == (
            "CW Angle Limit/CCW Angle Limit 0..1023, calibrated 17..997")
        assert bad["ID 1 (upper) return delay"].found == "250 (500 µs before every status)"
        assert "armctl doctor --fix" in bad["ID 1 (upper) return delay"].fix


def test_two_servos_sharing_an_id_are_found():
    config = load_config(XL430, require_calibration=False)
    port = open_port("sim", latency_timer_ms=1.0,
                     servos=[(s.id, s.model.name) for s in config.servos])
    clock = port.chain.clock
    servos = list(port.chain.servos) + [SimServo(2, config.servos[1].model, clock)]
    port.chain = SimChain(servos, clock, shared_ids=True)
    bad = failures(bus_checks(port, config, None))
    assert bad["scan ID 2"].found == "answered by more than one servo"
    assert bad["ID 2 (fore)"].found == "answered by more than one servo (their answers collide)"


def test_new_servos_left_on_the_bus_collide_and_are_named():
    config = load_config(XL430, require_calibration=False)
    port = open_port("sim", latency_timer_ms=1.0,
                     servos=[(s.id, s.model.name) for s in config.servos])
    clock = port.chain.clock
    fresh = SimChain.factory_fresh(["XL430-W250"] * 2, clock=clock)  # ID 1 at 57600, twice
    port.chain = SimChain(list(port.chain.servos) + list(fresh.servos), clock, shared_ids=True)
    bad = failures(bus_checks(port, config, None))
    collision = bad["scan 57600 baud, Protocol 2.0"]
    assert collision.found.startswith("more than one servo answers at 57600 baud")
    assert "armctl setup" in collision.fix
    assert "ID 1 (upper)" not in bad  # the arm's own ID 1 at 1 Mbaud is fine


def test_the_latency_timer_is_read_from_sysfs(tmp_path):
    node = tmp_path / "ttyUSB0"
    node.mkdir()
    (node / "latency_timer").write_text("16\n")
    check = check_latency("/dev/ttyUSB0", 16.0, sysfs=tmp_path)
    assert check.status == FAIL and check.found.startswith("16 ms")
    assert f"echo 1 | sudo tee {node / 'latency_timer'}" in check.fix
    assert 'ATTR{latency_timer}="1"' in check.fix and "/etc/udev/rules.d/" in check.fix
    (node / "latency_timer").write_text("1\n")
    assert check_latency("/dev/ttyUSB0", 1.0, sysfs=tmp_path).status == OK
    longer = check_latency("/dev/ttyUSB0", 16.0, sysfs=tmp_path)
    assert longer.status == FAIL and longer.fix == "set bus.latency_timer_ms: 1"
    assert check_latency("/dev/ttyACM0", 1.0, sysfs=tmp_path).status == SKIP


def test_the_port_must_exist_and_be_writable(tmp_path):
    missing = check_port(str(tmp_path / "ttyUSB9"))
    assert missing.status == FAIL and "ls /dev/ttyUSB*" in missing.fix
    plain = tmp_path / "file"
    plain.write_text("")
    assert check_port(str(plain)).found == "not a character device"
    assert check_port(os.devnull).status == OK
    locked = check_port(os.devnull, access=lambda path, mode: False, groups=lambda: [])
    assert locked.status == FAIL and "usermod -aG" in locked.fix and "log out" in locked.fix


def test_cli_doctor_prints_one_table_and_exits_1_on_a_failure(capsys):
    assert main(["doctor", "--config", AX12A]) == 1
    out = capsys.readouterr().out
    assert out.splitlines()[0].split() == ["check", "result", "found"]
    assert "6 of 25 checks failed" in out and "fix: `armctl doctor --fix`" in out


def test_cli_doctor_fix_then_passes(capsys):
    assert main(["doctor", "--config", XL430, "--fix"]) == 0
    out = capsys.readouterr().out
    assert "fixed servo ID 1: Return Delay Time := 0" in out
    assert "all 26 checks passed" in out


def test_cli_doctor_on_a_missing_device_names_the_fix(tmp_path, capsys):
    assert main(["doctor", "--config", XL430, "--port", str(tmp_path / "ttyUSB7"),
                 "--sysfs", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "no such device" in out and "fix: plug the USB adapter in" in out


def test_setup_and_doctor_take_the_port_lock(capsys):
    from armctl.hal.port import PortLock

    with PortLock(os.devnull):  # another armctl holds the port
        assert main(["setup", "--config", XL430, "--port", os.devnull]) == 1
        assert "in use by another armctl" in capsys.readouterr().err
        assert main(["doctor", "--config", XL430, "--port", os.devnull]) == 1
        out = capsys.readouterr().out
        assert f"open {os.devnull}" in out and "in use by another armctl" in out


def test_a_servo_that_answers_only_pings_or_reads_is_named(healthy):
    config, arm = healthy
    chain = arm.port.chain
    chain.servo(1).set_value("Status Return Level", 1)
    chain.servo(2).set_value("Status Return Level", 0)
    bad = failures(bus_checks(arm.port, config, arm.calibration))
    assert bad["ID 1 (upper) status level"].found == "1 (answers reads only)"
    assert bad["ID 2 (fore) registers"].found == "answers a ping but no read"
    assert "Status Return Level to 2" in bad["ID 2 (fore) registers"].fix


def test_one_corrupt_status_is_not_a_second_servo():
    """A corrupt status counts as two servos colliding; noise (5 % of statuses here) must not:
    a second answer has to be seen on two pings in a row."""
    from armctl.hal.discovery import _answers_once, answers, probe_bus
    from armctl.sim.faults import Faults

    config = load_config(XL430, require_calibration=False)
    port = open_port("sim", latency_timer_ms=1.0,
                     servos=[(s.id, s.model.name) for s in config.servos])
    bus = probe_bus(port, 2.0, 1_000_000)
    port.chain.set_faults(Faults(corrupt_status=0.05, seed=1))
    single = [_answers_once(bus, 2) for _ in range(100)]
    port.chain.set_faults(Faults(corrupt_status=0.05, seed=1))
    assert single.count(2) > 0  # one ping alone would have reported a shared ID
    assert [answers(bus, 2) for _ in range(100)] == [1] * 100


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a POSIX pty")
def test_cli_doctor_over_a_real_serial_device_names_a_hot_servo(capsys):
    import threading

    from armctl.sim.clock import WallClock
    from armctl.sim.pty_server import PtyServer

    config = load_config(XL430, require_calibration=False)
    chain = SimChain.from_servos([(s.id, s.model.name) for s in config.servos],
                                 clock=WallClock())
    chain.servo(3).set_temperature(chain.servo(3).value("Temperature Limit") - 3)
    server = PtyServer(chain)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_s": 0.005}, daemon=True)
    thread.start()
    try:
        assert main(["doctor", "--config", XL430, "--port", server.path, "--no-scan"]) == 1
    finally:
        server.stop()
        thread.join(timeout=5)
    out = capsys.readouterr().out
    assert f"port {server.path}" in out and "exists, readable and writable" in out
    assert re.search(r"ID 3 \(hand\) temperature +FAIL +\d+ °C \(shuts down at 72 °C\)", out)
    assert "fix: let it cool" in out and re.search(r"ID 1 \(upper\) temperature +ok", out)


def test_doctor_says_whether_the_cycle_will_read_with_fast_sync_read():
    from dataclasses import replace

    config = load_config(XL430, require_calibration=False)
    arm = connect(config, quiet=True)
    try:
        def fast(cfg):
            return {c.name: c for c in bus_checks(arm.port, cfg, arm.calibration)}.get(
                "fast sync read")

        assert fast(config).status == OK
        off = replace(config, bus=replace(config.bus, fast_sync_read=False))
        assert fast(off).status == SKIP and "bus.fast_sync_read: false" in fast(off).found
        chain = arm.port.chain
        handle = chain.handle
        chain.handle = lambda data, baudrate=None: ([] if data[7] == 0x8A  # old firmware
                                                    else handle(data, baudrate))
        old = fast(config)
        assert old.status == SKIP and "plain sync read" in old.found and "firmware" in old.fix
    finally:
        arm.close(on_exit="torque_off")
    ax = load_config(AX12A, require_calibration=False)  # Protocol 1.0 has no such read
    arm = connect(ax, quiet=True)
    try:
        assert "fast sync read" not in {c.name for c in bus_checks(arm.port, ax, arm.calibration)}
    finally:
        arm.close(on_exit="torque_off")
