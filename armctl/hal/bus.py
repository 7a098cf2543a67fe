"""The Dynamixel bus: registers and ticks over dynamixel_sdk Protocol 2.0, with bounded retries.

Why: the SDK returns a result code and an error byte from every call and leaves the policy to the
caller. Here the policy is one place: a lost or corrupt status (a timeout, a CRC mismatch) is
retried a bounded number of times, then a CommError names the servo; a status whose error byte
carries the alert bit (0x80, e-manual Protocol 2.0 "Status Packet") makes the bus read Hardware
Error Status (70) and raise a HardwareError with the decoded names; any other error number
(e-manual: result fail, instruction, CRC, data range, data length, data limit, access) is a
HardwareError naming what was refused. Registers are named as in the SDK's control tables and
their addresses come from `armctl.servo_models`, never typed here.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TypeVar

from dynamixel_sdk import (
    BROADCAST_ID,
    COMM_NOT_AVAILABLE,
    COMM_PORT_BUSY,
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    INST_PING,
    GroupSyncRead,
    GroupSyncWrite,
    PortHandler,
    Protocol2PacketHandler,
)

from armctl.errors import CommError, ConfigError, HardwareError
from armctl.hal.stuffing import packet_handler
from armctl.servo_models import ControlItem, ServoModel, model_by_number

ALERT_BIT = 0x80
# Fast sync reads lost in a row (each recovered by reading the servos one by one) after which a
# reader keeps to the plain sync read: at 5 % status loss five in a row come once in 3.2 M reads.
FAST_GIVE_UP = 5
log = logging.getLogger(__name__)

# Hardware Error Status (70) bits, X-series e-manual "Hardware Error Status (70)".
HARDWARE_ERROR_BITS: tuple[tuple[int, str], ...] = (
    (0x01, "input voltage"),
    (0x04, "overheating"),
    (0x08, "motor encoder"),
    (0x10, "electrical shock"),
    (0x20, "overload"),
)

# Status error numbers (bits 0..6), e-manual Protocol 2.0 "Status Packet" / "Error".
STATUS_ERRORS: Mapping[int, str] = {
    1: "result fail (the servo could not process the instruction)",
    2: "instruction error (unknown instruction, or ACTION without REG WRITE)",
    3: "CRC error",
    4: "data range error (value outside the register's range)",
    5: "data length error",
    6: "data limit error (value outside the servo's limits)",
    7: "access error (read-only register, or EEPROM written with torque on)",
}

# Hardware Error Status for a servo whose model the bus was not told (X series address, e-manual);
# servos of a JointArm use their model's own table.
HARDWARE_ERROR_STATUS = ControlItem(70, 1)
T = TypeVar("T")


def decode_hardware_error(value: int) -> tuple[str, ...]:
    """Hardware Error Status (70) -> names, e.g. 0x24 -> ("overheating", "overload")."""
    names = tuple(name for bit, name in HARDWARE_ERROR_BITS if value & bit)
    unknown = value & ~sum(bit for bit, _ in HARDWARE_ERROR_BITS) & 0xFF
    return names + ((f"unknown bits 0x{unknown:02X}",) if unknown else ())


def sdk_result(ph: Protocol2PacketHandler, result: int) -> str:
    """The SDK's text for a result code, without its "[TxRxResult] " prefix and final "!"."""
    text = ph.getTxRxResult(result).removeprefix("[TxRxResult]").strip().rstrip("!")
    return text[:1].lower() + text[1:] if text else f"result {result}"


def to_signed(value: int, size: int) -> int:
    """Registers arrive unsigned; Present Position/Load/Velocity are two's complement."""
    bits = 8 * size
    value &= (1 << bits) - 1
    return value - (1 << bits) if value >> (bits - 1) else value


def decode(data: Sequence[int], offset: int, size: int, signed: bool = False) -> int:
    """The little-endian register of ``size`` bytes at ``offset`` in ``data``."""
    value = sum(b << (8 * i) for i, b in enumerate(data[offset: offset + size]))
    return to_signed(value, size) if signed else value


def to_bytes(value: int, size: int) -> list[int]:
    """Little-endian bytes of a register value (negative values as two's complement)."""
    value &= (1 << (8 * size)) - 1
    return [(value >> (8 * i)) & 0xFF for i in range(size)]


@dataclass(frozen=True)
class PingResult:
    """A servo that answered: its ID, model number (and name if the SDK knows it), firmware."""

    id: int
    model_number: int
    firmware: int | None
    model: ServoModel | None

    @property
    def model_name(self) -> str:
        return self.model.name if self.model is not None else f"unknown ({self.model_number})"


def _model_or_none(number: int) -> ServoModel | None:
    try:
        return model_by_number(number)
    except ConfigError:  # an unknown model is still a servo that answered
        return None


try:  # pyserial's flush/drain call termios directly, whose error is no OSError
    from termios import error as _TermiosError

    _PORT_ERRORS: tuple[type[BaseException], ...] = (OSError, _TermiosError)
except ImportError:  # no termios (Windows)
    _PORT_ERRORS = (OSError,)


@contextmanager
def port_guard(port: PortHandler) -> Iterator[None]:
    """A serial port that vanishes (USB cable pulled) raises OSError/SerialException, or from a
    flush termios.error, from inside the SDK; turn that into the one-line CommError the CLI
    reports with exit code 1."""
    try:
        yield
    except _PORT_ERRORS as exc:
        raise lost_port(port, exc) from None


def lost_port(port: PortHandler, exc: BaseException) -> CommError:
    """`port_guard`'s error, for the per-cycle paths that catch inline (a generator-based
    context manager costs ~1 µs a use, twice a cycle)."""
    port.is_using = False
    return CommError(f"lost the port {port.getPortName()} ({exc}); check the USB cable and "
                     "the adapter's power")


def exchange(port: PortHandler, call: Callable[[], int]) -> int:
    """One group exchange of the cycle (``txRxPacket``/``txPacket``) on a port free for it; a
    vanished port is `lost_port`'s CommError. A plain call, not `port_guard`: a generator-based
    context manager costs ~1 µs a use, twice a cycle."""
    port.is_using = False  # an aborted exchange leaves the SDK's flag set
    try:
        return call()
    except _PORT_ERRORS as exc:
        raise lost_port(port, exc) from None


class _SyncRead(GroupSyncRead):
    """The SDK's GroupSyncRead, keeping what its rxPacket throws away: each status's error byte
    (so a hardware alert is seen on the cycle it happens) and which ID failed to answer."""

    def __init__(self, port: PortHandler, ph: Protocol2PacketHandler, start_address: int,
                 data_length: int) -> None:
        super().__init__(port, ph, start_address, data_length)
        self.errors: dict[int, int] = {}
        self.failed_id: int | None = None

    def rxPacket(self) -> int:  # noqa: N802 (SDK's name)
        self.last_result = False
        self.errors = {}
        self.failed_id = None
        if not self.data_dict:
            return COMM_NOT_AVAILABLE
        for dxl_id in self.data_dict:
            data, result, error = self.ph.readRx(self.port, dxl_id, self.data_length)
            if result != COMM_SUCCESS:
                self.failed_id = dxl_id
                return result
            self.data_dict[dxl_id] = data
            self.errors[dxl_id] = error
        self.last_result = True
        return COMM_SUCCESS

    def fastSyncReadRxPacket(self) -> int:  # noqa: N802 (SDK's name)
        """The one status of a FAST SYNC READ, read through the SDK's packet code, keeping each
        servo's error byte (the SDK's parser drops them) and, unlike it, undoing byte stuffing
        and refusing a packet that does not hold exactly the servos asked, in their order.

        e-manual Protocol 2.0 "Fast Sync Read": one status from ID 0xFE; after its instruction
        byte each servo's part is [error, ID, data, CRC], the last CRC the packet's own."""
        self.last_result = False
        self.errors = {}
        self.failed_id = None
        ids = list(self.data_dict)
        if not ids:
            return COMM_NOT_AVAILABLE
        ph = self.ph
        packet, result = ph.rxPacket(self.port, True)
        if result != COMM_SUCCESS:
            return result
        packet = ph.removeStuffing(packet)
        size = self.data_length
        stride = size + 4
        if packet[4] != BROADCAST_ID or len(packet) != 8 + stride * len(ids):
            return COMM_RX_CORRUPT
        for k, dxl_id in enumerate(ids):
            at = 8 + k * stride
            if packet[at + 1] != dxl_id:
                return COMM_RX_CORRUPT
        for k, dxl_id in enumerate(ids):
            at = 8 + k * stride
            self.errors[dxl_id] = packet[at]
            self.data_dict[dxl_id] = packet[at + 2: at + 2 + size]
        self.last_result = True
        return COMM_SUCCESS


class Bus:
    """One Protocol 2.0 bus on an open PortHandler.

    ``labels``: ID -> a human name for messages ("joint 'fore'"); ``models``: ID -> its model,
    for registers whose address differs between families; ``retries``: extra attempts after a
    lost or corrupt status (0 = fail on the first loss).
    """

    def __init__(
        self,
        port: PortHandler,
        *,
        retries: int = 3,
        handler: Protocol2PacketHandler | None = None,
        labels: Mapping[int, str] | None = None,
        models: Mapping[int, ServoModel] | None = None,
    ) -> None:
        self.port = port
        self.ph = handler if handler is not None else packet_handler()
        self.retries = retries
        self.labels = dict(labels or {})
        self.models = dict(models or {})
        self.retried = 0  # statuses lost and recovered by a retry, for diagnostics

    # ---- policy -------------------------------------------------------------------------

    def name(self, dxl_id: int) -> str:
        label = self.labels.get(dxl_id)
        return f"servo ID {dxl_id} ({label})" if label else f"servo ID {dxl_id}"

    def _comm_error(self, dxl_id: int, what: str, result: int, tries: int) -> CommError:
        reason = "no status" if result == COMM_RX_TIMEOUT else (
            "corrupt status" if result == COMM_RX_CORRUPT else sdk_result(self.ph, result))
        return CommError(
            f"{self.name(dxl_id)} did not answer {what} after {tries} tries ({reason}); check its "
            f"cable and power, and that it runs at {self.port.getBaudRate()} baud"
        )

    def _attempt(self, dxl_id: int, what: str, call: Callable[[], tuple[T, int, int]]) -> tuple[
            T, int]:
        """Run ``call`` (returning value, result, error) with retries; returns value, error."""
        result = COMM_SUCCESS
        for attempt in range(self.retries + 1):
            if result == COMM_PORT_BUSY or attempt:
                self.port.is_using = False  # an aborted exchange leaves the SDK's flag set
            with port_guard(self.port):
                value, result, error = call()
            if result == COMM_SUCCESS:
                self.retried += attempt
                return value, error
        raise self._comm_error(dxl_id, what, result, self.retries + 1)

    def check_error(self, dxl_id: int, error: int, what: str) -> None:
        """Raise for a status error byte: the alert bit (decoded) or an error number."""
        if error & ALERT_BIT:
            names = self.hardware_errors(dxl_id)
            raise HardwareError(
                f"{self.name(dxl_id)} reports a hardware error: {', '.join(names) or 'unknown'}; "
                "it has turned its torque off - remove the cause, then reboot it "
                "(`armctl scan --reboot ID`) or power-cycle"
            )
        number = error & 0x7F
        if number:
            text = STATUS_ERRORS.get(number, f"error number {number}")
            raise HardwareError(f"{self.name(dxl_id)} refused {what}: {text}")

    def hardware_errors(self, dxl_id: int) -> tuple[str, ...]:
        """Read Hardware Error Status (70) and decode it (no alert check: it would recurse)."""
        model = self.models.get(dxl_id)
        item = HARDWARE_ERROR_STATUS
        if model is not None and model.has_item("Hardware Error Status"):
            item = model.item("Hardware Error Status")
        value = self.read(dxl_id, item, "a read of Hardware Error Status", check=False)
        return decode_hardware_error(value)

    # ---- single registers ---------------------------------------------------------------

    def read(self, dxl_id: int, item: ControlItem, what: str = "a read", *, signed: bool = False,
             check: bool = True) -> int:
        data = self.read_bytes(dxl_id, item.address, item.size, what, check=check)
        return decode(data, 0, item.size, signed)

    def read_bytes(self, dxl_id: int, address: int, length: int, what: str = "a read", *,
                   check: bool = True) -> list[int]:
        """``length`` bytes from ``address`` in one READ: several registers in one round trip
        (a gap between registers reads as whatever the servo holds there)."""
        data, error = self._attempt(
            dxl_id, what, lambda: self.ph.readTxRx(self.port, dxl_id, address, length))
        if check:
            self.check_error(dxl_id, error, what)
        return list(data)

    def write(self, dxl_id: int, item: ControlItem, value: int, what: str = "a write") -> None:
        data = to_bytes(int(value), item.size)
        _, error = self._attempt(
            dxl_id, what,
            lambda: (None, *self.ph.writeTxRx(self.port, dxl_id, item.address, item.size, data)))
        self.check_error(dxl_id, error, what)

    # ---- discovery ----------------------------------------------------------------------

    def ping(self, dxl_id: int) -> PingResult:
        """PING one servo. Its status carries model number and firmware version (e-manual
        Protocol 2.0 "Ping"); the SDK's ``ping`` keeps only the model number, so the packet goes
        through the SDK's ``txRxPacket`` here and both are read from the one status."""
        def exchange() -> tuple[tuple[int, int], int, int]:
            packet = [0] * 10
            packet[4], packet[5], packet[6], packet[7] = dxl_id, 3, 0, INST_PING
            rx, result, error = self.ph.txRxPacket(self.port, packet)
            if result != COMM_SUCCESS:
                return (0, 0), result, error
            return (rx[9] | (rx[10] << 8), rx[11]), result, error

        (number, firmware), _ = self._attempt(dxl_id, "a ping", exchange)
        return PingResult(dxl_id, number, firmware, _model_or_none(number))

    def scan(self, ids: Iterable[int] | None = None, *,
             expected: Iterable[int] = ()) -> tuple[PingResult, ...]:
        """Every servo that answers, sorted by ID.

        With ``ids`` each is pinged in turn (fast when the IDs are known); without, a broadcast
        ping (e-manual: every servo answers in ID order, carrying model number and firmware),
        repeated up to ``retries`` more times while a servo of ``expected`` is missing (a lost
        status must not hide a servo), and each one still missing is pinged on its own.
        """
        if ids is not None:
            found = []
            for dxl_id in ids:
                try:
                    found.append(self.ping(dxl_id))
                except CommError:
                    continue
            return tuple(found)
        wanted = set(expected)
        seen: dict[int, tuple[int, int]] = {}
        for _ in range(self.retries + 1):
            self.port.is_using = False
            with port_guard(self.port):
                data, result = self.ph.broadcastPing(self.port)
            if result not in (COMM_SUCCESS, COMM_RX_TIMEOUT) and not data and not seen:
                raise CommError(f"broadcast ping failed ({sdk_result(self.ph, result)}); check "
                                f"the port {self.port.getPortName()} and the cabling")
            seen.update(data)
            if wanted <= seen.keys():
                break
        out = {i: PingResult(i, number, firmware, _model_or_none(number))
               for i, (number, firmware) in seen.items()}
        for dxl_id in sorted(wanted - seen.keys()):
            try:
                out[dxl_id] = self.ping(dxl_id)
            except CommError:
                continue
        return tuple(out[i] for i in sorted(out))

    def reboot(self, dxl_id: int) -> None:
        """REBOOT (e-manual: clears the hardware error and turns torque off; EEPROM is kept)."""
        _, error = self._attempt(dxl_id, "a reboot",
                                 lambda: (None, *self.ph.reboot(self.port, dxl_id)))
        self.check_error(dxl_id, error & 0x7F, "a reboot")

    # ---- groups -------------------------------------------------------------------------

    def sync_reader(self, item: ControlItem, ids: Sequence[int], *,
                    fast: bool = False) -> SyncReader:
        return SyncReader(self, item, ids, fast=fast)

    def sync_writer(self, item: ControlItem, ids: Sequence[int]) -> SyncWriter:
        return SyncWriter(self, item, ids)


class SyncReader:
    """One GroupSyncRead of one register range from a fixed set of servos; with ``fast``, a
    FAST SYNC READ (`fast_answers` tells whether the servos speak it)."""

    def __init__(self, bus: Bus, item: ControlItem, ids: Sequence[int], *,
                 fast: bool = False) -> None:
        self.bus = bus
        self.item = item
        self.ids = tuple(ids)
        self.fast = fast
        self.group = _SyncRead(bus.port, bus.ph, item.address, item.size)
        for dxl_id in self.ids:
            self.group.addParam(dxl_id)
        self._tx = self.group.fastSyncReadTxPacket if fast else self.group.txPacket
        self._rx = self.group.fastSyncReadRxPacket if fast else self.group.rxPacket
        self._sent: int | None = None  # the result of a `send` whose statuses are not read yet
        self._fast_lost = 0  # fast reads lost in a row, each recovered servo by servo

    def _plain_from_now(self, what: str) -> None:
        """Give up on FAST SYNC READ for this reader: every servo answers on its own, but their
        one shared status keeps failing (a fast read's servos hand the line over mid-packet,
        which a marginal bus or adapter may not carry), and each loss costs a status timeout
        and a read of every servo."""
        self.fast = False
        self._tx, self._rx = self.group.txPacket, self.group.rxPacket
        log.warning("%s: the fast sync read's status was lost %d times in a row, each servo "
                    "answering on its own; reading with the plain sync read from now on "
                    "(bus.fast_sync_read: false skips the fast one)", what, FAST_GIVE_UP)

    def fast_answers(self, clock_sleep: Callable[[float], None]) -> bool:
        """Whether one FAST SYNC READ gets every servo's part back, nothing retried. A servo
        whose firmware predates it answers with an instruction error, or not at all, so after
        a failure the statuses that may still come are waited out (``clock_sleep``, on the
        arm's clock) and discarded before anything else uses the bus."""
        port = self.bus.port
        if self._statuses(exchange(port, self.group.fastSyncReadTxPacket),
                          self.group.fastSyncReadRxPacket) == COMM_SUCCESS:
            return True
        clock_sleep(port.packet_timeout / 1000.0)
        port.clearPort()
        return False

    def _statuses(self, sent: int, rx: Callable[[], int]) -> int:
        """``rx``'s result reading the statuses of an instruction sent with result ``sent``
        (``sent`` itself when it did not go out); a vanished port is `lost_port`'s error."""
        if sent != COMM_SUCCESS:
            return sent
        try:
            return rx()
        except _PORT_ERRORS as exc:
            raise lost_port(self.bus.port, exc) from None

    def send(self) -> None:
        """The sync read instruction alone; `receive` (or `raw`) reads the statuses.

        Why split: the statuses take most of a cycle's wire time (at 1 Mbaud 450 µs for three
        servos), and the host's work for the cycle's goal needs none of them (the IK steps from
        the command), so the controller computes it while they travel. Nothing else may use the
        bus in between: the next exchange would read these statuses as its own."""
        self._sent = exchange(self.bus.port, self._tx)

    def _collect(self, what: str, check: bool) -> _SyncRead:
        """The statuses of the last `send`; alerts raise unless ``check`` is off.

        A lost or corrupt status costs only what is missing: the servos before it answered and
        are kept; it and the ones after it (the SDK's reader consumed their statuses while it
        waited for the lost one) are read again one by one, each with its own ``retries``. So
        retries count per servo per cycle, and the servo named by the error is the one that
        really stopped answering, not whichever status happened to be lost first. A fast read's
        one status holds every servo's part: when it is lost or corrupt, all are read again."""
        group = self.group
        result, self._sent = self._sent, None
        if result is None:  # `raw`/`read`/`receive` without a `send`: the whole exchange
            result = exchange(self.bus.port, self._tx)
        went_out = result == COMM_SUCCESS
        result = self._statuses(result, self._rx)
        if result != COMM_SUCCESS:
            failed = group.failed_id if not self.fast else self.ids[0]
            if not went_out or failed is None:  # nothing went out: no status is due
                raise self.bus._comm_error(self.ids[0], what, result, 1)
            for dxl_id in self.ids[self.ids.index(failed):]:
                data, error = self.read_one(dxl_id, what)
                group.data_dict[dxl_id] = data
                group.errors[dxl_id] = error
            group.last_result = True
            if self.fast:
                self._fast_lost += 1
                if self._fast_lost >= FAST_GIVE_UP:
                    self._plain_from_now(what)
        elif self.fast:
            self._fast_lost = 0
        if check:
            errors = group.errors
            for dxl_id in self.ids:
                error = errors.get(dxl_id, 0)
                if error:  # check_error raises for any non-zero byte and ignores zero
                    self.bus.check_error(dxl_id, error, what)
        return group

    def read_one(self, dxl_id: int, what: str) -> tuple[list[int], int]:
        """This reader's register range from one servo (a plain READ, with the bus's retries):
        the seam where a protocol without sync read (Protocol 1.0) reads its presents."""
        bus = self.bus
        item = self.item
        data, error = bus._attempt(
            dxl_id, what, lambda: bus.ph.readTxRx(bus.port, dxl_id, item.address, item.size))
        bus.retried += 1
        return list(data), error

    def raw(self, what: str = "a sync read", *, check: bool = True) -> dict[int, list[int]]:
        """ID -> the register bytes (one exchange, or the statuses of a `send`); alerts raise
        unless ``check`` is off."""
        group = self._collect(what, check)
        return {dxl_id: list(group.data_dict[dxl_id]) for dxl_id in self.ids}

    def errors(self) -> dict[int, int]:
        """The status error bytes of the last successful read."""
        return dict(self.group.errors)

    def read(self, what: str = "a sync read", *, signed: bool = False) -> list[int]:
        """The register's value for each servo, in ``ids`` order: one whole exchange."""
        self.send()
        return self.receive(what, signed=signed)

    def receive(self, what: str = "a sync read", *, signed: bool = False) -> list[int]:
        """`read`'s values from the statuses of the last `send` (a whole exchange without one).
        """
        data = self._collect(what, True).data_dict
        size = self.item.size
        out = []
        for dxl_id in self.ids:
            raw = data[dxl_id]
            # int.from_bytes is `decode` in one C call when the status carried the whole register
            out.append(int.from_bytes(bytes(raw), "little", signed=signed) if len(raw) == size
                       else decode(raw, 0, size, signed))
        return out


class SyncWriter:
    """One GroupSyncWrite of one register to a fixed set of servos (no status: broadcast)."""

    def __init__(self, bus: Bus, item: ControlItem, ids: Sequence[int]) -> None:
        self.bus = bus
        self.item = item
        self.ids = tuple(ids)
        self.group = GroupSyncWrite(bus.port, bus.ph, item.address, item.size)
        for dxl_id in self.ids:
            self.group.addParam(dxl_id, to_bytes(0, item.size))

    def write(self, values: Sequence[int]) -> None:
        """Set every servo's value and send the one SYNC WRITE."""
        self.prepare(values)
        self.send()

    def prepare(self, values: Sequence[int]) -> None:
        """Set every servo's value for the next `send`. The group's parameter block is built
        here in one pass (what changeParam per ID and the SDK's makeParam would build); the
        packet still goes out through GroupSyncWrite.txPacket."""
        group = self.group
        size = self.item.size
        mask = (1 << (8 * size)) - 1
        param: list[int] = []
        for dxl_id, value in zip(self.ids, values, strict=True):
            data = list((int(value) & mask).to_bytes(size, "little"))
            group.data_dict[dxl_id] = data
            param.append(dxl_id)
            param.extend(data)
        group.param = param
        group.is_param_changed = False

    def send(self) -> None:
        """The SYNC WRITE of the values last `prepare`d."""
        result = exchange(self.bus.port, self.group.txPacket)
        if result != COMM_SUCCESS:
            raise CommError(
                f"sync write of {len(self.ids)} servos failed on {self.bus.port.getPortName()} "
                f"({sdk_result(self.bus.ph, result)}); check the port"
            )


__all__ = ["BROADCAST_ID", "Bus", "PingResult", "SyncReader", "SyncWriter",
           "decode_hardware_error", "to_signed", "to_bytes"]
