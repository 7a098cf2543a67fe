"""The pseudo-terminal transport: simulated servos behind /dev/pts/K for any Dynamixel tool.

Why: the in-process port only helps Python code in the same process. A pty looks like a USB
serial adapter to everything else (Dynamixel Wizard under Wine, the SDK's examples, `armctl scan
--port /dev/pts/K`), so the simulated chain can be tried with real tools. Time is the wall clock
here. The baud rate a client sets on the pty is honoured like a real bus: servos whose Baud Rate
register does not match it do not hear (the exact rate, custom ones such as 4.5 Mbaud included,
is read with the TCGETS2 ioctl on Linux; elsewhere from the termios speed code).

With ``pace=True`` the bytes take as long as on a wire: an instruction is heard 10 bit times per
byte after it was written, each status packet starts its servo's Return Delay Time after the
instruction (or the status before it) ended and is handed over when its last byte would have
arrived. A broadcast that no servo answers (a sync write) is acted on when its last byte would
have arrived, as real servos do, and the server listens meanwhile. Without pacing the status
packets come as soon as computed (plus the return delay), so a loop on the pty runs faster than
the real bus would allow.
"""

from __future__ import annotations

import fcntl
import os
import select
import struct
import sys
import termios
import threading
import time
import tty

from armctl.clock import realtime_scheduling, tight_timer_slack
from armctl.sim.chain import SimChain, StatusReply
from armctl.sim.clock import SimClock
from armctl.sim.protocol import BROADCAST_ID, HEADER, Instruction

# termios speed code -> bit/s, for the rates a Dynamixel bus uses (fallback without TCGETS2).
_TERMIOS_BAUD = {
    getattr(termios, f"B{rate}"): rate
    for rate in (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600,
                 1_000_000, 1_152_000, 1_500_000, 2_000_000, 2_500_000, 3_000_000, 3_500_000,
                 4_000_000)
    if hasattr(termios, f"B{rate}")
}
# Linux: _IOR('T', 0x2A, struct termios2); c_ospeed is the 32-bit word at byte 40 of 44.
_TCGETS2 = 0x802C542A
_TERMIOS2_SIZE = 44
_OSPEED_OFFSET = 40
# SCHED_FIFO priority of a paced server's thread where the system allows it: a servo has a
# processor of its own, and a stand-in that waits for a busy machine's cores hands its statuses
# over late (the client's loop, at `control.realtime_priority`, should not outrank it).
PACE_PRIORITY = 20


# Broadcast instructions no servo answers (e-manual Protocol 2.0: a broadcast gets a status only
# for PING and the reads).
_UNANSWERED = frozenset({Instruction.WRITE, Instruction.REG_WRITE, Instruction.ACTION,
                         Instruction.SYNC_WRITE, Instruction.BULK_WRITE})


def _unanswered(data: bytes) -> bool:
    """Whether ``data`` is exactly one Protocol 2.0 broadcast packet that no servo answers."""
    if len(data) < 10 or data[:4] != HEADER or data[4] != BROADCAST_ID:
        return False
    return len(data) == 7 + (data[5] | (data[6] << 8)) and data[7] in _UNANSWERED


# A paced status is slept for until this long before it is due, and the rest is waited out on
# the processor: a sleeping thread's wake-up came 35-50 µs late (median, SCHED_FIFO, 1 µs timer
# slack, this 2-core virtual machine), 4 % of a 1 kHz cycle a status, and the last status of a
# sync read is the loop's critical path. At most this long a status is spent spinning.
SPIN_S = 60e-6


def _sleep_until(deadline: float, spin_s: float = SPIN_S) -> None:
    """Return once ``time.perf_counter()`` has reached ``deadline`` (never before): sleep until
    ``spin_s`` before it, then wait the rest out on the processor. The spin is kept short: a
    spinning server takes one of the few cores the client needs to answer, wake up and compute
    (on Linux both clocks are CLOCK_MONOTONIC and Python sleeps with clock_nanosleep, so with
    the tight timer slack the sleep ends within the scheduler's latency)."""
    remaining = deadline - time.perf_counter()
    if remaining > spin_s:
        time.sleep(remaining - spin_s)
    while time.perf_counter() < deadline:
        pass


class PtyServer:
    """Serve ``chain`` on a new pseudo-terminal until `stop` is called.

    ``path`` is the slave device (``/dev/pts/K``) a client opens. The server keeps its own handle
    on the slave so clients may open and close it as often as they like. Hold ``lock`` to change
    the chain (plug servos in and out, say) from another thread while it serves.
    """

    def __init__(self, chain: SimChain, *, pace: bool = False) -> None:
        if isinstance(chain.clock, SimClock):
            raise ValueError("a pty is served in real time: build the chain with "
                             "clock=armctl.sim.WallClock()")
        self.chain = chain
        self.pace = pace
        self.lock = threading.Lock()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)  # a client that never reads cannot stall us
        self.path = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._serving = False
        self._line_free_at = 0.0  # paced: when the last byte put on the "wire" has arrived
        # paced: a packet no servo answers, run when its last byte is in (data, baud, at)
        self._deferred: tuple[bytes, int | None, float] | None = None
        self.packets_out = 0
        self.realtime = False  # paced and serving under SCHED_FIFO (`realtime_scheduling`)
        # A timing hook (`armctl bench control`): set to a list and each packet read appends
        # ("in", read at, wire start) and each status ("out", due at, written at), perf_counter
        # seconds (CLOCK_MONOTONIC on Linux, so comparable with a client's in another process).
        self.trace: list[tuple[str, float, float]] | None = None

    def stop(self) -> None:
        self._stop.set()

    def serve_forever(self, poll_s: float = 0.05) -> None:
        """Answer instruction packets until `stop` (from a signal handler or another thread)."""
        self._serving = True
        restore = None
        if self.pace:
            tight_timer_slack()
            # Not `awake_cores`: that request holds for the whole machine, the client's cores
            # too, and a stand-in must not make the client's machine faster than it is (a
            # real-time client asks for it itself). Its statuses may then come ~20 µs late,
            # an error that can only make a bench's numbers worse, never better.
            restore = realtime_scheduling(PACE_PRIORITY)
        self.realtime = restore is not None
        try:
            while not self._stop.is_set():
                wait = poll_s
                if self._deferred is not None:
                    wait = max(0.0, self._deferred[2] - time.perf_counter())
                ready, _, _ = select.select([self._master], [], [], wait)
                if not ready:
                    if self._deferred is not None and time.perf_counter() >= self._deferred[2]:
                        self._run_deferred()
                    continue
                try:
                    data = os.read(self._master, 4096)
                except BlockingIOError:
                    continue
                except OSError:
                    time.sleep(poll_s)  # no client right now
                    continue
                if data:
                    self._answer(data, time.perf_counter())
        finally:
            if self._deferred is not None:
                self._run_deferred()
            self._serving = False
            if restore is not None:
                restore()
            self.close()

    def _answer(self, data: bytes, received: float) -> None:
        baudrate = self.client_baudrate()
        byte_s = 10.0 / baudrate if (self.pace and baudrate) else 0.0
        # The instruction's last byte is in; it could not start before the line was free (a
        # sync write followed at once by a sync read queues behind it, as on a wire).
        start = max(received, self._line_free_at)
        t = start + len(data) * byte_s
        self._line_free_at = t
        if self.trace is not None:
            self.trace.append(("in", received, start))
        if self._deferred is not None:  # the packet before this one, first
            self._run_deferred()
        if self.pace and self.chain.protocol == 2.0 and _unanswered(data):
            # Nothing to answer: the servos act on it when its last byte would have arrived,
            # as real ones do, and meanwhile the server listens. Run now, its ~0.1 ms of
            # simulated physics would keep a sync read sent right after it unread, and that
            # read's wire time (counted from when it is read) would start late.
            self._deferred = (data, baudrate, t)
            return
        with self.lock:
            replies = self.chain.handle(data, baudrate=baudrate)
        self._deliver(replies, t, byte_s)

    def _run_deferred(self) -> None:
        assert self._deferred is not None
        data, baudrate, _ = self._deferred
        self._deferred = None
        with self.lock:
            replies = self.chain.handle(data, baudrate=baudrate)
        byte_s = 10.0 / baudrate if baudrate else 0.0
        self._deliver(replies, self._line_free_at, byte_s)  # none are due: never before the line

    def _deliver(self, replies: list[StatusReply], t: float, byte_s: float) -> None:
        """Write each status when its last byte would have arrived (paced), from ``t`` on."""
        trace = self.trace
        for reply in replies:
            t += reply.delay_s + len(reply.data) * byte_s
            self._line_free_at = t
            if self.pace:
                _sleep_until(t)
            elif reply.delay_s > 0:
                time.sleep(reply.delay_s)
            try:
                os.write(self._master, reply.data)
            except BlockingIOError:
                continue  # the client's input queue is full: the status is lost
            if trace is not None:
                trace.append(("out", t, time.perf_counter()))
            self.packets_out += 1

    def client_baudrate(self) -> int | None:
        """The rate the client configured on the pty, or None if it cannot be told."""
        if sys.platform.startswith("linux"):
            try:
                raw = fcntl.ioctl(self._slave, _TCGETS2, bytes(_TERMIOS2_SIZE))
                speed = struct.unpack_from("I", raw, _OSPEED_OFFSET)[0]
                if speed > 0:
                    return int(speed)
            except OSError:
                pass
        try:
            code = termios.tcgetattr(self._slave)[5]
        except (termios.error, OSError):
            return None
        return _TERMIOS_BAUD.get(code)

    def close(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = -1

    def __enter__(self) -> PtyServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
        if not self._serving:
            self.close()
