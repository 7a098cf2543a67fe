"""`armctl doctor`: the bring-up checks, one table, a fix for every failure.

Why: most first-day failures of a Dynamixel arm are not in the code: a missing ``dialout``
group, the USB adapter's 16 ms latency timer, a servo left at another baud rate or ID, two
servos sharing ID 1, a weak supply, a hot servo. Each check here reads what it needs (the host:
the device node and sysfs; the servos: registers through the same `Bus` as everything else)
and returns a `Check` saying what it found and what to do. Nothing is written to a servo.

Host checks run first and need no bus. Servo checks run at the configured baud rate and
protocol; the scan then probes every other standard baud rate and protocol (`discovery`) for
servos the arm would not see, and pings every configured ID for a second answer.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from dynamixel_sdk import PortHandler

from armctl.errors import CommError
from armctl.hal.bus import decode_hardware_error
from armctl.hal.calibration import Calibration
from armctl.hal.discovery import (
    STANDARD_BAUDS,
    Collision,
    Found,
    answers,
    probe_bus,
    protocols_for,
    scan,
)
from armctl.hal.port import SYSFS_USB_SERIAL, adapter_latency_ms
from armctl.hal.protocol1 import PROTOCOL as PROTOCOL1
from armctl.hal.protocol1 import decode_error, item_named

OK, FAIL, SKIP = "ok", "FAIL", "skip"
HOT_MARGIN_C = 10  # a servo within this of its Temperature Limit is about to shut down
LATENCY_GOAL_MS = 1.0
UDEV_RULE = ('ACTION=="add", SUBSYSTEM=="usb-serial", DRIVER=="ftdi_sio", '
             'ATTR{latency_timer}="1"')
UDEV_FILE = "/etc/udev/rules.d/99-dynamixel-latency.rules"


@dataclass(frozen=True)
class Check:
    """One line of the table: what was checked, ok/FAIL/skip, what was found, how to fix it."""

    name: str
    status: str
    found: str
    fix: str = ""

    @property
    def failed(self) -> bool:
        return self.status == FAIL


# ---- the host --------------------------------------------------------------------------------


def check_port(device: str, *, access: Callable[[str, int], bool] = os.access,
               groups: Callable[[], list[int]] = os.getgroups) -> Check:
    """The device exists, is a character device, and this user may read and write it."""
    name = f"port {device}"
    try:
        st = os.stat(device)
    except FileNotFoundError:
        return Check(name, FAIL, "no such device",
                     "plug the USB adapter in and check the name: ls /dev/ttyUSB* /dev/ttyACM*")
    except OSError as exc:
        return Check(name, FAIL, f"cannot look at it ({exc.strerror})",
                     "check the path and its directory's permissions")
    if not stat.S_ISCHR(st.st_mode):
        return Check(name, FAIL, "not a character device",
                     "pass the adapter's device, such as /dev/ttyUSB0")
    if access(device, os.R_OK | os.W_OK):
        return Check(name, OK, "exists, readable and writable")
    try:
        import grp  # POSIX only; Windows has no device groups to fix

        group = grp.getgrgid(st.st_gid).gr_name
    except (ImportError, KeyError):
        group = str(st.st_gid)
    member = st.st_gid in groups()
    found = f"not writable by this user (owned by group {group}"
    found += ", which this session is in)" if member else ", which this user is not in)"
    fix = (f"sudo usermod -aG {group} $USER, then log out and back in" if not member
           else f"sudo chmod g+rw {device}")
    return Check(name, FAIL, found, fix)


def check_latency(device: str, configured_ms: float, sysfs: Path = SYSFS_USB_SERIAL) -> Check:
    """The USB-serial adapter's latency timer (sysfs): every status waits up to one period in
    the adapter, and the FTDI default is 16 ms."""
    tty = Path(device).resolve().name
    node = sysfs / tty / "latency_timer"
    actual = adapter_latency_ms(device, sysfs)
    name = "latency timer"
    if actual is None:
        return Check(name, SKIP, f"{node} not found: not a USB-serial adapter with one")
    fix = (f"echo 1 | sudo tee {node}; to keep it across replugging, put {UDEV_RULE} into "
           f"{UDEV_FILE}; then set bus.latency_timer_ms: 1")
    if actual > LATENCY_GOAL_MS:
        return Check(name, FAIL, f"{actual:g} ms (a status can wait that long in the adapter)",
                     fix)
    if configured_ms > actual:
        return Check(name, FAIL, f"{actual:g} ms, but bus.latency_timer_ms is {configured_ms:g}, "
                     "so every timeout waits longer than it needs",
                     f"set bus.latency_timer_ms: {actual:g}")
    return Check(name, OK, f"{actual:g} ms")


def host_checks(bus, sysfs: Path = SYSFS_USB_SERIAL) -> list[Check]:
    if bus.is_sim:
        return [Check(f"port {bus.port}", SKIP, "simulated servos, no device"),
                Check("latency timer", SKIP, "simulated servos, no adapter")]
    return [check_port(bus.port), check_latency(bus.port, bus.latency_timer_ms, sysfs)]


# ---- the servos ------------------------------------------------------------------------------


def servo_checks(port: PortHandler, config, calibration: Calibration | None) -> list[Check]:
    """Per configured servo at the configured baud rate and protocol: answers, model, firmware,
    input voltage, temperature, hardware errors, EEPROM limits, Return Delay Time."""
    bus_cfg = config.bus
    bus = probe_bus(port, bus_cfg.protocol, bus_cfg.baudrate, retries=bus_cfg.retries)
    joints = {j.id: j for j in calibration.joints} if calibration is not None else {}
    checks: list[Check] = []
    firmware: dict[str, dict[int, int]] = {}
    answered: list[int] = []
    for i, servo in enumerate(config.servos):
        label = f"ID {servo.id} ({servo.link})"
        m = servo.model
        try:
            ping = bus.ping(servo.id)
        except CommError:
            count = answers(bus, servo.id)
            if count > 1:
                checks.append(Check(label, FAIL, "answered by more than one servo (their "
                                    "answers collide)", "connect the servos one at a time and "
                                    "run `armctl setup`"))
                continue
            if count:  # it answers PING, not READ (a Protocol 1.0 ping reads the model too)
                checks.append(_no_reads(label))
                continue
            checks.append(Check(label, FAIL, f"no answer at {bus_cfg.baudrate} baud, Protocol "
                                f"{bus_cfg.protocol:.1f}",
                                "check its cable and power; the scan below shows it if it is "
                                "at another baud rate or ID (then run `armctl setup`)"))
            continue
        if ping.model_number != m.number:
            checks.append(Check(label, FAIL, f"answers as {ping.model_name}, "
                                f"the config says {m.name}",
                                f"put a {m.name} on link {servo.link!r}, or fix "
                                f"servos[{i}].model"))
            continue
        checks.append(Check(label, OK, f"{m.name} at {bus_cfg.baudrate} baud, Protocol "
                            f"{bus_cfg.protocol:.1f}"))
        answered.append(servo.id)
        firmware.setdefault(m.name, {})[servo.id] = ping.firmware
        try:
            checks += _health(bus, servo, label, joints.get(servo.id))
        except CommError:  # it answers PING but not READ: Status Return Level 0
            checks.append(_no_reads(label))
    for name, versions in firmware.items():
        if len(set(versions.values())) > 1:
            listed = ", ".join(f"ID {sid}: {v}" for sid, v in sorted(versions.items()))
            checks.append(Check(f"firmware {name}", FAIL, f"differs ({listed})",
                                "update them all with Dynamixel Wizard 2.0 (Firmware Update) "
                                "so every joint behaves alike"))
        elif versions:
            checks.append(Check(f"firmware {name}", OK,
                                f"{next(iter(versions.values()))} on all {len(versions)}"))
    if bus_cfg.protocol != PROTOCOL1 and answered == [s.id for s in config.servos]:
        checks.append(_fast_read_check(bus, port, config))
    return checks


def _fast_read_check(bus, port: PortHandler, config) -> Check:
    """Whether the control cycle will read with FAST SYNC READ (`JointArm.use_fast_read`)."""
    from armctl.hal.arm import _clock_of, shared_item

    name = "fast sync read"
    if not config.bus.fast_sync_read:
        return Check(name, SKIP, "off (bus.fast_sync_read: false): the cycle uses the plain "
                     "sync read")
    item = shared_item([s.model for s in config.servos], "Present Position", config.where)
    reader = bus.sync_reader(item, [s.id for s in config.servos], fast=True)
    if reader.fast_answers(_clock_of(port).sleep):
        return Check(name, OK, f"all {len(config.servos)} servos answer it: the cycle reads "
                     "their positions in one status packet")
    return Check(name, SKIP, "not answered: the cycle uses the plain sync read (a status per "
                 "servo, more wire time a cycle)",
                 "X-series servos answer it from firmware 45 on: update them with Dynamixel "
                 "Wizard 2.0 (Firmware Update) for the faster cycle")


def _no_reads(label: str) -> Check:
    return Check(f"{label} registers", FAIL, "answers a ping but no read",
                 "set its Status Return Level to 2 with Dynamixel Wizard (armctl needs a status "
                 "for every instruction)")


def _health(bus, servo, label: str, joint) -> list[Check]:
    m, sid = servo.model, servo.id
    p1 = getattr(bus, "protocol", 2.0) == PROTOCOL1

    def read(*names: str) -> int | None:
        item = item_named(m, *names)
        return None if item is None else bus.read(sid, item, f"a read of {names[0]}",
                                                  check=False)

    out: list[Check] = []
    volts = read("Present Input Voltage", "Present Voltage")
    lo, hi = read("Min Voltage Limit"), read("Max Voltage Limit")
    if volts is not None and lo is not None and hi is not None:
        found = f"{volts / 10:.1f} V (its limits {lo / 10:.1f}..{hi / 10:.1f} V)"
        out.append(Check(f"{label} voltage", OK, found) if lo <= volts <= hi else
                   Check(f"{label} voltage", FAIL, found,
                         f"give it {lo / 10:.1f}..{hi / 10:.1f} V: check the supply's rating "
                         "and the chain's cables and connectors (each drops voltage)"))
    temp, limit = read("Present Temperature"), read("Temperature Limit")
    if temp is not None and limit is not None:
        found = f"{temp} °C (shuts down at {limit} °C)"
        out.append(Check(f"{label} temperature", OK, found) if temp < limit - HOT_MARGIN_C else
                   Check(f"{label} temperature", FAIL, found,
                         "let it cool with torque off; lower the load (shorter links, lower "
                         "control.max_speed/max_accel) or free a joint that is pushing"))
    if p1:
        _, error = bus.read_with_error(sid, m.item("Model Number"), "a read of Model Number")
        names = decode_error(error)
        reboot = "remove the cause (supply, heat, load), then power-cycle it"
    else:
        names = decode_hardware_error(read("Hardware Error Status") or 0)
        reboot = f"remove the cause, then `armctl scan --reboot {sid}` or power-cycle it"
    out.append(Check(f"{label} errors", FAIL, ", ".join(names), reboot) if names else
               Check(f"{label} errors", OK, "none"))
    if joint is not None:
        low_name, high_name = (("CW Angle Limit", "CCW Angle Limit") if p1 else
                               ("Min Position Limit", "Max Position Limit"))
        low, high = read(low_name), read(high_name)
        found = f"{low_name}/{high_name} {low}..{high}, calibrated {joint.min_tick}.." \
                f"{joint.max_tick}"
        out.append(Check(f"{label} EEPROM limits", OK, found)
                   if (low, high) == (joint.min_tick, joint.max_tick) else
                   Check(f"{label} EEPROM limits", FAIL, found,
                         "`armctl doctor --fix` writes them from the calibration (armctl "
                         "also does whenever it turns torque on); a servo that keeps other "
                         "limits after that has its EEPROM locked: power-cycle it"))
    level = read("Status Return Level")
    if level is not None:
        found = {0: "0 (answers PING only)", 1: "1 (answers reads only)"}.get(level, str(level))
        out.append(Check(f"{label} status level", OK, found) if level == 2 else
                   Check(f"{label} status level", FAIL, found,
                         "set Status Return Level to 2 with Dynamixel Wizard: armctl waits for "
                         "the status of every write, so each one would time out"))
    delay = read("Return Delay Time")
    if delay is not None:
        found = f"{delay} ({delay * 2} µs before every status)"
        out.append(Check(f"{label} return delay", OK, found) if delay == 0 else
                   Check(f"{label} return delay", FAIL, found,
                         "`armctl doctor --fix` sets it to 0 (armctl also does whenever it "
                         "turns torque on)"))
    return out


def scan_checks(port: PortHandler, config,
                bauds: dict[float, Sequence[int]] | None = None) -> list[Check]:
    """Servos the arm would not see (another baud rate, protocol or ID) and IDs answered
    twice."""
    bus_cfg = config.bus
    rates = bauds or STANDARD_BAUDS
    protocols: list[float] = []
    for s in config.servos:
        protocols += [p for p in protocols_for(s.model) if p not in protocols]
    wanted = {s.id: s for s in config.servos}
    strays: list[Found] = []
    checks = []
    for protocol in protocols:
        for baud in sorted(set(rates[protocol]) | {bus_cfg.baudrate}):
            try:
                answered = scan(port, protocol, baud)
            except Collision as exc:
                checks.append(Check(f"scan {baud} baud, Protocol {protocol:.1f}", FAIL, str(exc),
                                    "connect the servos one at a time and run `armctl setup`"))
                continue
            for found in answered:
                home = protocol == bus_cfg.protocol and baud == bus_cfg.baudrate
                if not (home and found.id in wanted):
                    strays.append(found)
    checks += [Check(f"scan {f.describe()}", FAIL, "not part of the arm (not where the config "
                     f"looks: {bus_cfg.baudrate} baud, Protocol {bus_cfg.protocol:.1f}, IDs "
                     f"{', '.join(str(i) for i in wanted)})",
                     "give it its ID and baud rate with `armctl setup` (one servo connected), "
                     "or unplug it") for f in strays]
    bus = probe_bus(port, bus_cfg.protocol, bus_cfg.baudrate)
    for sid in wanted:
        if answers(bus, sid) > 1:
            checks.append(Check(f"scan ID {sid}", FAIL, "answered by more than one servo",
                                "connect the servos one at a time and run `armctl setup`"))
    if not checks:
        tried = "; ".join(f"Protocol {p:.1f} at {', '.join(str(b) for b in rates[p])}"
                          for p in protocols)
        checks.append(Check("scan", OK, f"no other servos, no shared IDs ({tried})"))
    return checks


def bus_checks(port: PortHandler, config, calibration: Calibration | None,
               bauds: dict[float, Sequence[int]] | None = None) -> list[Check]:
    return servo_checks(port, config, calibration) + scan_checks(port, config, bauds)


def format_table(checks: Sequence[Check]) -> str:
    """One line a check; the fix under each failure."""
    width = max(len(c.name) for c in checks)
    lines = [f"{'check':<{width}}  {'result':<6}  found"]
    for c in checks:
        lines.append(f"{c.name:<{width}}  {c.status:<6}  {c.found}")
        if c.fix:
            lines.append(f"{'':<{width}}  {'':<6}  fix: {c.fix}")
    return "\n".join(lines)
