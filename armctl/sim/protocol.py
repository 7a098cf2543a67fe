"""Protocol 2.0 framing for the simulated servos: CRC-16, byte stuffing, packets in and out.

Source: ROBOTIS e-manual, "DYNAMIXEL Protocol 2.0" (Instruction Packet, Status Packet,
Packet Process) and "CRC Calculation" (CRC-16, polynomial 0x8005, initial value 0, no
reflection). Reception follows the e-manual's order: find the header FF FF FD (a stuffed
FF FF FD FD is not a header), take ``Length`` bytes, check the CRC over the bytes as received
(stuffing included), then remove the stuffing. Transmission stuffs first, then sets the length
and the CRC, so status packets the simulator emits are stuffed exactly as a servo's are.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

HEADER = bytes((0xFF, 0xFF, 0xFD, 0x00))
BROADCAST_ID = 0xFE
MAX_ID = 0xFC
MAX_PACKET_LENGTH = 1024  # the SDK's RX/TX buffer size; a longer Length field is garbage


class Instruction(IntEnum):
    """Instruction codes (e-manual Protocol 2.0, "Instruction")."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    BACKUP = 0x20  # Control Table Backup
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93
    FAST_BULK_READ = 0x9A


class ErrorCode(IntEnum):
    """Status packet error numbers (bits 0-6 of the Error field); bit 7 is the alert flag."""

    NONE = 0x00
    RESULT_FAIL = 0x01
    INSTRUCTION = 0x02
    CRC = 0x03
    DATA_RANGE = 0x04
    DATA_LENGTH = 0x05
    DATA_LIMIT = 0x06
    ACCESS = 0x07


ALERT_BIT = 0x80


def _crc_table(poly: int = 0x8005) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ poly) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """The e-manual's CRC-16 (poly 0x8005, MSB first, init 0) over ``data``, continuing ``crc``."""
    for byte in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc


def stuff(payload: bytes | bytearray) -> bytes:
    """Insert an extra FD after every FF FF FD in ``payload`` (instruction/error + parameters)."""
    out = bytearray()
    for byte in payload:
        out.append(byte)
        if byte == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            # out[-3:] is a fresh FF FF FD (a stuffed FD never follows FF FF in `out`).
            out.append(0xFD)
    return bytes(out)


def unstuff(payload: bytes | bytearray) -> bytes:
    """Remove the FD added after each FF FF FD (the inverse of `stuff`)."""
    out = bytearray()
    i = 0
    n = len(payload)
    while i < n:
        byte = payload[i]
        out.append(byte)
        if (
            byte == 0xFD
            and len(out) >= 3
            and out[-3] == 0xFF
            and out[-2] == 0xFF
            and i + 1 < n
            and payload[i + 1] == 0xFD
        ):
            i += 1  # skip the stuffing byte
        i += 1
    return bytes(out)


def build_packet(packet_id: int, body: bytes | bytearray) -> bytes:
    """A whole packet: header, ID, stuffed ``body`` (instruction[/error] + params), length, CRC."""
    stuffed = stuff(body)
    length = len(stuffed) + 2
    head = HEADER + bytes((packet_id, length & 0xFF, length >> 8))
    crc = crc16(stuffed, crc16(head))
    return head + stuffed + bytes((crc & 0xFF, crc >> 8))


def build_instruction(packet_id: int, instruction: int, params: bytes | bytearray = b"") -> bytes:
    """An instruction packet, properly stuffed (what a correct host sends)."""
    return build_packet(packet_id, bytes((instruction,)) + bytes(params))


def build_status(packet_id: int, error: int, params: bytes | bytearray = b"") -> bytes:
    """A status packet (instruction 0x55), stuffed as a servo sends it."""
    return build_packet(packet_id, bytes((Instruction.STATUS, error)) + bytes(params))


@dataclass(frozen=True)
class Packet:
    """One received packet, stuffing removed. ``crc_ok`` False: the e-manual's CRC Error case."""

    packet_id: int
    instruction: int
    params: bytes
    crc_ok: bool
    wire_length: int  # bytes on the wire, header to CRC


class PacketReceiver:
    """Incremental receiver: feed bytes as they arrive, get whole packets out.

    A partial packet is dropped when the next bytes arrive more than ``gap_s`` later (a real
    servo's parser also restarts after a silent line), so one truncated packet cannot swallow the
    next one.
    """

    def __init__(self, gap_s: float = 0.005) -> None:
        self._buffer = bytearray()
        self._last_byte_time: float | None = None
        self._gap_s = gap_s

    def reset(self) -> None:
        self._buffer.clear()

    def feed(self, data: bytes | bytearray, now: float = 0.0) -> list[Packet]:
        if (
            self._buffer
            and self._last_byte_time is not None
            and now - self._last_byte_time > self._gap_s
        ):
            self._buffer.clear()
        self._last_byte_time = now
        self._buffer.extend(data)
        packets: list[Packet] = []
        while True:
            packet = self._next_packet()
            if packet is None:
                return packets
            packets.append(packet)

    def _next_packet(self) -> Packet | None:
        buf = self._buffer
        while True:
            start = _find_header(buf)
            if start < 0:
                # keep a possible partial header at the end
                keep = 0
                for k in (3, 2, 1):
                    if len(buf) >= k and bytes(buf[-k:]) == HEADER[:k]:
                        keep = k
                        break
                del buf[: len(buf) - keep]
                return None
            if start:
                del buf[:start]
            if len(buf) < 7:
                return None
            length = buf[5] | (buf[6] << 8)
            if length < 3 or length > MAX_PACKET_LENGTH or buf[4] in (0xFD, 0xFF):
                del buf[:3]  # not a valid packet start; look for the next header
                continue
            total = 7 + length
            if len(buf) < total:
                return None
            raw = bytes(buf[:total])
            del buf[:total]
            received_crc = raw[-2] | (raw[-1] << 8)
            crc_ok = crc16(raw[:-2]) == received_crc
            body = unstuff(raw[7:-2])
            return Packet(
                packet_id=raw[4],
                instruction=body[0] if body else -1,
                params=body[1:],
                crc_ok=crc_ok,
                wire_length=total,
            )


def _find_header(buf: bytearray) -> int:
    """Index of the first FF FF FD 00 that is a header (FF FF FD FD is stuffing), or -1."""
    i = buf.find(HEADER)
    return i


def split_packets(data: bytes) -> list[bytes]:
    """Split a byte stream of whole status packets into packets (for tests and tools)."""
    out = []
    i = 0
    while i + 7 <= len(data):
        if data[i : i + 4] != HEADER:
            i += 1
            continue
        length = data[i + 5] | (data[i + 6] << 8)
        out.append(bytes(data[i : i + 7 + length]))
        i += 7 + length
    return out
