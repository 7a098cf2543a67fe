"""`armctl bench bus`: bytes on the wire per control cycle, and what the host spends on them.

One control cycle is one GroupSyncWrite of Goal Position and one GroupSyncRead of Present
Position (4-byte registers). The protocol minimum for N servos (e-manual Protocol 2.0 packet
layouts: header 4, ID 1, length 2, instruction 1, CRC 2):

    sync write   14 + 5 N   (address 2, data length 2, then ID + 4 data bytes per servo)
    sync read    14 + N     (address 2, data length 2, then one ID per servo)
    statuses     15 N       (header .. error 9, 4 data bytes, CRC 2, one per servo)

3 servos: 29 + 17 + 45 = 91 bytes, i.e. 910 bit times (8N1 = 10 bits a byte): at most ~1,100
cycles/s at 1 Mbaud and ~4,400 at 4 Mbaud before turnaround gaps. The measured bytes come from
the simulated port's counters; the host-side cost is the wall time of JointArm.read_positions +
write_goals through the SDK on that port minus the time spent inside the simulated servos.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass

import numpy as np

BAUDS = (1_000_000, 4_000_000)
BITS_PER_BYTE = 10


def protocol_minimum_bytes(n: int) -> int:
    """Bytes of one sync write + one sync read of a 4-byte register for ``n`` servos."""
    return (14 + 5 * n) + (14 + n) + 15 * n


@dataclass(frozen=True)
class BusBench:
    servos: int
    handler: str
    cycles: int
    bytes_per_cycle: float
    protocol_minimum: int
    packets_per_cycle: float
    host_us_per_cycle: float  # median over the cycles (other load on the machine skews a mean)
    host_us_p99: float
    sim_us_per_cycle: float
    wire_us_per_cycle: dict[str, float]
    max_cycles_per_s: dict[str, float]
    host_share_of_wire: dict[str, float]


def _config(n: int):
    """A serial chain of ``n`` XL430-W250 links on the simulated bus, in memory."""
    from pathlib import Path

    from armctl.config import config_from_dict

    data = {
        "name": f"bench{n}",
        "arm": {"links": [{"name": f"l{i + 1}", "length": 0.05, "limits": [-2.6, 2.6]}
                          for i in range(n)]},
        "servos": [{"id": i + 1, "model": "XL430-W250"} for i in range(n)],
        "bus": {"port": "sim", "latency_timer_ms": 1.0},
    }
    return config_from_dict(data, Path(f"<bench{n}>"))


def run(n: int, cycles: int, raw_sdk: bool = False) -> BusBench:
    from dynamixel_sdk import Protocol2PacketHandler

    from armctl.hal.arm import connect

    # raw_sdk: the unfixed SDK handler, to show what the stuffing fix costs
    arm = connect(_config(n), quiet=True, handler=Protocol2PacketHandler() if raw_sdk else None)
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
        wire = {f"{b // 1_000_000}M": per_cycle * BITS_PER_BYTE / b * 1e6 for b in BAUDS}
        return BusBench(
            servos=n,
            handler=type(arm.bus.ph).__name__,
            cycles=cycles,
            bytes_per_cycle=per_cycle,
            protocol_minimum=protocol_minimum_bytes(n),
            packets_per_cycle=packets,
            host_us_per_cycle=host_us,
            host_us_p99=float(np.percentile(host, 99)) * 1e6,
            sim_us_per_cycle=sim_time[0] / cycles * 1e6,
            wire_us_per_cycle=wire,
            max_cycles_per_s={k: 1e6 / v for k, v in wire.items()},
            host_share_of_wire={k: host_us / v for k, v in wire.items()},
        )
    finally:
        arm.close(on_exit="torque_off")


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
    results = [run(n, args.cycles, raw) for n in args.servos for raw in (False, True)]
    if args.json:
        for r in results:
            print(json.dumps(asdict(r)))
        return 0
    print("one control cycle = 1 GroupSyncWrite (Goal Position) + 1 GroupSyncRead (Present "
          f"Position), {args.cycles} cycles on the simulated port")
    print(f"{'servos':>6} {'handler':<23} {'bytes':>6} {'minimum':>7} {'pkts':>5} "
          f"{'wire@1M':>8} {'max/s@1M':>8} {'wire@4M':>8} {'max/s@4M':>8} {'host us':>8} "
          f"{'p99 us':>7} {'host/wire@1M':>12} {'@4M':>6}")
    for r in results:
        print(f"{r.servos:>6} {r.handler:<23} {r.bytes_per_cycle:>6.1f} {r.protocol_minimum:>7} "
              f"{r.packets_per_cycle:>5.1f} {r.wire_us_per_cycle['1M']:>6.0f}us "
              f"{r.max_cycles_per_s['1M']:>8.0f} {r.wire_us_per_cycle['4M']:>6.0f}us "
              f"{r.max_cycles_per_s['4M']:>8.0f} {r.host_us_per_cycle:>8.0f} {r.host_us_p99:>7.0f} "
              f"{r.host_share_of_wire['1M']:>11.0%} {r.host_share_of_wire['4M']:>6.0%}")
    print("host us: median SDK encode/decode + HAL time per cycle, the simulated servos' own "
          "time excluded; host/wire: that cost as a share of the cycle's wire time")
    return 0
