"""A chain of simulated servos on one bus: instruction packets in, status packets out.

Dispatch follows the e-manual's Protocol 2.0 "Instruction Details": PING (a broadcast ping is
answered by every servo, in ID order), READ, WRITE, REG WRITE, ACTION, FACTORY RESET, REBOOT,
CLEAR, CONTROL TABLE BACKUP, SYNC READ / WRITE, BULK READ / WRITE, and the fast sync/bulk reads
(one combined status packet). A servo whose Secondary(Shadow) ID (12) is the packet's ID executes
it and sends no status (e-manual X series, "Secondary ID (12)"). Status Return Level (68): 0
answers only PING, 1 also the reads, 2 everything. A packet
with a bad CRC addressed to one servo is answered with CRC Error (0x03) if that servo would
answer the instruction; broadcast packets get no status except PING and the reads.

A chain of Protocol 1.0 models (AX, MX "-P1") speaks Protocol 1.0 instead (`armctl.sim.chain1`):
one servo model, two framings. Servos may share an ID (factory-fresh servos are all ID 1): they
all execute what is sent to that ID, and their status packets collide on the wire, so the host
reads garbage, as on a real bus where their bits overlap out of step. Each servo can be unplugged
and plugged back (`disconnect`, `connect`, by its place in the chain) to walk through a motor
setup one servo at a time.

Transports (`armctl.sim.port.SimPortHandler`, `armctl.sim.pty_server`) feed bytes to `handle` and
deliver the returned `StatusReply` packets after their delays.
"""

from __future__ import annotations

import random
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from armctl.servo_models import ServoModel, model_by_name
from armctl.sim import chain1
from armctl.sim.clock import Clock, SimClock
from armctl.sim.faults import NO_FAULTS, Faults
from armctl.sim.hand import Hand
from armctl.sim.protocol import (
    BROADCAST_ID,
    HEADER,
    ErrorCode,
    Instruction,
    Packet,
    PacketReceiver,
    build_packet,
    build_status,
    crc16,
)
from armctl.sim.protocol1 import PacketReceiver1
from armctl.sim.protocol1 import build_status as build_status1
from armctl.sim.servo import SimServo

_READS = (Instruction.READ, Instruction.SYNC_READ, Instruction.BULK_READ,
          Instruction.FAST_SYNC_READ, Instruction.FAST_BULK_READ)


@dataclass(frozen=True)
class StatusReply:
    """One status packet and how long after the previous one it starts (return delay etc.)."""

    servo_id: int
    data: bytes
    delay_s: float


@dataclass
class ChainStats:
    """What the servos saw: useful to assert "one sync write + one sync read per cycle"."""

    instruction_packets: int = 0
    crc_errors: int = 0
    status_packets: int = 0
    dropped_status: int = 0
    corrupted_status: int = 0


def _u16(data: bytes, at: int) -> int:
    return data[at] | (data[at + 1] << 8)


class SimChain:
    """Servos sharing one bus; ``servo(id)`` for inspection, ``handle(bytes)`` for the wire."""

    def __init__(
        self,
        servos: Iterable[SimServo],
        clock: Clock,
        *,
        baudrate: int = 1_000_000,
        faults: Faults = NO_FAULTS,
        reboot_time_s: float = 0.0,
        protocol: float | None = None,
        shared_ids: bool = False,
        hand: Hand | None = None,
    ) -> None:
        self.clock = clock
        self.baudrate = baudrate
        self.reboot_time_s = reboot_time_s
        self._servos = list(servos)
        ids = [s.id for s in self._servos]
        if len(set(ids)) != len(ids) and not shared_ids:
            raise ValueError(f"duplicate servo IDs in the simulated chain: {sorted(ids)} "
                             "(pass shared_ids=True to put them on one bus anyway)")
        protocols = {s.model.protocol for s in self._servos}
        if len(protocols) > 1:
            raise ValueError("one simulated bus speaks one protocol; these models mix "
                             "Protocol 1.0 and 2.0: "
                             + ", ".join(sorted({s.model.name for s in self._servos})))
        inferred = protocols.pop() if protocols else 2.0
        if protocol is not None and float(protocol) != inferred:
            raise ValueError(f"Protocol {float(protocol):g} was asked for, but the servos "
                             f"speak Protocol {inferred:g}")
        self.protocol = inferred
        self._receiver = PacketReceiver1() if inferred == 1.0 else PacketReceiver()
        self._handlers = chain1.HANDLERS if inferred == 1.0 else _HANDLERS
        self._header_length = 2 if inferred == 1.0 else 7
        self.set_hand(hand)
        self.stats = ChainStats()
        self._faults = faults
        self._rng: random.Random = faults.rng()

    @classmethod
    def from_servos(
        cls,
        servos: Iterable[tuple[int, str | ServoModel]],
        *,
        clock: Clock | None = None,
        positions: Mapping[int, int] | Sequence[int] | None = None,
        baudrate: int = 1_000_000,
        firmware: int = 52,
        faults: Faults = NO_FAULTS,
        reboot_time_s: float = 0.0,
        protocol: float | None = None,
        hand: Hand | None = None,
    ) -> SimChain:
        """Build a chain: ``[(1, "XL430-W250"), ...]``; ``positions`` in ticks (default: zero).

        ``positions`` is either a mapping ID -> ticks or a sequence in the order given.
        """
        clock = clock if clock is not None else SimClock()
        specs = list(servos)
        if isinstance(positions, Mapping):
            start = {sid: positions.get(sid) for sid, _ in specs}
        elif positions is not None:
            if len(positions) != len(specs):
                raise ValueError(f"{len(positions)} positions for {len(specs)} servos")
            start = {sid: p for (sid, _), p in zip(specs, positions, strict=True)}
        else:
            start = {sid: None for sid, _ in specs}
        built = []
        for sid, model in specs:
            if not 0 <= sid <= 252:
                raise ValueError(f"servo ID {sid} is outside 0..252")
            resolved = model if isinstance(model, ServoModel) else model_by_name(model, protocol)
            built.append(SimServo(sid, resolved, clock, position=start[sid], firmware=firmware,
                                  baudrate=baudrate))
        return cls(built, clock, baudrate=baudrate, faults=faults, reboot_time_s=reboot_time_s,
                   protocol=protocol, hand=hand)

    @classmethod
    def factory_fresh(
        cls,
        models: Iterable[str | ServoModel],
        *,
        clock: Clock | None = None,
        connected: Iterable[int] | None = None,
        firmware: int = 52,
        faults: Faults = NO_FAULTS,
        protocol: float | None = None,
    ) -> SimChain:
        """Servos straight from the box: every one ID 1 at its model's factory baud rate
        (X series and MX: 57600; AX: 1 Mbps, as the e-manuals' initial values say), standing at
        their zero tick. ``connected``: the places (0-based, in ``models`` order) plugged in at
        the start (default: all); `connect`/`disconnect` change it later."""
        clock = clock if clock is not None else SimClock()
        built = []
        for model in models:
            resolved = model if isinstance(model, ServoModel) else model_by_name(model, protocol)
            servo = SimServo(1, resolved, clock, firmware=firmware)
            servo.factory_reset(0xFF)
            built.append(servo)
        chain = cls(built, clock, baudrate=built[0].baudrate if built else 57600,
                    faults=faults, protocol=protocol, shared_ids=True)
        if connected is not None:
            keep = set(connected)
            for place in range(len(built)):
                if place not in keep:
                    chain.disconnect(place)
        return chain

    # ------------------------------------------------------------------ inspection
    @property
    def servos(self) -> tuple[SimServo, ...]:
        return tuple(self._servos)

    def servo(self, servo_id: int) -> SimServo:
        for servo in self._servos:
            if servo.id == servo_id:
                servo.integrate()
                return servo
        raise KeyError(f"no simulated servo with ID {servo_id} "
                       f"(IDs: {sorted(s.id for s in self._servos)})")

    def integrate(self) -> None:
        for servo in self._servos:
            servo.integrate()

    def set_hand(self, hand: Hand | None) -> None:
        """Let ``hand`` move the limp joints from now on (None: nobody touches them)."""
        for servo in self._servos:
            servo.integrate()
            servo.hand = hand

    # ------------------------------------------------------------------ plugging
    def _place(self, place: int) -> SimServo:
        if not 0 <= place < len(self._servos):
            raise IndexError(f"no servo at place {place} (the chain has "
                             f"{len(self._servos)}: 0..{len(self._servos) - 1})")
        return self._servos[place]

    def connect(self, place: int) -> None:
        """Plug the servo at ``place`` (0-based, in the order the chain was built) back in."""
        self._place(place).connected = True

    def disconnect(self, place: int) -> None:
        """Unplug the servo at ``place``: it hears nothing and answers nothing (it keeps its
        table, as a servo on the shelf keeps its EEPROM)."""
        self._place(place).connected = False

    def connect_only(self, *places: int) -> None:
        """Exactly these places plugged in, every other servo unplugged."""
        for place in range(len(self._servos)):
            self._place(place).connected = place in places

    @property
    def faults(self) -> Faults:
        return self._faults

    def set_faults(self, faults: Faults) -> None:
        """Replace the active faults (and restart their RNG from the new seed)."""
        self._faults = faults
        self._rng = faults.rng()

    # ------------------------------------------------------------------ the wire
    def handle(self, data: bytes, baudrate: int | None = None) -> list[StatusReply]:
        """Bytes from the host -> status packets, in bus order (``baudrate`` None: any)."""
        now = self.clock.now()
        replies: list[StatusReply] = []
        for packet in self._receiver.feed(data, now):
            replies.extend(self._dispatch(packet, baudrate))
        return self._apply_faults(replies)

    def _listeners(self, baudrate: int | None) -> list[SimServo]:
        faults = self._faults
        if faults.bus_unplugged:
            return []
        now = self.clock.now()
        out = []
        for servo in self._servos:
            if not servo.connected or servo.id in faults.unplugged or servo.booting_until > now:
                continue
            if not servo.hears(baudrate):
                continue
            bits = faults.hardware_errors.get(servo.id)
            if bits:
                servo.raise_hardware_error(bits)
            out.append(servo)
        return sorted(out, key=lambda s: s.id)

    def reply(self, servo: SimServo, error: int, params: bytes = b"",
               servo_id: int | None = None) -> StatusReply:
        sid = servo.id if servo_id is None else servo_id
        build = build_status1 if self.protocol == 1.0 else build_status
        return StatusReply(sid, build(sid, servo.error_byte(error), params),
                           servo.return_delay_s)

    def _dispatch(self, packet: Packet, baudrate: int | None) -> list[StatusReply]:
        listeners = self._listeners(baudrate)
        pid = packet.packet_id
        if self.protocol == 2.0 and pid != BROADCAST_ID and packet.crc_ok:
            for shadow in [s for s in listeners if s.secondary_id == pid and s.id != pid]:
                handler = self._handlers.get(packet.instruction)
                shadow.heard_instruction()
                if handler is not None:  # executed silently: its status is never sent
                    handler(self, packet, [shadow], {shadow.id: shadow})
        sharing = [s for s in listeners if s.id == pid] if pid != BROADCAST_ID else []
        if len(sharing) > 1:
            # Several servos with this ID: each executes the packet, their answers collide.
            others = [s for s in listeners if s.id != pid]
            replies = [r for s in sharing for r in self._dispatch_to([s, *others], packet)]
            return [_collide(replies)] if replies else []
        replies = self._dispatch_to(listeners, packet)
        if pid == BROADCAST_ID and len({r.servo_id for r in replies}) < len(replies):
            # A broadcast PING's answers come in ID order: servos sharing an ID answer at once.
            merged: list[list[StatusReply]] = []
            for reply in replies:
                if merged and merged[-1][0].servo_id == reply.servo_id:
                    merged[-1].append(reply)
                else:
                    merged.append([reply])
            replies = [_collide(group) if len(group) > 1 else group[0] for group in merged]
        return replies

    def _dispatch_to(self, listeners: list[SimServo], packet: Packet) -> list[StatusReply]:
        by_id: dict[int, SimServo] = {}
        for servo in listeners:
            by_id.setdefault(servo.id, servo)
        pid = packet.packet_id
        inst = packet.instruction
        if not packet.crc_ok:
            self.stats.crc_errors += 1
            servo = by_id.get(pid)
            if servo is not None and self.answers(servo, inst):
                return [self.reply(servo, ErrorCode.CRC)]
            return []
        self.stats.instruction_packets += 1
        addressed = listeners if pid == BROADCAST_ID else [by_id[pid]] if pid in by_id else []
        for servo in addressed:
            servo.heard_instruction()
        if not addressed:
            return []
        handler = self._handlers.get(inst)
        if handler is None:
            if pid == BROADCAST_ID:
                return []
            servo = addressed[0]
            return [self.reply(servo, ErrorCode.INSTRUCTION)] if self.answers(servo, inst) \
                else []
        return handler(self, packet, addressed, by_id)

    @staticmethod
    def answers(servo: SimServo, inst: int) -> bool:
        level = servo.status_return_level
        if inst == Instruction.PING:
            return True
        if inst in _READS:
            return level >= 1
        return level >= 2

    # ------------------------------------------------------------------ instructions
    def _ping(self, packet: Packet, addressed: list[SimServo], _by_id) -> list[StatusReply]:
        out = []
        for servo in addressed:
            number = servo.value("Model Number")
            fw = servo.value("Firmware Version") if "Firmware Version" in servo.layout.items \
                else servo.firmware
            out.append(self.reply(servo, ErrorCode.NONE,
                                   bytes((number & 0xFF, number >> 8, fw & 0xFF))))
        return out

    def _unicast_only(self, packet: Packet) -> bool:
        return packet.packet_id != BROADCAST_ID

    def _read(self, packet: Packet, addressed, _by_id) -> list[StatusReply]:
        if not self._unicast_only(packet):
            return []  # e-manual: a broadcast READ gets no status packet
        servo = addressed[0]
        if not self.answers(servo, Instruction.READ):
            return []
        if len(packet.params) != 4:
            return [self.reply(servo, ErrorCode.DATA_LENGTH)]
        error, data = servo.read(_u16(packet.params, 0), _u16(packet.params, 2))
        return [self.reply(servo, error, data)]

    def _write_like(self, packet: Packet, addressed, op: str) -> list[StatusReply]:
        out = []
        params = packet.params
        for servo in addressed:
            sid = servo.id  # answer with the ID the host addressed, even if it was rewritten
            answers = self._unicast_only(packet) and self.answers(servo, packet.instruction)
            if len(params) < 3:
                error = ErrorCode.DATA_LENGTH
            elif op == "write":
                error = servo.write(_u16(params, 0), bytes(params[2:]))
            else:
                error = servo.reg_write(_u16(params, 0), bytes(params[2:]))
            if answers:
                out.append(self.reply(servo, error, servo_id=sid))
        return out

    def _write(self, packet, addressed, _by_id):
        return self._write_like(packet, addressed, "write")

    def _reg_write(self, packet, addressed, _by_id):
        return self._write_like(packet, addressed, "reg")

    def _action(self, packet, addressed, _by_id):
        out = []
        for servo in addressed:
            sid = servo.id
            error = servo.action()
            if self._unicast_only(packet) and self.answers(servo, packet.instruction):
                out.append(self.reply(servo, error, servo_id=sid))
        return out

    def _factory_reset(self, packet, addressed, _by_id):
        if len(packet.params) != 1:
            servo = addressed[0]
            if self._unicast_only(packet) and self.answers(servo, packet.instruction):
                return [self.reply(servo, ErrorCode.DATA_LENGTH)]
            return []
        option = packet.params[0]
        if not self._unicast_only(packet) and option == 0xFF:
            return []  # e-manual: broadcast "reset all" is ignored (X-series FW42+)
        out = []
        for servo in addressed:
            if self._unicast_only(packet) and self.answers(servo, packet.instruction):
                # The status goes out first, then the servo resets (its reply uses the old ID).
                error = ErrorCode.NONE if option in (0xFF, 0x01, 0x02) else ErrorCode.DATA_RANGE
                out.append(self.reply(servo, error))
            servo.factory_reset(option, self.reboot_time_s)
        return out

    def _reboot(self, packet, addressed, _by_id):
        out = []
        for servo in addressed:
            if self._unicast_only(packet) and self.answers(servo, packet.instruction):
                out.append(self.reply(servo, ErrorCode.NONE))
            servo.reboot(self.reboot_time_s)
        return out

    def _clear(self, packet, addressed, _by_id):
        out = []
        for servo in addressed:
            error = servo.clear(bytes(packet.params))
            if self._unicast_only(packet) and self.answers(servo, packet.instruction):
                out.append(self.reply(servo, error))
        return out

    def _backup(self, packet, addressed, _by_id):
        out = []
        for servo in addressed:
            error = servo.check_backup(bytes(packet.params))
            if self._unicast_only(packet) and self.answers(servo, packet.instruction):
                out.append(self.reply(servo, error))  # sent before a restore's reboot
            if not error:
                servo.backup(packet.params[0], self.reboot_time_s)
        return out

    def _sync_read(self, packet, _addressed, by_id, fast: bool = False):
        params = packet.params
        if packet.packet_id != BROADCAST_ID or len(params) < 5:
            return []
        address, length = _u16(params, 0), _u16(params, 2)
        requests = [(sid, address, length) for sid in params[4:]]
        return self._multi_read(requests, by_id, fast)

    def _fast_sync_read(self, packet, addressed, by_id):
        return self._sync_read(packet, addressed, by_id, fast=True)

    def _bulk_read(self, packet, _addressed, by_id, fast: bool = False):
        params = packet.params
        if packet.packet_id != BROADCAST_ID or len(params) < 5 or len(params) % 5:
            return []
        requests = [
            (params[i], _u16(params, i + 1), _u16(params, i + 3))
            for i in range(0, len(params), 5)
        ]
        return self._multi_read(requests, by_id, fast)

    def _fast_bulk_read(self, packet, addressed, by_id):
        return self._bulk_read(packet, addressed, by_id, fast=True)

    def _multi_read(self, requests, by_id, fast: bool) -> list[StatusReply]:
        answers: list[tuple[SimServo, int, bytes]] = []
        for sid, address, length in requests:
            servo = by_id.get(sid)
            if servo is None or not self.answers(servo, Instruction.SYNC_READ):
                continue
            error, data = servo.read(address, length)
            answers.append((servo, error, data))
        if not fast:
            return [self.reply(servo, error, data) for servo, error, data in answers]
        if not answers:
            return []
        # Fast read: one packet from ID 0xFE, per servo [error, id, data, crc]; the last CRC is
        # the packet's own. Each inner CRC continues the CRC of everything before it.
        body = bytearray((Instruction.STATUS,))
        total = 1 + sum(4 + len(d) for _, _, d in answers)
        head = HEADER + bytes((BROADCAST_ID, total & 0xFF, total >> 8))
        for k, (servo, error, data) in enumerate(answers):
            body += bytes((servo.error_byte(error), servo.id)) + data
            if k < len(answers) - 1:
                crc = crc16(bytes(body), crc16(head))
                body += bytes((crc & 0xFF, crc >> 8))
        first = answers[0][0]
        return [StatusReply(BROADCAST_ID, build_packet(BROADCAST_ID, bytes(body)),
                            first.return_delay_s)]

    def _sync_write(self, packet, _addressed, by_id):
        params = packet.params
        if packet.packet_id != BROADCAST_ID or len(params) < 4:
            return []
        self.sync_write_entries(by_id, _u16(params, 0), _u16(params, 2), bytes(params[4:]))
        return []

    @staticmethod
    def sync_write_entries(by_id: Mapping[int, SimServo], address: int, length: int,
                           entries: bytes) -> None:
        """SYNC WRITE's (ID, ``length`` data bytes) entries, both protocols: each servo present
        writes its bytes at ``address``; a malformed list is ignored whole."""
        stride = 1 + length
        if length == 0 or len(entries) % stride:
            return
        for i in range(0, len(entries), stride):
            servo = by_id.get(entries[i])
            if servo is not None:
                servo.write(address, entries[i + 1 : i + stride])

    def _bulk_write(self, packet, _addressed, by_id):
        params = packet.params
        if packet.packet_id != BROADCAST_ID:
            return []
        i = 0
        while i + 5 <= len(params):
            sid, address, length = params[i], _u16(params, i + 1), _u16(params, i + 3)
            data = bytes(params[i + 5 : i + 5 + length])
            if len(data) != length:
                break
            servo = by_id.get(sid)
            if servo is not None:
                servo.write(address, data)
            i += 5 + length
        return []

    # ------------------------------------------------------------------ faults on the way out
    def _apply_faults(self, replies: list[StatusReply]) -> list[StatusReply]:
        faults = self._faults
        out = []
        for reply in replies:
            self.stats.status_packets += 1
            if faults.drop_status and self._rng.random() < faults.drop_status:
                self.stats.dropped_status += 1
                continue
            data = reply.data
            if faults.corrupt_status and self._rng.random() < faults.corrupt_status:
                self.stats.corrupted_status += 1
                index = self._rng.randrange(self._header_length, len(data))  # header stays
                data = data[:index] + bytes((data[index] ^ (1 << self._rng.randrange(8)),)) \
                    + data[index + 1 :]
            out.append(StatusReply(reply.servo_id, data, reply.delay_s + faults.latency_s))
        return out


def _collide(replies: list[StatusReply]) -> StatusReply:
    """Status packets sent at once by servos sharing an ID, as the host receives them: the line
    is low when any sender drives it low (bytes ANDed), each later sender one byte out of step
    (an idle 0xFF first), so the result fails its checksum as a real collision does."""
    merged = bytearray(replies[0].data)
    for k, reply in enumerate(replies[1:], start=1):
        shifted = b"\xff" * k + reply.data
        if len(shifted) > len(merged):
            merged += b"\xff" * (len(shifted) - len(merged))
        for i, byte in enumerate(shifted):
            merged[i] &= byte
    return StatusReply(replies[0].servo_id, bytes(merged), replies[0].delay_s)


_HANDLERS = {
    Instruction.PING: SimChain._ping,
    Instruction.READ: SimChain._read,
    Instruction.WRITE: SimChain._write,
    Instruction.REG_WRITE: SimChain._reg_write,
    Instruction.ACTION: SimChain._action,
    Instruction.FACTORY_RESET: SimChain._factory_reset,
    Instruction.REBOOT: SimChain._reboot,
    Instruction.CLEAR: SimChain._clear,
    Instruction.BACKUP: SimChain._backup,
    Instruction.SYNC_READ: SimChain._sync_read,
    Instruction.FAST_SYNC_READ: SimChain._fast_sync_read,
    Instruction.SYNC_WRITE: SimChain._sync_write,
    Instruction.BULK_READ: SimChain._bulk_read,
    Instruction.FAST_BULK_READ: SimChain._fast_bulk_read,
    Instruction.BULK_WRITE: SimChain._bulk_write,
}
