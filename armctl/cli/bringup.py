"""`armctl setup` and `armctl doctor`: building an arm's bus, and checking it.

``setup`` gives each servo of the config its ID and baud rate, one servo connected at a time
(prompts on stdin, so a script can pipe the Enters in, as for ``calibrate``). ``doctor`` prints
one table of checks with a fix for each failure and exits 1 if any failed. Both open the port
with `armctl.hal.port.open_locked` (the port's flock, as every command that talks to servos),
so they never share a bus with a running controller, and neither turns torque on (setup turns it
off to write EEPROM).

On ``--port sim``, setup runs on factory-fresh simulated servos of the config's models (every
one ID 1 at its factory baud rate), plugged in one at a time as the prompts say; doctor runs on
the simulated arm itself.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from armctl.cli.hardware import _ask, _config
from armctl.errors import ArmctlError, InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("setup", help="give new servos their IDs and baud rate, one at a time")
    p.add_argument("--config", metavar="FILE", help="arm config (default: the packaged arm)")
    p.add_argument("--port", metavar="PORT", help="serial device, or 'sim' (default: the config's)")
    p.add_argument("--baud", metavar="B", type=int, nargs="+", action="extend",
                   help="only look for servos at these baud rates (default: every standard one)")
    p.set_defaults(func=cmd_setup)

    p = sub.add_parser("doctor", help="check the host, the bus and every servo; a fix for each")
    p.add_argument("--config", metavar="FILE", help="arm config (default: the packaged arm)")
    p.add_argument("--port", metavar="PORT", help="serial device, or 'sim' (default: the config's)")
    p.add_argument("--sysfs", metavar="DIR", type=Path, default=None,
                   help="where the USB-serial adapters' latency timers are (default: "
                        "/sys/bus/usb-serial/devices)")
    p.add_argument("--fix", action="store_true",
                   help="first write what armctl itself sets (Return Delay Time 0, the "
                        "calibrated EEPROM limits); lets go of servos it changes")
    p.add_argument("--no-scan", action="store_true",
                   help="skip the scan of other baud rates (slow on Protocol 1.0: one ping per ID)")
    p.set_defaults(func=cmd_doctor)


def _open(config):
    """The config's port under its lock (released by ``closePort``)."""
    from armctl.hal.port import open_locked

    bus = config.bus
    return open_locked(bus.port, bus.baudrate, latency_timer_ms=bus.latency_timer_ms,
                       timeout_ms=bus.timeout_ms, protocol=bus.protocol,
                       servos=[(s.id, s.model.name) for s in config.servos])


def _bauds(args: argparse.Namespace, protocols) -> dict[float, tuple[int, ...]] | None:
    if not args.baud:
        return None
    from dynamixel_sdk import PortHandler

    for baud in args.baud:
        if PortHandler("none").getCFlagBaud(baud) <= 0:
            raise InputError(f"--baud {baud}: not a baud rate dynamixel-sdk supports")
    return {p: tuple(args.baud) for p in protocols}


def cmd_setup(args: argparse.Namespace) -> int:
    from armctl.hal.discovery import protocols_for
    from armctl.hal.setup import run_setup

    config = _config(args)
    protocols = {p for s in config.servos for p in protocols_for(s.model)}
    bauds = _bauds(args, protocols)
    port = _open(config)
    try:
        plug = None
        if config.bus.is_sim:
            from armctl.sim.chain import SimChain

            chain = SimChain.factory_fresh([s.model for s in config.servos],
                                           clock=port.chain.clock, connected=())
            port.chain = chain

            def plug(place: int | None) -> None:
                if place is None:
                    for k in range(len(config.servos)):
                        chain.connect(k)
                else:
                    chain.connect_only(place)

            print(f"armctl setup: simulated bench of {len(config.servos)} factory-fresh "
                  "servos (all ID 1 at their factory baud rate)")
        run_setup(port, config, _ask, print, plug, bauds)
    finally:
        port.closePort()
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    from armctl.hal.calibration import load_calibration
    from armctl.hal.doctor import (
        FAIL,
        SKIP,
        Check,
        format_table,
        host_checks,
        scan_checks,
        servo_checks,
    )
    from armctl.hal.port import SYSFS_USB_SERIAL

    config = _config(args)
    checks = host_checks(config.bus, args.sysfs or SYSFS_USB_SERIAL)
    calibration = None
    if config.calibration is not None and config.calibration.is_file():
        calibration = load_calibration(config.calibration)
    else:
        checks.append(Check("calibration", SKIP, "no calibration file: EEPROM limits not "
                            "checked", ""))
    if not any(c.failed for c in checks[:1]):  # the port exists and may be used
        try:
            port = _open(config)
        except ArmctlError as exc:
            checks.append(Check(f"open {config.bus.port}", FAIL, str(exc),
                                "see the port check above"))
        else:
            try:
                if args.fix:
                    try:
                        _fix(port, config, calibration)
                    except ArmctlError as exc:
                        checks.append(Check("fix", FAIL, str(exc), "see the checks below"))
                checks += servo_checks(port, config, calibration)
                if not args.no_scan:
                    checks += scan_checks(port, config)
            finally:
                port.closePort()
    print(format_table(checks))
    failed = [c for c in checks if c.failed]
    if failed:
        print(f"armctl doctor: {len(failed)} of {len(checks)} checks failed; the fix is under "
              "each")
        return 1
    print(f"armctl doctor: all {len(checks)} checks passed")
    return 0


def _fix(port, config, calibration) -> None:
    """What `JointArm.configure` writes before torque comes on (EEPROM: Return Delay Time 0,
    the calibrated limits, position control mode), on the doctor's open port."""
    from armctl.hal.arm import arm_class, calibration_for

    calib = calibration if calibration is not None else calibration_for(config)
    arm = arm_class(config)(config, port, calib)
    changes = arm.eeprom_changes()
    arm.configure()
    for sid, name, value in changes:
        print(f"armctl doctor: fixed servo ID {sid}: {name} := {value}")
