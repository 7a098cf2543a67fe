"""Protocol 1.0 instructions for a `SimChain`: the same servos behind the other framing.

Dispatch follows the e-manual's Protocol 1.0 "Instruction Details": PING, READ, WRITE, REG WRITE,
ACTION, RESET (factory reset: everything, ID and baud rate included, after the status packet),
SYNC WRITE and, on MX servos only, BULK READ (each servo answers in the order asked, after the one
before it). Addresses and lengths are one byte. Status Return Level (16): 0 answers only PING,
1 also READ, 2 everything; a broadcast packet gets no status (BULK READ excepted). A packet with
a bad checksum addressed to one servo is answered with the Checksum error bit if that servo would
answer the instruction.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from armctl.sim.protocol import ErrorCode, Packet
from armctl.sim.protocol1 import BROADCAST_ID, Instruction1

if TYPE_CHECKING:
    from armctl.sim.chain import SimChain, StatusReply
    from armctl.sim.servo import SimServo


def _unicast(packet: Packet) -> bool:
    return packet.packet_id != BROADCAST_ID


def _status(chain: SimChain, servo: SimServo, packet: Packet, error: int, sid: int,
            params: bytes = b"") -> list[StatusReply]:
    if _unicast(packet) and chain.answers(servo, packet.instruction):
        return [chain.reply(servo, error, params, servo_id=sid)]
    return []


def ping(chain: SimChain, packet: Packet, addressed, _by_id) -> list[StatusReply]:
    if not _unicast(packet):
        return []
    return [chain.reply(servo, ErrorCode.NONE) for servo in addressed]


def read(chain: SimChain, packet: Packet, addressed, _by_id) -> list[StatusReply]:
    servo = addressed[0]
    if len(packet.params) != 2:
        return _status(chain, servo, packet, ErrorCode.DATA_LENGTH, servo.id)
    error, data = servo.read(packet.params[0], packet.params[1])
    return _status(chain, servo, packet, error, servo.id, data)


def _write_like(chain: SimChain, packet: Packet, addressed, registered: bool):
    out = []
    params = packet.params
    for servo in addressed:
        sid = servo.id  # the status carries the ID the host addressed, even if it was rewritten
        answers = _unicast(packet) and chain.answers(servo, packet.instruction)  # level before
        if len(params) < 2:
            error = ErrorCode.DATA_LENGTH
        elif registered:
            error = servo.reg_write(params[0], bytes(params[1:]))
        else:
            error = servo.write(params[0], bytes(params[1:]))
        if answers:
            out.append(chain.reply(servo, error, servo_id=sid))
    return out


def write(chain: SimChain, packet: Packet, addressed, _by_id) -> list[StatusReply]:
    return _write_like(chain, packet, addressed, registered=False)


def reg_write(chain: SimChain, packet: Packet, addressed, _by_id) -> list[StatusReply]:
    return _write_like(chain, packet, addressed, registered=True)


def action(chain: SimChain, packet: Packet, addressed, _by_id) -> list[StatusReply]:
    out = []
    for servo in addressed:
        sid = servo.id
        out += _status(chain, servo, packet, servo.action(), sid)
    return out


def reset(chain: SimChain, packet: Packet, addressed, _by_id) -> list[StatusReply]:
    out = []
    for servo in addressed:
        out += _status(chain, servo, packet, ErrorCode.NONE, servo.id)  # sent before the reset
        servo.factory_reset(0xFF, chain.reboot_time_s)
    return out


def sync_write(chain: SimChain, packet: Packet, _addressed, by_id) -> list[StatusReply]:
    params = packet.params
    if not _unicast(packet) and len(params) >= 2:
        chain.sync_write_entries(by_id, params[0], params[1], bytes(params[2:]))
    return []


def bulk_read(chain: SimChain, packet: Packet, _addressed, by_id) -> list[StatusReply]:
    """MX only: params 0x00, then (length, ID, address) per servo; answers in that order."""
    params = packet.params
    if _unicast(packet) or len(params) < 4 or params[0] != 0x00 or (len(params) - 1) % 3:
        return []
    out = []
    seen: set[int] = set()
    for i in range(1, len(params), 3):
        length, sid, address = params[i], params[i + 1], params[i + 2]
        servo = by_id.get(sid)
        if sid in seen or servo is None or not servo.model.name.startswith("MX"):
            continue  # e-manual: only the first request for an ID is processed
        seen.add(sid)
        if not chain.answers(servo, Instruction1.READ):
            continue
        error, data = servo.read(address, length)
        out.append(chain.reply(servo, error, data))
    return out


HANDLERS = {
    Instruction1.PING: ping,
    Instruction1.READ: read,
    Instruction1.WRITE: write,
    Instruction1.REG_WRITE: reg_write,
    Instruction1.ACTION: action,
    Instruction1.RESET: reset,
    Instruction1.SYNC_WRITE: sync_write,
    Instruction1.BULK_READ: bulk_read,
}
