"""`armctl bench bus`: bytes on the wire per control cycle, and what the host spends on them.

One control cycle writes Goal Position to every servo and reads Present Position back. The
protocol minimum for N servos:

Protocol 2.0 (XL430, 4-byte registers; header 4, ID 1, length 2, instruction 1, CRC 2):

    sync write   14 + 5 N   (address 2, data length 2, then ID + 4 data bytes per servo)
    sync read    14 + N     (address 2, data length 2, then one ID per servo)
    statuses     15 N       (header .. error 9, 4 data bytes, CRC 2, one per servo)
    or, with FAST SYNC READ (`bus.fast_sync_read`, the default where the servos answer it):
    one status   8 + 8 N    (header .. instruction 8, then error, ID, 4 data bytes, CRC 2 per
                             servo, the last CRC the packet's own)

Protocol 1.0 (AX-12A, MX-28; 2-byte registers; header 2, ID 1, length 1, instruction 1,
checksum 1; no SYNC READ):

    sync write   8 + 3 N    (address 1, data length 1, then ID + 2 data bytes per servo)
    AX: READ     8 N        (one per servo: address 1, length 1) and N statuses of 8
    MX: BULK READ 7 + 3 N   (0x00, then length, ID, address per servo) and N statuses of 8

3 servos: XL430 29 + 17 + 45 = 91 bytes in 1 status round trip (29 + 17 + 32 = 78 fast);
AX-12A 17 + 24 + 24 = 65 bytes in 3 round trips (one READ each); MX-28 17 + 16 + 24 = 57 bytes
in 1. Wire time is 10 bit
times a byte (8N1); each round trip also waits for the USB adapter (its latency timer) and the
servo's Return Delay Time, which the wire time leaves out: on an FTDI adapter at 1 ms that is
up to 1 ms a round trip, so the AX's per-servo reads cost ~N ms a cycle where one sync or bulk
read costs ~1 ms. The measured bytes come from the simulated port's counters; the host cost is
the wall time of JointArm.read_positions + write_goals through the SDK on that port minus the
time spent inside the simulated servos.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass

import numpy as np

BAUDS = (1_000_000, 4_000_000)
BITS_PER_BYTE = 10


# The arms measured: (model, protocol). Protocol 1.0 reads differ by family (module docstring).
ARMS = (("XL430-W250", 2.0), ("AX-12A", 1.0), ("MX-28", 1.0))


def protocol_minimum_bytes(n: int, model: str = "XL430-W250", *, fast: bool = True) -> int:
    """Bytes of one cycle's goal write and position read for ``n`` servos of ``model`` (a
    Protocol 2.0 read as FAST SYNC READ unless ``fast`` is off)."""
    if model.startswith("AX"):
        return (8 + 3 * n) + 16 * n
    if model.startswith("MX"):
        return (8 + 3 * n) + (7 + 3 * n) + 8 * n
    return (14 + 5 * n) + (14 + n) + ((8 + 8 * n) if fast else 15 * n)


def round_trips(n: int, model: str) -> int:
    """Status waits per cycle: one per READ on AX, one per sync/bulk read otherwise."""
    return n if model.startswith("AX") else 1


@dataclass(frozen=True)
class BusBench:
    servos: int
    model: str
    protocol: float
    handler: str
    cycles: int
    bytes_per_cycle: float
    protocol_minimum: int
    packets_per_cycle: float
    round_trips: int
    host_us_per_cycle: float  # median over the cycles (other load on the machine skews a mean)
    host_us_p99: float
    sim_us_per_cycle: float
    wire_us_per_cycle: dict[str, float]
    max_cycles_per_s: dict[str, float]
    host_share_of_wire: dict[str, float]


def _config(n: int, model: str = "XL430-W250", protocol: float = 2.0):
    """A serial chain of ``n`` ``model`` links on the simulated bus, in memory."""
    from pathlib import Path

    from armctl.config import config_from_dict

    data = {
        "name": f"bench{n}",
        "arm": {"links": [{"name": f"l{i + 1}", "length": 0.05, "limits": [-2.6, 2.6]}
                          for i in range(n)]},
        "servos": [{"id": i + 1, "model": model} for i in range(n)],
        "bus": {"port": "sim", "latency_timer_ms": 1.0, "protocol": protocol},
    }
    return config_from_dict(data, Path(f"<bench{n}>"))


def run(n: int, cycles: int, raw_sdk: bool = False, model: str = "XL430-W250",
        protocol: float = 2.0) -> BusBench:
    from dynamixel_sdk import Protocol2PacketHandler

    from armctl.hal.arm import connect

    # raw_sdk: the unfixed SDK handler, to show what the stuffing fix costs (Protocol 2.0)
    arm = connect(_config(n, model, protocol), quiet=True,
                  handler=Protocol2PacketHandler() if raw_sdk else None)
    try:
        arm.enable()
        chain = arm.port.chain
        sim_time = [0.0]
        real_handle = chain.handle

        def timed_handle(data, baudrate=None):
            t0 = time.perf_counter()
            try:
                return real_handle(data, baudrate)
            finally:
                sim_time[0] += time.perf_counter() - t0

        chain.handle = timed_handle
        goals = 0.3 * np.sin(np.linspace(0, 2 * np.pi, cycles))[:, None] * np.ones(n)
        arm.port.counters.reset()
        host = np.empty(cycles)
        clock = time.perf_counter
        for k in range(cycles):
            sim_before, t0 = sim_time[0], clock()
            arm.read_positions()
            arm.write_goals(goals[k])
            host[k] = clock() - t0 - (sim_time[0] - sim_before)
            arm.clock.sleep(0.01)
        counters = arm.port.counters
        per_cycle = (counters.tx_bytes + counters.rx_bytes) / cycles
        packets = (counters.tx_packets + counters.rx_packets) / cycles
        host_us = float(np.median(host)) * 1e6
        wire = {f"{b // 1_000_000}M": per_cycle * BITS_PER_BYTE / b * 1e6 for b in BAUDS
                if _runs_at(arm.models[1], b)}
        return BusBench(
            servos=n,
            model=model,
            protocol=protocol,
            handler=type(arm.bus.ph).__name__,
            cycles=cycles,
            bytes_per_cycle=per_cycle,
            protocol_minimum=protocol_minimum_bytes(n, model, fast=arm.fast_read),
            packets_per_cycle=packets,
            round_trips=round_trips(n, model),
            host_us_per_cycle=host_us,
            host_us_p99=float(np.percentile(host, 99)) * 1e6,
            sim_us_per_cycle=sim_time[0] / cycles * 1e6,
            wire_us_per_cycle=wire,
            max_cycles_per_s={k: 1e6 / v for k, v in wire.items()},
            host_share_of_wire={k: host_us / v for k, v in wire.items()},
        )
    finally:
        arm.close(on_exit="torque_off")


def _runs_at(model, baudrate: int) -> bool:
    """Whether the model has a Baud Rate setting for ``baudrate`` (AX-12A: 1 Mbaud at most)."""
    from armctl.errors import ConfigError
    from armctl.servo_models import baud_register

    try:
        baud_register(model, baudrate)
    except ConfigError:
        return False
    return True


def _at(values: dict[str, float], key: str, fmt: str, width: int, unit: str = "") -> str:
    """A column of one baud rate, or "-" where the model cannot run at it."""
    text = format(values[key], fmt) + unit if key in values else "-"
    return f"{text:>{width}}"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bus", help="bytes per control cycle vs the protocol minimum, host cost")
    p.add_argument("--servos", type=int, nargs="+", default=[3], metavar="N",
                   help="chain lengths to measure (default 3)")
    p.add_argument("--cycles", type=int, default=2000, help="cycles per run (default 2000)")
    p.add_argument("--json", action="store_true", help="one JSON object per run")
    p.set_defaults(func=cmd_bench_bus)


def cmd_bench_bus(args: argparse.Namespace) -> int:
    from armctl.errors import InputError

    for n in args.servos:  # name the value that is out of range
        if not 1 <= n <= 30:
            raise InputError(f"--servos {n}: the benchmark's buses hold 1..30 servos")
    if args.cycles < 1 or any(n < 1 or n > 30 for n in args.servos):
        raise InputError("--cycles must be >= 1 and --servos between 1 and 30")
    results = [run(n, args.cycles, raw, model, protocol) for n in args.servos
               for model, protocol in ARMS for raw in ((False, True) if protocol == 2.0
                                                       else (False,))]
    if args.json:
        for r in results:
            print(json.dumps(asdict(r)))
        return 0
    print("one control cycle = 1 GroupSyncWrite (Goal Position) + the Present Position read: "
          "1 fast GroupSyncRead (2.0), 1 BULK READ (MX, 1.0), 1 READ per servo (AX, 1.0); "
          f"{args.cycles} cycles on the simulated port")
    print(f"{'servos':>6} {'model':<10} {'P':>3} {'handler':<23} {'bytes':>6} {'minimum':>7} "
          f"{'pkts':>5} {'trips':>5} {'wire@1M':>8} {'max/s@1M':>8} {'wire@4M':>8} "
          f"{'max/s@4M':>8} {'host us':>8} {'p99 us':>7} {'host/wire@1M':>12} {'@4M':>6}")
    for r in results:
        print(f"{r.servos:>6} {r.model:<10} {r.protocol:>3.1f} {r.handler:<23} "
              f"{r.bytes_per_cycle:>6.1f} {r.protocol_minimum:>7} {r.packets_per_cycle:>5.1f} "
              f"{r.round_trips:>5} {_at(r.wire_us_per_cycle, '1M', '.0f', 8, 'us')} "
              f"{_at(r.max_cycles_per_s, '1M', '.0f', 8)} "
              f"{_at(r.wire_us_per_cycle, '4M', '.0f', 8, 'us')} "
              f"{_at(r.max_cycles_per_s, '4M', '.0f', 8)} {r.host_us_per_cycle:>8.0f} "
              f"{r.host_us_p99:>7.0f} {_at(r.host_share_of_wire, '1M', '.0%', 12)} "
              f"{_at(r.host_share_of_wire, '4M', '.0%', 6)}")
    print("host us: median SDK encode/decode + HAL time per cycle, the simulated servos' own "
          "time excluded; host/wire: that cost as a share of the cycle's wire time; trips: "
          "status round trips a cycle, each also waiting for the USB adapter's latency timer "
          "(not in the wire time)")
    return 0
