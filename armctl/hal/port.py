"""Port factory: a device path -> the SDK's serial PortHandler; "sim" -> simulated servos.

Why: one bus implementation (docs/architecture.md); only the port differs. Like python-can's
'virtual' interface, the simulated backend is chosen by name and is a first-class port (a
dynamixel_sdk PortHandler subclass from `armctl.sim`), imported lazily so this is the one place
the HAL knows the simulator exists.

Both kinds get the same timing: the SDK computes every status timeout as
``tx_time * bytes + 2 * LATENCY_TIMER + 2 ms`` with LATENCY_TIMER fixed at 16 ms (the FTDI
default). Here the latency and the slack are settings (`BusConfig.latency_timer_ms`,
`timeout_ms`). On Linux, a USB adapter's actual latency timer is read from sysfs and, if it is
longer than configured, used instead (with a warning), since a shorter timeout than the adapter's
latency would turn every read into a timeout.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import logging
import os
import re
import select
import stat
import sys
import tempfile
import time
from collections.abc import Sequence
from functools import cache
from pathlib import Path

from dynamixel_sdk import PortHandler

from armctl.clock import Clock, cores_awake, realtime_thread
from armctl.errors import CommError, HardwareError, InputError

log = logging.getLogger(__name__)

SIM = "sim"


class _Timing:
    """Mixin for a PortHandler: status timeouts from settings instead of the SDK's constants."""

    latency_timer_ms: float = 16.0
    timeout_ms: float = 2.0

    def setPacketTimeout(self, packet_length: int) -> None:  # noqa: N802 (SDK's name)
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = (self.tx_time_per_byte * packet_length
                               + 2.0 * self.latency_timer_ms + self.timeout_ms)


# Unix98 pseudo-terminal slaves (/dev/pts/K): Linux's device majors 136-143 (devices.txt).
_PTY_MAJORS = range(136, 144)
# How long a real-time thread sleeps after writing to a pty (`SerialPort.writePort`).
PTY_HANDOVER_S = 20e-6


def _is_pty(ser: object) -> bool:
    """Whether pyserial's ``ser`` is open on a Linux pseudo-terminal."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        st = os.fstat(ser.fileno())  # type: ignore[attr-defined]
    except (OSError, AttributeError, ValueError):
        return False
    return stat.S_ISCHR(st.st_mode) and os.major(st.st_rdev) in _PTY_MAJORS


class SerialPort(_Timing, PortHandler):
    """The SDK's serial PortHandler with configurable timing; ``closePort`` also releases the
    port's lock when `open_locked` took one; ``readPort`` waits for bytes without a busy core;
    ``writePort`` on a pty lets the kernel hand the bytes over before a real-time loop goes on.
    """

    lock: PortLock | None = None
    # Seconds spent blocked waiting for bytes (monotonic clock), over the port's life: what the
    # controller tells bus-bound cycles from the host's overruns by (`armctl.control.rate`).
    bus_wait_s: float = 0.0
    _pty: bool | None = None  # whether the open port is a pseudo-terminal (`armctl sim serve`)

    def writePort(self, packet) -> int:  # noqa: N802 (SDK's name)
        """The SDK's write (all of ``packet``, or an OSError), without pyserial's wait for the
        port to be writable again after it; on a pty, from a SCHED_FIFO thread, then a 20 µs
        sleep.

        Why no wait: pyserial (without a write timeout) polls the port after every write, and a
        tty's poll with no input waiting first waits for the kernel worker that delivers input
        (a pty's and a USB adapter's bytes come through it, at normal priority); when a busy
        machine preempted that worker, a 1 kHz loop's write took up to 4.6 ms (5 in 5,600
        here). The port is waited for only when it takes less than the whole packet.

        Why the sleep: a pty hands the written bytes to the other side in such a worker, queued
        on the writer's processor, and a real-time thread that goes on computing (the loop's IK
        while the statuses travel) keeps it from running: the simulated servos heard the sync
        write and the sync read ~250 µs late, in runs of cycles, and the loop lost 10-25 % of
        the bus's rate. The sleep gives the worker the processor (bytes over in 65 µs median
        instead of 250). A USB adapter's write is submitted in the call itself: hardware never
        pays for it. Not while the cores are kept awake (`armctl.clock.awake_cores`): the
        worker then starts at once on the idle core, which polls instead of sleeping (the
        server heard the bytes 29-44 µs after the write without the sleep, 48-52 with it), and
        each sleep cost ~25 µs of the loop's processor time for its timer on this virtual
        machine, now and then a millisecond.
        """
        if os.name != "posix" or self.ser is None:
            return super().writePort(packet)
        data = memoryview(bytes(packet))
        fd = self.ser.fileno()
        sent = 0
        while sent < len(data):
            try:
                sent += os.write(fd, data[sent:])
            except BlockingIOError:
                pass
            if sent < len(data):
                select.select([], [fd], [])
        if self._pty is None:
            self._pty = _is_pty(self.ser)
        if self._pty and not cores_awake() and realtime_thread():  # the system call last
            time.sleep(PTY_HANDOVER_S)
        return sent

    def readPort(self, length: int) -> bytes:  # noqa: N802 (SDK's name)
        """The SDK's read (pyserial, timeout 0: whatever is there, at most ``length``), after
        blocking in select() until a byte is there or the status timeout runs out (no select
        when bytes are already in: only a real wait counts in ``bus_wait_s``).

        Why: the SDK's packet code calls this in a loop until its timeout, so with nothing to
        read yet it spins a core at 100 % for the whole reply time; on a machine with few cores
        that starves the very process producing the reply (a pty simulator, other work). The
        packet code, the bytes returned and the timeout results stay the SDK's: the wait ends
        at the same deadline ``isPacketTimeout`` checks and returns as soon as data arrives.
        """
        if length > 0 and os.name == "posix" and self.ser is not None \
                and not self.ser.in_waiting:  # bytes already in: no wait, none counted
            wait_ms = self.packet_timeout - self.getTimeSinceStart()
            if wait_ms > 0:
                t0 = time.monotonic()
                with contextlib.suppress(OSError, ValueError):  # the read below reports it
                    select.select([self.ser.fileno()], [], [], wait_ms / 1000.0)
                self.bus_wait_s += time.monotonic() - t0
        return self.ser.read(length)

    def clearPort(self) -> None:  # noqa: N802 (SDK's name)
        """Discard the bytes that have come in, as the SDK's (which the packet code calls before
        every instruction), but flush the queue only when there is something in it.

        Why: the flush (tcflush) waits for the tty layer's buffer lock, which the kernel worker
        delivering the servos' bytes holds while it runs at normal priority; when a busy
        machine preempted that worker, a 1 kHz loop's flush of an empty queue waited up to 4 ms
        for it (7 in 5,500 instructions here, each a late cycle). Asking how many bytes wait
        (TIOCINQ) does not take that lock."""
        if self.ser is not None and self.ser.in_waiting:
            self.ser.reset_input_buffer()

    def closePort(self) -> None:  # noqa: N802 (SDK's name)
        self._pty = None
        try:
            super().closePort()
        finally:
            if self.lock is not None:
                self.lock.release()
                self.lock = None


def _lock_dir() -> Path:
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime and os.path.isdir(runtime):
        return Path(runtime)
    return Path(tempfile.gettempdir())


class PortLock:
    """An exclusive lock on a serial port, so a second armctl on it is refused instead of
    interleaving packets with the first.

    `flock` on a file named after the port's real path, held through one descriptor opened
    ``O_CLOEXEC`` in this process only: the kernel drops the lock when the process dies (kill -9
    included), and no child ever holds a copy (the planner's worker is spawned, not forked, so it
    inherits no descriptor). In-process simulated ports (``sim``) are private and need none.
    """

    def __init__(self, port: str, directory: str | os.PathLike[str] | None = None) -> None:
        self.port = port
        self._fd: int | None = None
        if port == SIM:
            return
        real = os.path.realpath(port)
        name = "armctl-" + re.sub(r"[^A-Za-z0-9_.-]", "_", real.strip("/")) + ".lock"
        self.path = (Path(directory) if directory is not None else _lock_dir()) / name
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise HardwareError(
                f"port {port} is in use by another armctl (pid {holder}); stop that one first"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, 0)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> PortLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


@cache
def _timed(cls: type) -> type:
    return type(f"Timed{cls.__name__}", (_Timing, cls), {})


SYSFS_USB_SERIAL = Path("/sys/bus/usb-serial/devices")


def adapter_latency_ms(device: str, sysfs: Path = SYSFS_USB_SERIAL) -> float | None:
    """The latency timer of a Linux USB-serial adapter (ms), or None where there is none."""
    name = Path(device).resolve().name
    node = sysfs / name / "latency_timer"
    try:
        return float(node.read_text().strip())
    except (OSError, ValueError):
        return None


def _check_device(name: str) -> None:
    """A path that cannot be a serial port at all is bad input (exit 2), told apart from a
    device that fails to open (exit 1: unplugged, busy, no permission)."""
    if not name:
        raise InputError("port '': name a serial device such as /dev/ttyUSB0, or sim")
    if os.name == "nt":  # COM3 and friends are not paths
        return
    try:
        mode = os.stat(name).st_mode
    except FileNotFoundError:
        raise CommError(f"cannot open {name}: no such device; check the path and that the USB "
                        "adapter is plugged in (ls /dev/ttyUSB* /dev/ttyACM*)") from None
    except OSError:
        return  # no permission to look, say: opening it says why
    if stat.S_ISDIR(mode):
        raise InputError(f"port {name} is a directory, not a serial device; pass the adapter's "
                         "device such as /dev/ttyUSB0, or sim")
    if not stat.S_ISCHR(mode):
        raise InputError(f"port {name} is a file, not a serial device; pass the adapter's "
                         "device such as /dev/ttyUSB0, or sim")


def open_port(
    name: str,
    baudrate: int = 1_000_000,
    *,
    latency_timer_ms: float = 16.0,
    timeout_ms: float = 2.0,
    servos: Sequence[tuple[int, str]] = (),
    positions: Sequence[int] | None = None,
    clock: Clock | None = None,
    protocol: float = 2.0,
) -> PortHandler:
    """Open ``name`` at ``baudrate`` and return the PortHandler.

    For "sim", ``servos`` (ID, model name) builds the simulated chain, ``positions`` (ticks,
    optional) where its servos start, and ``clock`` the SimClock they run on (a new one if None).
    The chain is ``port.chain``, the clock ``port.chain.clock`` (or ``port.clock``);
    ``protocol`` (1.0 or 2.0) is the framing the simulated servos speak.
    """
    if name == SIM:
        from armctl.sim.chain import SimChain
        from armctl.sim.port import SimPortHandler

        if clock is None:
            from armctl.sim.clock import SimClock

            clock = SimClock()
        from armctl.sim.hand import Hand

        # A scripted hand swings joints left limp for a second, so `calibrate --port sim` runs.
        chain = SimChain.from_servos(list(servos), clock=clock, baudrate=baudrate,
                                     positions=list(positions) if positions is not None else None,
                                     protocol=protocol, hand=Hand())
        port = _timed(SimPortHandler)(chain, clock=clock)
    else:
        _check_device(name)
        port = SerialPort(name)
        actual = adapter_latency_ms(name)
        if actual is not None and actual > latency_timer_ms:
            log.warning("%s's latency timer is %g ms, longer than the configured %g ms; using "
                        "%g (lower it with: echo 1 | sudo tee /sys/bus/usb-serial/devices/%s/"
                        "latency_timer)", name, actual, latency_timer_ms, actual,
                        Path(name).resolve().name)
            latency_timer_ms = actual
    port.latency_timer_ms = float(latency_timer_ms)
    port.timeout_ms = float(timeout_ms)
    if name == SIM:
        if not port.setBaudRate(baudrate):
            raise InputError(f"baud rate {baudrate} is not one dynamixel-sdk supports")
        return port
    if port.getCFlagBaud(baudrate) <= 0:
        raise InputError(f"baud rate {baudrate} is not one dynamixel-sdk supports; use 57600, "
                         "115200, 1000000, 2000000, 3000000 or 4000000")
    port.baudrate = baudrate
    try:
        opened = port.openPort()
    except OSError as exc:  # pyserial's SerialException is an OSError
        if getattr(exc.__context__, "args", (None,))[:1] == (errno.ENOTTY,):
            raise InputError(f"port {name} is not a serial port (a character device that is "
                             "not a terminal); pass the adapter's device such as /dev/ttyUSB0, "
                             "or sim") from None
        raise CommError(f"cannot open {name}: {exc}; check the device path and that you may "
                        "use it (the dialout group on Linux)") from None
    if not opened:
        raise CommError(f"cannot open {name} at {baudrate} baud")
    return port


def open_locked(name: str, baudrate: int = 1_000_000, *, lock: PortLock | None = None,
                **options: object) -> PortHandler:
    """`open_port` under the port's `PortLock`: what every command that talks to servos calls
    (move, home, teleop, demo, scan, calibrate, setup, doctor). The lock is taken before the
    port opens (a refused second armctl never touches the bus; pass ``lock`` when it was taken
    earlier still) and released by the port's ``closePort``; a port that fails to open releases
    it at once."""
    if lock is None:
        lock = PortLock(name)
    try:
        port = open_port(name, baudrate, **options)  # type: ignore[arg-type]
    except BaseException:
        lock.release()
        raise
    if isinstance(port, SerialPort):
        port.lock = lock
    else:
        lock.release()  # "sim": nothing to lock
    return port
