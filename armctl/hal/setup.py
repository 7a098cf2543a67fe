"""Motor setup, the step of building an arm before `armctl calibrate`: give every new servo the
ID and baud rate the config says, one servo on the bus at a time.

Why: every Dynamixel leaves the factory as ID 1 (X and MX at 57600 baud, AX at 1 Mbaud), so a
new chain is several servos answering as one and none of them where the config looks. The
procedure asks through two plain callables like `armctl.hal.calibrate` (``ask(prompt)``,
``say(text)``), so a script can pipe the Enters in; per servo in config order:

1. "connect only servo N, press Enter";
2. find the single servo on the bus: every standard baud rate of each protocol its model may
   speak (`armctl.hal.discovery`); nothing, or more than one servo (two IDs, or one ID answered
   twice), is refused with what to do, and nothing is written;
3. check it is the configured model in the configured protocol (an MX servo on the other
   protocol's firmware needs Dynamixel Wizard, not this);
4. torque off (EEPROM is writable only then), write ID, then Baud Rate (the servo switches rate
   after answering, so that status may be lost; the verification decides);
5. verify: at the configured baud rate the new ID answers with the configured model.

At the end, with every servo connected, all IDs must answer at the configured baud rate, each
exactly once.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from dynamixel_sdk import PortHandler

from armctl.errors import CommError, HardwareError
from armctl.hal.calibrate import _answer
from armctl.hal.discovery import (
    STANDARD_BAUDS,
    Collision,
    Found,
    answers,
    probe_bus,
    protocols_for,
    scan_everywhere,
)
from armctl.servo_models import baud_register


@dataclass(frozen=True)
class SetupStep:
    """What setup did to one servo: where it was found, what it became."""

    link: str
    before: Found
    id: int
    baudrate: int

    def describe(self) -> str:
        unchanged = self.before.id == self.id and self.before.baudrate == self.baudrate
        became = "already set" if unchanged else f"now ID {self.id} at {self.baudrate} baud"
        return f"{self.before.describe()}: {became}, verified"


def find_single(port: PortHandler, model, bauds: dict[float, Sequence[int]] | None = None
                ) -> Found:
    """The one servo on the bus, wherever it is; HardwareError for none or several."""
    try:
        found = scan_everywhere(port, protocols_for(model), bauds)
    except Collision as exc:
        raise HardwareError(f"{exc}; connect only the one to set up, then run setup "
                            "again") from None
    if not found:
        rates = bauds or STANDARD_BAUDS
        tried = ", ".join(f"Protocol {p:.1f} at {', '.join(str(b) for b in rates[p])}"
                          for p in protocols_for(model))
        raise CommError(f"no servo answered ({tried}); check that it is connected and powered "
                        "(its LED blinks once at power-on)")
    if len(found) > 1:
        raise HardwareError(
            f"{len(found)} servos answer ({'; '.join(f.describe() for f in found)}); connect "
            "only the one to set up, then run setup again")
    single = found[0]
    count = answers(probe_bus(port, single.protocol, single.baudrate), single.id)
    if count > 1:
        raise HardwareError(
            f"more than one servo answers as ID {single.id} at {single.baudrate} baud (new "
            "servos are all ID 1); connect only the one to set up, then run setup again")
    return single


def setup_servo(port: PortHandler, servo, protocol: float, baudrate: int,
                bauds: dict[float, Sequence[int]] | None = None) -> SetupStep:
    """Find the single servo on the bus and make it ``servo.id`` at ``baudrate`` (see the module
    docstring); returns what was done."""
    model = servo.model
    found = find_single(port, model, bauds)
    if found.protocol != protocol:
        raise HardwareError(
            f"the servo answers in Protocol {found.protocol:.1f} ({found.describe()}), the "
            f"config's bus is Protocol {protocol:.1f}; switch its firmware with Dynamixel "
            f"Wizard 2.0 (firmware recovery) or set bus.protocol: {found.protocol:.1f}")
    if found.ping.model_number != model.number:
        raise HardwareError(
            f"found {found.ping.model_name} ({found.describe()}), but the config's "
            f"servo for link {servo.link!r} is {model.name}; connect the right servo, or fix the "
            "config's servos list")
    bus = probe_bus(port, found.protocol, found.baudrate, retries=3)
    sid = found.id
    bus.write(sid, model.item("Torque Enable"), 0, "a write of Torque Enable")
    if sid != servo.id:
        bus.write(sid, model.item("ID"), servo.id, "a write of ID")
        sid = servo.id
    if found.baudrate != baudrate:
        try:
            bus.write(sid, model.item("Baud Rate"), baud_register(model, baudrate),
                      "a write of Baud Rate")
        except CommError:
            pass  # the status may come back at the new rate, or not at all; verified below
    verify = probe_bus(port, protocol, baudrate, retries=3)
    try:
        ping = verify.ping(servo.id)
    except CommError:
        raise CommError(f"after setup, ID {servo.id} does not answer at {baudrate} baud; "
                        "power-cycle the servo and run setup again") from None
    if ping.model_number != model.number:
        raise HardwareError(f"after setup, ID {servo.id} answers as "
                            f"{ping.model_name}, not {model.name}")
    return SetupStep(servo.link, found, servo.id, baudrate)


def verify_arm(port: PortHandler, servos, protocol: float, baudrate: int) -> list[str]:
    """With every servo connected: one line per servo that is missing, twice there, or another
    model at the configured baud rate (empty: the arm is set up)."""
    bus = probe_bus(port, protocol, baudrate, retries=3)
    problems = []
    for servo in servos:
        try:
            ping = bus.ping(servo.id)
        except CommError:
            problems.append(f"ID {servo.id} (link {servo.link!r}) does not answer at {baudrate} "
                            "baud")
            continue
        if ping.model_number != servo.model.number:
            problems.append(f"ID {servo.id} (link {servo.link!r}) is "
                            f"{ping.model_name}, not {servo.model.name}")
        elif answers(bus, servo.id) > 1:
            problems.append(f"ID {servo.id} (link {servo.link!r}) answers more than once: two "
                            "servos share it")
    return problems


def run_setup(port: PortHandler, config, ask: Callable[[str], str], say: Callable[[str], None],
              plug: Callable[[int | None], None] | None = None,
              bauds: dict[float, Sequence[int]] | None = None) -> list[SetupStep]:
    """The whole procedure over the config's servos (module docstring). ``plug(i)`` is told
    which servo the user connects (None: all of them): the simulated bench uses it."""
    servos, bus = config.servos, config.bus
    n = len(servos)
    say(f"Setting up {n} servos of {config.name}: each gets its ID and {bus.baudrate} baud, "
        f"Protocol {bus.protocol:.1f}; one servo on the bus at a time.")
    steps = []
    for i, servo in enumerate(servos):
        _answer(ask, f"Connect only servo {i + 1} of {n} ({servo.model.name}, link "
                     f"{servo.link!r}, to become ID {servo.id}) and press Enter. ")
        if plug is not None:
            plug(i)
        step = setup_servo(port, servo, bus.protocol, bus.baudrate, bauds)
        say(f"  servo {i + 1} ({servo.link}): {step.describe()}")
        steps.append(step)
    _answer(ask, "Connect all servos in their chain and press Enter. ")
    if plug is not None:
        plug(None)
    problems = verify_arm(port, servos, bus.protocol, bus.baudrate)
    if problems:
        raise HardwareError("after setup, " + "; ".join(problems) + "; check the chain's "
                            "cables, or run setup again for those servos")
    say(f"All {n} servos answer at {bus.baudrate} baud as IDs "
        f"{', '.join(str(s.id) for s in servos)}. Next: `armctl calibrate`.")
    return steps

