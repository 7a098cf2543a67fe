"""Finding servos whose baud rate, protocol or ID is not known yet: what `armctl setup` and
`armctl doctor` share.

Why: a new servo answers at its factory baud rate as ID 1, and a servo set up for another arm
answers wherever it was left; neither is where the config says. Both commands therefore probe
every standard baud rate of each protocol the configured model may speak (an MX servo runs
Protocol 1.0 or 2.0 firmware), with no retries (a missing servo is the common case here, so
each probe costs one status timeout, not four), and count the statuses a PING gets: two servos
sharing an ID answer together, which on a real bus garbles both (a corrupt status) and on the
simulated bus gives two.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from dynamixel_sdk import COMM_RX_CORRUPT, COMM_SUCCESS, INST_PING, PortHandler

from armctl.errors import CommError, HardwareError, InputError
from armctl.hal.bus import Bus, PingResult, _model_or_none, lost_port
from armctl.hal.protocol1 import PROTOCOL as PROTOCOL1
from armctl.hal.protocol1 import make_bus
from armctl.servo_models import ServoModel, known_models

# The baud rates a servo is likely to be found at, most likely first: the factory rates
# (57600 for X and MX, 1 Mbaud for AX), then the rest of each family's Baud Rate register
# values that a USB adapter and dynamixel-sdk's PortHandler can set (e-manual "Baud Rate").
STANDARD_BAUDS: dict[float, tuple[int, ...]] = {
    2.0: (57_600, 1_000_000, 115_200, 9_600, 2_000_000, 3_000_000, 4_000_000),
    PROTOCOL1: (1_000_000, 57_600, 115_200, 500_000, 19_200, 9_600, 2_500_000, 3_000_000),
}
_STATUS_LENGTH = {2.0: 14, PROTOCOL1: 6}  # a PING's status packet, bytes


@dataclass(frozen=True)
class Found:
    """A servo that answered: where (baud, protocol) and what (its ping)."""

    baudrate: int
    protocol: float
    ping: PingResult

    @property
    def id(self) -> int:
        return self.ping.id

    def describe(self) -> str:
        return (f"ID {self.ping.id} ({self.ping.model_name}, firmware {self.ping.firmware}) at "
                f"{self.baudrate} baud, Protocol {self.protocol:.1f}")


def protocols_for(model: ServoModel) -> tuple[float, ...]:
    """The model's own protocol first, then the other one if the same servo has a table for
    it too (MX-28 and MX-28-P1: one servo, two firmwares)."""
    base = model.name.removesuffix("-P1")
    other = {m.protocol for m in known_models() if m.name.removesuffix("-P1") == base}
    return (model.protocol,) + tuple(sorted(other - {model.protocol}, reverse=True))


def probe_bus(port: PortHandler, protocol: float, baudrate: int, retries: int = 0) -> Bus:
    """A bus of ``protocol`` at ``baudrate`` on ``port`` (no retries unless asked: probing
    looks for servos that are mostly not there)."""
    if not port.setBaudRate(baudrate):
        raise InputError(f"baud rate {baudrate} is not one this port supports")
    return make_bus(protocol, port, retries=retries)


class Collision(HardwareError):
    """The answers at one baud rate garbled each other twice in a row: servos share an ID."""

    def __init__(self, baudrate: int, protocol: float) -> None:
        super().__init__(f"more than one servo answers at {baudrate} baud, Protocol "
                         f"{protocol:.1f} (their answers collide: they share an ID)")
        self.baudrate = baudrate
        self.protocol = protocol


def scan(port: PortHandler, protocol: float, baudrate: int,
         ids: Iterable[int] | None = None) -> list[Found]:
    """Every servo answering at ``baudrate`` in ``protocol``: one PING per ID in 1.0; in 2.0 a
    broadcast ping, whose answers come in ID order, so servos sharing an ID answer at once and
    garble each other (`Collision` when that happens twice: once may be noise)."""
    bus = probe_bus(port, protocol, baudrate)
    if protocol == PROTOCOL1 or ids is not None:
        return [Found(baudrate, protocol, ping) for ping in bus.scan(ids)]
    for _ in range(2):
        port.is_using = False
        try:
            data, result = bus.ph.broadcastPing(port)
        except OSError as exc:
            raise lost_port(port, exc) from None
        if result != COMM_RX_CORRUPT:
            return [Found(baudrate, protocol, PingResult(i, number, firmware,
                                                         _model_or_none(number)))
                    for i, (number, firmware) in sorted(data.items())]
    raise Collision(baudrate, protocol)


def scan_everywhere(port: PortHandler, protocols: Sequence[float],
                    bauds: dict[float, Sequence[int]] | None = None) -> list[Found]:
    """`scan` at every standard baud rate of each protocol, in that order."""
    bauds = bauds or STANDARD_BAUDS
    found: list[Found] = []
    for protocol in protocols:
        for baud in bauds[protocol]:
            found += scan(port, protocol, baud)
    return found


def answers(bus: Bus, dxl_id: int) -> int:
    """How many servos answer a PING to ``dxl_id``: the statuses until the bus goes quiet, a
    corrupt one counting as two (colliding answers garble each other on a real bus). More than
    one must be seen twice in a row: one noisy status is not a second servo."""
    count = _answers_once(bus, dxl_id)
    return count if count <= 1 else min(count, _answers_once(bus, dxl_id))


def _answers_once(bus: Bus, dxl_id: int) -> int:
    protocol = getattr(bus, "protocol", 2.0)
    if protocol == PROTOCOL1:
        packet = [0] * 6
        packet[2], packet[3], packet[4] = dxl_id, 2, INST_PING
    else:
        packet = [0] * 10
        packet[4], packet[5], packet[6], packet[7] = dxl_id, 3, 0, INST_PING
    port = bus.port
    port.is_using = False
    try:
        result = bus.ph.txPacket(port, packet)
        if result != COMM_SUCCESS:
            raise CommError(f"a ping of ID {dxl_id} could not be sent on {port.getPortName()}")
        count = 0
        while True:
            port.setPacketTimeout(_STATUS_LENGTH[protocol])
            # Protocol 2.0's rxPacket takes the fast sync/bulk read flag, 1.0's does not
            _, result = (bus.ph.rxPacket(port) if protocol == PROTOCOL1
                         else bus.ph.rxPacket(port, False))
            if result == COMM_SUCCESS:
                count += 1
            elif result == COMM_RX_CORRUPT:
                count += 2
            else:
                return count
    except OSError as exc:
        raise lost_port(port, exc) from None
    finally:
        port.is_using = False
