"""Protocol 1.0 framing for the simulated servos: checksum, packets in and out, error bits.

Source: ROBOTIS e-manual, "DYNAMIXEL Protocol 1.0" (Instruction Packet, Status Packet, Error,
Instruction Details). A packet is FF FF ID LENGTH INSTRUCTION|ERROR PARAMS... CHECKSUM, where
LENGTH = parameters + 2 and CHECKSUM = ~(ID + LENGTH + INSTRUCTION + PARAMS) & 0xFF. There is
no byte stuffing; the receiver resynchronises on the next FF FF whose ID is not FF.

The servo model answers with Protocol 2.0 error numbers (`armctl.sim.protocol.ErrorCode`);
`protocol1_error_byte` turns one into the Error byte's bits, together with the servo's present
conditions (input voltage, overheating, overload: the same bit positions as the X series'
Hardware Error Status, so one servo model serves both framings).
"""

from __future__ import annotations

from enum import IntEnum

from armctl.servo_models import PROTOCOL1_ERROR_BITS
from armctl.sim.protocol import ErrorCode, Packet, PacketReceiver

HEADER = bytes((0xFF, 0xFF))
BROADCAST_ID = 0xFE
MAX_ID = 0xFD


class Instruction1(IntEnum):
    """Instruction codes (e-manual Protocol 1.0, "Instruction"; BULK READ: MX series only)."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    RESET = 0x06
    SYNC_WRITE = 0x83
    BULK_READ = 0x92


# The error number the servo model answers -> the Protocol 1.0 Error bit that reports it.
_ERROR_BITS = {
    ErrorCode.NONE: 0,
    ErrorCode.RESULT_FAIL: PROTOCOL1_ERROR_BITS["range"],
    ErrorCode.INSTRUCTION: PROTOCOL1_ERROR_BITS["instruction"],
    ErrorCode.CRC: PROTOCOL1_ERROR_BITS["checksum"],
    ErrorCode.DATA_RANGE: PROTOCOL1_ERROR_BITS["range"],
    ErrorCode.DATA_LENGTH: PROTOCOL1_ERROR_BITS["range"],
    ErrorCode.DATA_LIMIT: PROTOCOL1_ERROR_BITS["angle limit"],
    ErrorCode.ACCESS: PROTOCOL1_ERROR_BITS["range"],
}
_CONDITION_MASK = (PROTOCOL1_ERROR_BITS["input voltage"] | PROTOCOL1_ERROR_BITS["overheating"]
                   | PROTOCOL1_ERROR_BITS["overload"])


def protocol1_error_byte(code: int, conditions: int = 0) -> int:
    """The Error byte for error number ``code`` with condition bits ``conditions`` set."""
    return _ERROR_BITS.get(ErrorCode(code), PROTOCOL1_ERROR_BITS["range"]) \
        | (conditions & _CONDITION_MASK)


def checksum(data: bytes | bytearray) -> int:
    """~(ID + LENGTH + INSTRUCTION/ERROR + PARAMS), lower byte (``data`` from ID to last param)."""
    return ~sum(data) & 0xFF


def build_packet(packet_id: int, body: bytes | bytearray) -> bytes:
    """A whole packet: FF FF, ID, LENGTH, ``body`` (instruction or error + params), checksum."""
    head = bytes((packet_id, len(body) + 1)) + bytes(body)
    return HEADER + head + bytes((checksum(head),))


def build_instruction(packet_id: int, instruction: int, params: bytes | bytearray = b"") -> bytes:
    return build_packet(packet_id, bytes((instruction,)) + bytes(params))


def build_status(packet_id: int, error: int, params: bytes | bytearray = b"") -> bytes:
    return build_packet(packet_id, bytes((error,)) + bytes(params))


class PacketReceiver1(PacketReceiver):
    """`protocol.PacketReceiver` (feed bytes, get whole `Packet`s, a partial packet dropped after
    a silent gap) for Protocol 1.0 packets; ``crc_ok`` is the checksum check."""

    def _next_packet(self) -> Packet | None:
        buf = self._buffer
        while True:
            start = buf.find(HEADER)
            if start < 0:
                del buf[: len(buf) - (1 if buf[-1:] == b"\xff" else 0)]
                return None
            del buf[:start]
            if len(buf) < 4:
                return None
            if buf[2] == 0xFF or buf[3] < 2:  # FF FF FF: the header starts one byte later
                del buf[:1]
                continue
            total = 4 + buf[3]
            if len(buf) < total:
                return None
            raw = bytes(buf[:total])
            del buf[:total]
            return Packet(
                packet_id=raw[2],
                instruction=raw[4],
                params=raw[5:-1],
                crc_ok=checksum(raw[2:-1]) == raw[-1],
                wire_length=total,
            )


def split_packets(data: bytes) -> list[bytes]:
    """Split a byte stream of whole Protocol 1.0 packets (for tests and tools)."""
    out = []
    i = 0
    while i + 4 <= len(data):
        if data[i : i + 2] != HEADER or data[i + 2] == 0xFF:
            i += 1
            continue
        total = 4 + data[i + 3]
        out.append(bytes(data[i : i + total]))
        i += total
    return out
