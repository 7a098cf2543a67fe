"""`armctl bench control`: what one control cycle costs the host, and how teleop keeps up.

1. **Cycle cost.** The packaged 3-link arm with its three posts plus a desk (4 obstacles), IK
   `dls` with `constraint` avoidance, on the simulated servos through dynamixel-sdk. A cycle is
   read (sync read, decode) → IK step → limits → clearance guard → write (encode, sync write).
   The IK, limits and guard run between the sync read's instruction and its statuses (on a bus
   they overlap the wire), the rest after them; the sum is the host's work either way.
   The time spent inside the simulated servos is measured and subtracted (on hardware that time
   is the servos', not the host's), so what is left is the host's share; it is set against the
   wire time of the cycle's bytes at 1 and 4 Mbaud. The targets sweep a circle through the
   workspace, so the avoidance constraints are active for much of the run.
2. **Teleop.** A paced session (wall clock) on the simulated arm with the screen model rendered
   every 4th cycle: the loop rate achieved, overruns, the redraw rate, and the cycles from a key
   press to a command that moves toward the new target. Then the real curses program in a
   pseudo-terminal with arrow keys arriving, as it reports itself at exit.
3. **Random keys.** 10,000 random presses: goals outside the calibrated range, the closest the arm
   came to an obstacle, crashes, and whether it quit cleanly.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import random
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np

BITS_PER_BYTE = 10
# control.realtime_priority of the paced runs: the loop under SCHED_FIFO where the system allows
# it, as a 1 kHz loop is meant to run (the paced server asks for its own, higher, priority).
PACED_PRIORITY = 10
BAUDS = (1_000_000, 4_000_000)
DESK = {"point": [0.0, -0.23], "normal": [0.0, 1.0]}


def bench_config() -> Any:
    """The packaged arm with a desk under it: 4 obstacles."""
    from armctl.config import default_config
    from armctl.kinematics.obstacles import HalfPlane

    config = default_config()
    desk = HalfPlane(tuple(DESK["point"]), tuple(DESK["normal"]))
    return replace(config, obstacles=(*config.obstacles, desk))


def _timed(fn: Any, bucket: list[float]) -> Any:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            bucket[0] += time.perf_counter() - t0

    return wrapper


def cycle_cost(cycles: int = 3000) -> dict[str, Any]:
    from armctl.control.session import session
    from armctl.errors import SafetyStop
    from armctl.kinematics.targets import Target

    config = bench_config()
    with session(config, "sim") as ctl:
        chain = ctl.joints.port.chain
        sim = [0.0]
        # The simulated servos' own time, subtracted below (on hardware it is the servos'). The
        # loop's parts come from the cycle's public timing (`Cycle.timing`).
        chain.handle = _timed(chain.handle, sim)
        port = ctl.joints.port
        r = 0.17
        ctl.start()
        port.counters.reset()
        host, ik_us, clear_us, sim_us, bus_us, shape_us = (np.empty(cycles) for _ in range(6))
        worst_clearance = math.inf
        for k in range(cycles):
            a = 2 * math.pi * k / 1500
            if k % 25 == 0:
                with contextlib.suppress(SafetyStop):  # points inside a post are refused
                    ctl.set_targets([Target(config.arm.n - 1,
                                            (r * math.cos(a), r * math.sin(a)))])
            s0 = sim[0]
            cyc = ctl.cycle()
            timing = cyc.timing
            sim_us[k] = (sim[0] - s0) * 1e6
            bus_us[k] = (timing.read_s + timing.write_s) * 1e6 - sim_us[k]
            ik_us[k] = timing.ik_s * 1e6
            clear_us[k] = timing.clearance_s * 1e6
            shape_us[k] = timing.shape_s * 1e6
            host[k] = cyc.work_s * 1e6 - sim_us[k]
            worst_clearance = min(worst_clearance, cyc.present_clearance)
        c = port.counters
        per_cycle = (c.tx_bytes + c.rx_bytes) / cycles
        packets = (c.tx_packets + c.rx_packets) / cycles
    wire = {f"{b // 1_000_000}M": per_cycle * BITS_PER_BYTE / b * 1e6 for b in BAUDS}
    med = float(np.median(host))
    return {
        "scene": f"{config.arm.n} links, {len(config.obstacles)} obstacles, "
                 f"{config.control.method} + constraint",
        "cycles": cycles,
        "host_us_median": med,
        "host_us_p99": float(np.percentile(host, 99)),
        "ik_step_us_median": float(np.median(ik_us)),
        "clearance_us_median": float(np.median(clear_us)),
        "bus_us_median": float(np.median(bus_us)),
        "ruckig_us_median": float(np.median(shape_us)),
        "loop_own_us_median": float(np.median(host - ik_us - clear_us - bus_us - shape_us)),
        "sim_servos_us_median": float(np.median(sim_us)),
        "bytes_per_cycle": per_cycle,
        "packets_per_cycle": packets,
        "wire_us_per_cycle": wire,
        "host_share_of_wire": {k: med / v for k, v in wire.items()},
        "min_clearance_mm": worst_clearance * 1000,
    }


def teleop_rates(seconds: float = 3.0) -> dict[str, Any]:
    from armctl.control.session import session
    from armctl.control.teleop import Teleop, render

    config = bench_config()
    rng = random.Random(1)
    redraws: list[float] = []
    latencies: list[int] = []
    with session(config, "sim", realtime=True) as ctl:
        t = Teleop(ctl, config.home(), tolerance=config.control.tolerance)
        for _ in range(50):
            t.tick()
        keys = ["up", "down", "left", "right"]
        start = time.monotonic()
        first = ctl.stats().cycles
        overruns0 = ctl.stats().overruns
        n = 0
        pending: tuple[np.ndarray, int] | None = None
        while time.monotonic() - start < seconds:
            if n % 10 == 0 and pending is None:
                q_before = ctl.q_cmd.copy()
                t.press(rng.choice(keys))
                pending = (q_before, n)
            t.tick()
            n += 1
            if pending is not None and not np.array_equal(ctl.q_cmd, pending[0]):
                latencies.append(n - pending[1])
                pending = None
            if n % 4 == 0:
                t0 = time.perf_counter()
                render(t, 100, 30)
                redraws.append(time.perf_counter() - t0)
        elapsed = time.monotonic() - start
        cycles = ctl.stats().cycles - first
        overruns = ctl.stats().overruns - overruns0
    return {
        "seconds": elapsed,
        "loop_hz": cycles / elapsed,
        "target_hz": config.control.rate_hz,
        "overruns": overruns,
        "redraw_hz": len(redraws) / elapsed,
        "redraw_ms_median": float(np.median(redraws)) * 1e3,
        "key_to_command_cycles_max": max(latencies) if latencies else None,
        "keys": len(latencies),
    }


def teleop_terminal(seconds: float = 3.0) -> dict[str, Any] | None:
    """The real curses program in a pseudo-terminal, 10 arrow keys a second, then `q`: the
    loop rate, overruns and redraw rate it reports at exit (None without a POSIX pty)."""
    import os
    import re
    import select
    import sys

    try:
        import fcntl
        import pty
        import struct
        import termios
    except ImportError:
        return None
    pid, fd = pty.fork()
    if pid == 0:
        os.environ["TERM"] = "xterm"
        os.execv(sys.executable, [sys.executable, "-c", "import sys; from armctl.cli import "
                                  "main; sys.exit(main(sys.argv[1:]))", "teleop"])
    fcntl.ioctl(fd, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
    out = bytearray()

    def pump(duration: float) -> None:
        end = time.monotonic() + duration
        while time.monotonic() < end:
            ready, _, _ = select.select([fd], [], [], 0.02)
            if ready:
                try:
                    out.extend(os.read(fd, 65536))
                except OSError:
                    return

    rng = random.Random(2)
    try:
        deadline = time.monotonic() + 60
        while b"ready:" not in out and time.monotonic() < deadline:
            pump(0.1)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            os.write(fd, rng.choice([b"\x1bOA", b"\x1bOB", b"\x1bOC", b"\x1bOD"]))
            pump(0.1)
        os.write(fd, b"q")
        pump(3.0)
    finally:
        os.waitpid(pid, 0)
        os.close(fd)
    m = re.search(rb"teleop: (\d+) keys, (\d+) cycles at ([\d.]+) Hz, worst cycle ([\d.]+) ms, "
                  rb"(\d+) overruns, (\d+) bus-bound, (\d+) stalled, (\d+) redraws \(([\d.]+) Hz\)",
                  bytes(out))
    if m is None:
        return {"error": bytes(out)[-300:].decode(errors="replace")}
    return {"keys": int(m[1]), "cycles": int(m[2]), "loop_hz": float(m[3]),
            "worst_cycle_ms": float(m[4]), "overruns": int(m[5]), "bus_bound": int(m[6]),
            "stalled": int(m[7]), "redraws": int(m[8]), "redraw_hz": float(m[9])}


def press_random_keys(teleop: Any, presses: int, seed: int,
                      on_cycle: Callable[[Any], None] | None = None) -> tuple[int, float]:
    """A scripted teleop session: `presses` random keys (never `q`), zero to three a cycle,
    torque switched back on half the time it is off so the session is not spent limp. Returns
    the cycles run and the worst present clearance; `on_cycle(cycle)` sees every cycle."""
    from armctl.control.teleop import KEYS

    rng = random.Random(seed)
    keys = [k for k in KEYS if k != "q"]
    worst = math.inf
    sent = cycles = 0
    while sent < presses:
        for _ in range(rng.randint(0, 3)):
            teleop.press(rng.choice(keys))
            sent += 1
        if not teleop.state.torque and rng.random() < 0.5:
            teleop.press("t")
        cyc = teleop.tick()
        cycles += 1
        worst = min(worst, cyc.present_clearance)
        if on_cycle is not None:
            on_cycle(cyc)
    return cycles, worst


def goal_tick_range(ctl: Any) -> tuple[np.ndarray, np.ndarray]:
    """The calibrated tick range of every joint, to check the goals actually sent."""
    cal = ctl.joints.calibration.joints
    return np.array([j.min_tick for j in cal]), np.array([j.max_tick for j in cal])


def random_keys(presses: int = 10_000, seed: int = 10) -> dict[str, Any]:
    from armctl.control.session import session
    from armctl.control.teleop import Teleop

    config = bench_config()
    outside = 0
    worst = math.inf
    crashed = ""
    cycles = 0
    clean = False
    try:
        with session(config, "sim") as ctl:
            t = Teleop(ctl, config.home(), tolerance=config.control.tolerance)
            lo, hi = goal_tick_range(ctl)

            def count_outside(_cyc: Any) -> None:
                nonlocal outside
                goal = ctl.joints.last_goal_ticks
                outside += int(np.any(goal < lo) or np.any(goal > hi))

            cycles, worst = press_random_keys(t, presses, seed, count_outside)
            t.press("q")
            clean = t.state.quit
    except Exception as exc:  # noqa: BLE001 - the point is to report any crash
        crashed = f"{type(exc).__name__}: {exc}"
    return {"presses": presses, "cycles": cycles, "goals_outside_limits": outside,
            "min_clearance_mm": worst * 1000, "margin_mm": config.control.margin * 1000,
            "crash": crashed or None, "clean_exit": clean and not crashed}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("control", help="host cost of a control cycle, teleop rates, random keys")
    p.add_argument("--cycles", type=int, default=3000, help="cycles for the cost (default 3000)")
    p.add_argument("--seconds", type=float, default=3.0,
                   help="length of the paced teleop run (default 3 s)")
    p.add_argument("--presses", type=int, default=10_000,
                   help="random key presses (default 10000)")
    p.add_argument("--paced-rate", type=float, nargs="+", default=[1000.0, 900.0], metavar="HZ",
                   help="control.rate_hz for the runs on `sim serve --pace` at 1 Mbaud (default "
                   "1000, the issue's goal, and 900, a rate the pty's turn-arounds leave room "
                   "for; the breakdown is of the first; 0 skips them)")
    p.add_argument("--paced-priority", type=int, default=PACED_PRIORITY, metavar="N",
                   help="control.realtime_priority of that run (SCHED_FIFO where allowed; "
                   f"default {PACED_PRIORITY}, 0: the normal scheduling)")
    p.add_argument("--paced-read", choices=("fast", "plain"), default="fast",
                   help="how those runs read the positions: FAST SYNC READ (default; one "
                   "status for all servos) or the plain SYNC READ (a status each)")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.set_defaults(func=cmd_bench_control)


def cmd_bench_control(args: argparse.Namespace) -> int:
    from armctl.errors import InputError

    if args.cycles < 10 or not 0 < args.seconds < math.inf or args.presses < 1:
        raise InputError("--cycles must be >= 10, --seconds finite and > 0 and --presses >= 1")
    if not 0 <= args.paced_priority <= 99:
        raise InputError("--paced-priority must be 0..99")
    if any(not (math.isfinite(r) and r >= 0) for r in args.paced_rate):
        raise InputError("--paced-rate must be finite and >= 0 (0 skips the paced runs)")
    paced_rates = [r for r in args.paced_rate if r > 0]
    cost = cycle_cost(args.cycles)
    rates = teleop_rates(args.seconds)
    terminal = teleop_terminal(args.seconds)
    keys = random_keys(args.presses)
    fast = args.paced_read == "fast"
    runs = [paced_bus(args.seconds, r, priority=args.paced_priority, fast=fast)
            for r in paced_rates]
    paced = runs[0] if runs else None
    stages = (paced_stages(args.seconds, paced_rates[0], priority=args.paced_priority,
                           fast=fast) if paced_rates else None)
    if args.json:
        print(json.dumps({"cycle": cost, "teleop": rates, "teleop_terminal": terminal,
                          "random_keys": keys, "paced_bus": paced, "paced_bus_runs": runs,
                          "paced_stages": stages},
                         indent=2))
        return 0
    print(f"control cycle ({cost['scene']}, {cost['cycles']} cycles, simulated servos "
          "subtracted)")
    print(f"  host per cycle   median {cost['host_us_median']:7.1f} µs   p99 "
          f"{cost['host_us_p99']:7.1f} µs   (goal <= 200 µs)")
    print(f"    IK step        median {cost['ik_step_us_median']:7.1f} µs")
    print(f"    Ruckig motion  median {cost['ruckig_us_median']:7.1f} µs")
    print(f"    clearance guard median {cost['clearance_us_median']:6.1f} µs  (command and its "
          "stopping point)")
    print(f"    sync read+write median {cost['bus_us_median']:6.1f} µs  (SDK encode/decode, HAL)")
    print(f"    loop's own     median {cost['loop_own_us_median']:7.1f} µs  (present error and "
          "clearance, log)")
    print(f"  wire per cycle   {cost['bytes_per_cycle']:.0f} bytes, "
          f"{cost['packets_per_cycle']:.0f} packets: " + ", ".join(
              f"{v:.0f} µs at {k}baud (host {cost['host_share_of_wire'][k] * 100:.0f}%)"
              for k, v in cost["wire_us_per_cycle"].items()))
    print(f"  min clearance    {cost['min_clearance_mm']:.1f} mm")
    print(f"teleop (paced, {rates['seconds']:.1f} s): loop {rates['loop_hz']:.1f} Hz of "
          f"{rates['target_hz']:g}, {rates['overruns']} overruns; redraw "
          f"{rates['redraw_hz']:.1f} Hz (render {rates['redraw_ms_median']:.2f} ms); "
          f"key -> command within {rates['key_to_command_cycles_max']} cycle(s) "
          f"over {rates['keys']} keys")
    if terminal is None or "error" in terminal:
        print(f"teleop in a pty: not measured ({(terminal or {}).get('error', 'no pty')})")
    else:
        print(f"teleop in a pty (curses, {terminal['keys']} arrow keys): loop "
              f"{terminal['loop_hz']:.1f} Hz, {terminal['overruns']} overruns, worst cycle "
              f"{terminal['worst_cycle_ms']:.1f} ms; {terminal['redraws']} redraws at "
              f"{terminal['redraw_hz']:.1f} Hz")
    print(f"random keys: {keys['presses']} presses, {keys['cycles']} cycles, "
          f"{keys['goals_outside_limits']} goals outside limits, min clearance "
          f"{keys['min_clearance_mm']:.1f} mm (margin {keys['margin_mm']:.0f}), "
          f"crash: {keys['crash'] or 'none'}, clean exit: {'yes' if keys['clean_exit'] else 'NO'}")
    for run in runs:
        if "error" in run:
            print(f"paced bus: not measured ({run['error'].strip()})")
            continue
        print(f"paced bus (sim serve --pace, {run['baud'] // 1000} kbaud, Return Delay 0, "
              f"rate_hz {run['rate_hz']:g}, {run['read']}, {run['bytes_per_cycle']} bytes a "
              f"cycle): {run['achieved_hz']:.0f} cycles/s, "
              f"{run['share_of_limit'] * 100:.0f}% of the bus's {run['bus_limit_hz']:.0f} "
              f"(sync write + sync read, 91 bytes; {run['wire_limit_hz']:.0f} for "
              f"{run['bytes_per_cycle']}); "
              f"of {run['cycles']} cycles {run['overruns']} overruns (late by the host), "
              f"{run['bus_bound']} bus-bound, {run['stalled']} stalled (the loop kept off the "
              f"processor) (load average {run['load_avg']:.1f}; "
              f"{_scheduling(run)})")
    if stages is None:
        pass
    elif "error" in stages:
        print(f"  where the time goes: not measured ({stages['error']})")
    else:
        print(f"  where a cycle's time goes (a second paced run: {stages['achieved_hz']:.0f} "
              f"cycles/s; {stages['cycles']} cycles matched, {stages['left_out']} with a retry "
              f"left out; median / mean µs): period {stages['period_us_median']:.0f} / "
              f"{stages['period_us_mean']:.0f}")
        print("    " + ", ".join(f"{name.replace('_', ' ')} {stages[name + '_us_median']:.0f} / "
                                 f"{stages[name + '_us_mean']:.0f}" for name in STAGES))
        print("    (bus: line busy + wire; the rest is the host's: wake-ups, the checks and "
              "encoding after the last status, bookkeeping; the IK runs during the wire)")
    return 0


def _scheduling(paced: dict[str, Any]) -> str:
    if paced["realtime"]:
        awake = ", cores kept awake" if paced.get("awake") else ""
        return f"loop under SCHED_FIFO {paced['priority']}{awake}"
    if paced["priority"]:
        return "SCHED_FIFO not allowed here: the normal scheduling"
    return "the normal scheduling"


def paced_bus(seconds: float = 3.0, rate_hz: float = 1000.0,
              baudrate: int = 1_000_000, priority: int = 0, fast: bool = True
              ) -> dict[str, Any]:
    """The loop on `armctl sim serve --pace` (bytes take as long as on the wire, Return Delay
    0) over its pty, at ``rate_hz``: the rate achieved against the bus's theoretical limit (one
    sync write and one plain sync read of 3 servos a cycle, 91 bytes at 10 bits a byte; with
    ``fast`` the loop reads with FAST SYNC READ, 78 bytes, whose own limit is also given), the
    cycles the host made late (``overruns``) and those only the bus did (``bus_bound``;
    `armctl.control.rate`). ``{"error": ...}`` where the server cannot be started or misses
    its statuses."""
    import os
    import re
    import subprocess
    import sys

    from armctl.errors import ArmctlError

    config = bench_config()
    cli = "import sys; from armctl.cli import main; sys.exit(main(sys.argv[1:]))"
    server = subprocess.Popen(
        [sys.executable, "-c", cli, "sim", "serve", "--pace", "--return-delay-us", "0",
         "--baud", str(baudrate)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = server.stdout.readline() if server.stdout else ""
        match = re.search(r"(/dev/pts/\d+)", first)
        if match is None:
            return {"error": (first + (server.stderr.read() if server.poll() is not None
                                       and server.stderr else ""))[-300:]}
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
        try:
            run = _paced_on(config, match[1], baudrate, rate_hz, seconds, priority=priority,
                            fast=fast)
        except ArmctlError as exc:  # a pty server starved of CPU misses its statuses
            return {"error": str(exc)}
    finally:
        server.send_signal(2)
        try:
            server.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.communicate()
    from armctl.bench.bus import protocol_minimum_bytes

    # sync write (3 x 4 bytes) + sync read instruction + 3 statuses: the goal's reference
    limit = baudrate / (BITS_PER_BYTE * protocol_minimum_bytes(3, fast=False))
    used = protocol_minimum_bytes(3, fast=run.fast_read)
    achieved = run.cycles / run.elapsed_s
    return {"rate_hz": rate_hz, "baud": baudrate, "cycles": run.cycles, "achieved_hz": achieved,
            "bus_limit_hz": limit, "share_of_limit": achieved / limit,
            "read": "fast sync read" if run.fast_read else "sync read", "bytes_per_cycle": used,
            "wire_limit_hz": baudrate / (BITS_PER_BYTE * used), "overruns": run.overruns,
            "bus_bound": run.bus_bound, "stalled": run.stalled, "load_avg": load,
            "priority": priority, "realtime": run.realtime, "awake": run.awake}


def _paced_on(config: Any, port: str, baudrate: int, rate_hz: float, seconds: float,
              before_cycle: Callable[[Any], None] | None = None,
              priority: int = 0, fast: bool = True) -> PacedRun:
    """`_paced_run` of ``config`` on ``port`` at ``baudrate`` and ``rate_hz``, with the nominal
    calibration, a 1 ms latency timer (what a tuned USB adapter has),
    ``control.realtime_priority`` ``priority`` and ``bus.fast_sync_read`` ``fast``."""
    import tempfile
    from pathlib import Path

    from armctl.hal.arm import nominal_for
    from armctl.hal.calibration import save_calibration

    with tempfile.TemporaryDirectory() as tmp:
        calib = Path(tmp) / "nominal.yaml"
        save_calibration(nominal_for(config), calib)
        paced = replace(config, calibration=calib,
                        bus=replace(config.bus, port=port, baudrate=baudrate,
                                    latency_timer_ms=1.0, timeout_ms=20.0, fast_sync_read=fast),
                        control=replace(config.control, rate_hz=rate_hz,
                                        realtime_priority=priority))
        return _paced_run(paced, seconds, before_cycle)


class PacedRun(NamedTuple):
    """What a measured stretch of the loop on the paced bus did (`armctl.control.rate`)."""

    cycles: int
    elapsed_s: float
    overruns: int  # late by the host's own work
    bus_bound: int
    stalled: int  # late while the loop's thread was kept off the processor
    realtime: bool  # the loop ran under SCHED_FIFO
    awake: bool  # the cores were kept out of their sleep states
    fast_read: bool  # the positions were read with FAST SYNC READ


def _paced_run(config: Any, seconds: float,
               before_cycle: Callable[[Any], None] | None = None) -> PacedRun:
    """A session on `config` sweeping a circle, measured after its warm-up;
    ``before_cycle(ctl)`` is called before each measured cycle."""
    from armctl.control.session import session
    from armctl.errors import SafetyStop
    from armctl.kinematics.targets import Target

    with session(config) as ctl:
        # The planner's worker plans its warm-up for a second or so, a core's worth of load
        # that is not the loop's steady state: the loop keeps cycling until it is done.
        deadline = time.monotonic() + 30.0
        while not ctl.planner_ready and time.monotonic() < deadline:
            ctl.cycle()
        for _ in range(200):  # settle in: the first cycles pay for page faults
            ctl.cycle()
        before = ctl.stats()
        start = time.monotonic()
        k = 0
        r = 0.17
        while time.monotonic() - start < seconds:
            if k % 250 == 0:
                a = 2 * math.pi * k / 5000
                with contextlib.suppress(SafetyStop):  # points inside a post are refused
                    ctl.set_targets([Target(config.arm.n - 1,
                                            (r * math.cos(a), r * math.sin(a)))])
            if before_cycle is not None:
                before_cycle(ctl)
            ctl.cycle()
            k += 1
        stats = ctl.stats()
        return PacedRun(k, time.monotonic() - start, stats.overruns - before.overruns,
                        stats.bus_bound - before.bus_bound, stats.stalled - before.stalled,
                        stats.realtime, stats.awake,
                        bool(getattr(ctl.joints, "fast_read", False)))


def _traced_server(conn: Any, servos: list[tuple[int, str]], baudrate: int) -> None:
    """A child process: the paced pty server of `sim serve --pace --return-delay-us 0` with its
    timing hook on; sends the pty's path, serves until told to stop, then sends the trace."""
    import threading

    from armctl.sim.chain import SimChain
    from armctl.sim.clock import WallClock
    from armctl.sim.pty_server import PtyServer

    chain = SimChain.from_servos(servos, clock=WallClock(), baudrate=baudrate)
    for servo in chain.servos:
        servo.set_value("Return Delay Time", 0)
    server = PtyServer(chain, pace=True)
    server.trace = []
    conn.send(server.path)

    def wait_for_stop() -> None:
        conn.recv()
        server.stop()

    threading.Thread(target=wait_for_stop, daemon=True).start()
    server.serve_forever(poll_s=0.01)
    conn.send(server.trace)


STAGES = ("server_hears", "line_busy", "wire", "server_late", "client_wakes", "host",
          "after_write")


def paced_stages(seconds: float = 2.0, rate_hz: float = 1000.0,
                 baudrate: int = 1_000_000, priority: int = 0, fast: bool = True
                 ) -> dict[str, Any]:
    """Where one cycle's time goes on the paced pty server (median µs per cycle), from the
    server's timing hook and the client's port writes and reads on one monotonic clock:

    - ``server_hears``: the sync read instruction written -> the server has read it;
    - ``line_busy``: the server's wire still carrying the previous sync write (bus time);
    - ``wire``: instruction and the statuses at 10 bits a byte (bus time);
    - ``server_late``: the last status due -> written (the server's wake-up);
    - ``client_wakes``: the last status written -> the client has read it;
    - ``host``: that read -> the sync write written (the last status decoded, the alerts and
      the range checked, the goals encoded; the IK, the motion and the guard ran while the
      statuses were on the wire, between the instruction and the first status read);
    - ``after_write``: the sync write -> the next sync read instruction (log, rate keeping).

    The stages of a cycle add up to its period; only ``line_busy`` and ``wire`` are the bus's.
    """
    import multiprocessing

    from armctl.errors import ArmctlError

    config = bench_config()
    ctx = multiprocessing.get_context("spawn")
    here, there = ctx.Pipe()
    child = ctx.Process(target=_traced_server, daemon=True,
                        args=(there, [(s.id, s.model.name) for s in config.servos], baudrate))
    child.start()
    writes: list[tuple[float, int]] = []
    reads: list[tuple[float, int]] = []
    marks: list[tuple[int, int]] = []
    trace: list[tuple[str, float, float]] = []
    try:
        if not here.poll(60):
            return {"error": "the paced server did not start"}
        path = here.recv()

        def mark(ctl: Any) -> None:
            """Time-stamp the port's writes and reads (from the first measured cycle on)."""
            port = ctl.joints.port
            if not marks:
                write, read = port.writePort, port.readPort

                def timed_write(packet: Any) -> int:
                    writes.append((time.perf_counter(), len(packet)))
                    return write(packet)

                def timed_read(length: int) -> bytes:
                    data = read(length)
                    if data:
                        reads.append((time.perf_counter(), len(data)))
                    return data

                port.writePort, port.readPort = timed_write, timed_read
            marks.append((len(writes), len(reads)))

        try:
            run = _paced_on(config, path, baudrate, rate_hz, seconds, mark, priority, fast)
        except ArmctlError as exc:
            return {"error": str(exc)}
    finally:
        here.send("stop")
        if here.poll(30):
            trace = here.recv()
        child.join(10)
        if child.is_alive():
            child.kill()
    out = _stages(writes, reads, marks, trace)
    if "error" not in out:  # the rate over every cycle, the ones left out (retries) included
        # (the last cycle has no next one to end it, so it is never matched)
        out.update(achieved_hz=run.cycles / run.elapsed_s,
                   left_out=run.cycles - 1 - out["cycles"])
    return out


def _stages(writes: list[tuple[float, int]], reads: list[tuple[float, int]],
            marks: list[tuple[int, int]], trace: list[tuple[str, float, float]]
            ) -> dict[str, Any]:
    """Match the client's writes and reads of each cycle with the server's trace."""
    import bisect
    import os

    ins = [(a, b) for kind, a, b in trace if kind == "in"]
    outs = [(a, b) for kind, a, b in trace if kind == "out"]
    in_at = [a for a, _ in ins]
    out_written = [b for _, b in outs]
    rows: dict[str, list[float]] = {k: [] for k in STAGES}
    periods = []
    for (w0, r0), (w1, r1) in zip(marks, marks[1:], strict=False):
        if w1 - w0 != 2 or r1 == r0 or w1 >= len(writes):  # a retry or the last cycle
            continue
        w_read, w_write, w_next = writes[w0][0], writes[w0 + 1][0], writes[w1][0]
        last_read = reads[r1 - 1][0]
        i = bisect.bisect_left(in_at, w_read)
        j = bisect.bisect_right(out_written, last_read) - 1
        if i >= len(ins) or j < 0 or outs[j][1] < ins[i][0]:
            continue
        received, start = ins[i]
        due, written = outs[j]
        parts = (received - w_read, start - received, due - start, written - due,
                 last_read - written, w_write - last_read, w_next - w_write)
        for key, value in zip(STAGES, parts, strict=True):
            rows[key].append(value * 1e6)
        periods.append((w_next - w_read) * 1e6)
    if not periods:
        return {"error": "no cycle could be matched with the server's trace"}
    out: dict[str, Any] = {"cycles": len(periods),
                           "load_avg": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
                           "period_us_median": float(np.median(periods)),
                           "period_us_mean": float(np.mean(periods))}
    out.update({f"{k}_us_median": float(np.median(v)) for k, v in rows.items()})
    out.update({f"{k}_us_mean": float(np.mean(v)) for k, v in rows.items()})
    return out
