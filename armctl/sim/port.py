"""The in-process transport: a `dynamixel_sdk.PortHandler` wired to a simulated chain.

Why: the HAL and its tests use the official SDK's PacketHandler and GroupSync* code unchanged;
only the port is replaced. ``writePort`` feeds the chain, ``readPort`` returns its status bytes
once they have "arrived" on the simulated clock, and the SDK's timeout checks read that clock, so
a missing status packet costs exactly the SDK's timeout in simulated time and no real waiting.
Each status packet arrives after its servo's Return Delay Time (9, 2 us units) plus any
injected latency; with ``pace=True`` every byte also takes 10 bit times at the baud rate.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from dynamixel_sdk import PortHandler

from armctl.sim.chain import SimChain
from armctl.sim.clock import SimClock

_SDK_BAUDRATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600,
                  1_000_000, 1_152_000, 2_000_000, 2_500_000, 3_000_000, 3_500_000, 4_000_000,
                  4_500_000)
_EPS_S = 1e-6


@dataclass
class PortCounters:
    """Traffic on the simulated wire: instruction packets/bytes the host wrote (tx) and status
    packets/bytes the servos put on the line for it (rx), whether or not the host read them."""

    tx_packets: int = 0
    tx_bytes: int = 0
    rx_packets: int = 0
    rx_bytes: int = 0

    def reset(self) -> None:
        self.tx_packets = self.tx_bytes = self.rx_packets = self.rx_bytes = 0


class SimPortHandler(PortHandler):
    """A PortHandler whose serial line is a `SimChain` on a `SimClock`.

    ``clock`` defaults to the chain's clock (it must be the same object: the servos move on it).
    ``baudrate`` defaults to the chain's; servos whose Baud Rate register differs do not hear.
    """

    def __init__(
        self,
        chain: SimChain,
        clock: SimClock | None = None,
        *,
        port_name: str = "sim",
        baudrate: int | None = None,
        pace: bool = False,
        trace: bool = False,
    ) -> None:
        super().__init__(port_name)
        if clock is not None and clock is not chain.clock:
            raise ValueError("SimPortHandler clock must be the chain's clock "
                             "(build the chain with clock=...)")
        if not isinstance(chain.clock, SimClock):
            raise ValueError("SimPortHandler needs a chain on a SimClock; "
                             "use armctl.sim.pty_server for wall-clock serving")
        self.chain = chain
        self.clock: SimClock = chain.clock
        self.pace = pace
        self.counters = PortCounters()
        # With trace=True: every packet on the wire, in order, as ("tx" | "rx", bytes).
        self.trace: list[tuple[str, bytes]] | None = [] if trace else None
        self._pending: deque[tuple[float, bytes]] = deque()  # (arrival time, packet)
        self._arrived = bytearray()
        self.baudrate = baudrate if baudrate is not None else chain.baudrate
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        # Simulated seconds the host spent waiting for the line (bytes due, or paced writes), as
        # a serial port's blocked time (`armctl.hal.port.SerialPort.bus_wait_s`).
        self.bus_wait_s = 0.0

    # --------------------------------------------------------------- PortHandler interface
    def openPort(self) -> bool:
        return self.setBaudRate(self.baudrate)

    def closePort(self) -> None:
        self.is_open = False
        self._pending.clear()
        self._arrived.clear()

    def clearPort(self) -> None:
        """Discard status bytes already received (later ones still arrive, as on a wire)."""
        self._collect()
        self._arrived.clear()

    def setBaudRate(self, baudrate: int) -> bool:
        if baudrate not in _SDK_BAUDRATES:
            return False
        self.baudrate = baudrate
        self.tx_time_per_byte = (1000.0 / baudrate) * 10.0
        self.is_open = True
        return True

    def setupPort(self, cflag_baud: int) -> bool:
        return self.setBaudRate(cflag_baud)

    def getBytesAvailable(self) -> int:
        self._collect()
        return len(self._arrived)

    def readPort(self, length: int) -> bytes:
        self._collect()
        n = max(0, min(int(length), len(self._arrived)))
        out = bytes(self._arrived[:n])
        del self._arrived[:n]
        return out

    def writePort(self, packet) -> int:
        data = bytes(packet)
        if not self.is_open:
            return 0
        self.counters.tx_packets += 1
        self.counters.tx_bytes += len(data)
        if self.trace is not None:
            self.trace.append(("tx", data))
        if self.pace:
            wire = self._wire_time(len(data))
            self.clock.sleep(wire)
            self.bus_wait_s += wire
        replies = self.chain.handle(data, baudrate=self.baudrate)
        t = max(self.clock.now(), self._pending[-1][0] if self._pending else 0.0)
        for reply in replies:
            t += reply.delay_s
            if self.pace:
                t += self._wire_time(len(reply.data))
            self._pending.append((t, reply.data))
            self.counters.rx_packets += 1
            self.counters.rx_bytes += len(reply.data)
            if self.trace is not None:
                self.trace.append(("rx", reply.data))
        return len(data)

    def getCurrentTime(self) -> float:
        """Milliseconds, as the SDK expects, on the simulated clock."""
        return self.clock.now() * 1000.0

    def isPacketTimeout(self) -> bool:
        """As the SDK's, but instead of spinning, jump the clock to the next event."""
        self._collect()
        if not self._arrived:
            deadline = (self.packet_start_time + self.packet_timeout) / 1000.0 + _EPS_S
            before = self.clock.now()
            if self._pending and self._pending[0][0] <= deadline:
                self.clock.advance_to(self._pending[0][0])
            else:
                self.clock.advance_to(deadline)
            self.bus_wait_s += max(0.0, self.clock.now() - before)
            self._collect()
        return super().isPacketTimeout()

    # --------------------------------------------------------------- helpers
    def _wire_time(self, nbytes: int) -> float:
        return nbytes * 10.0 / self.baudrate

    def _collect(self) -> None:
        now = self.clock.now()
        while self._pending and self._pending[0][0] <= now:
            self._arrived += self._pending.popleft()[1]
