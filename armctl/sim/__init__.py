"""Simulated Dynamixel servos that speak Protocol 2.0 (and, for AX/MX-P1, 1.0) byte for byte.

    from armctl.sim import SimChain, SimPortHandler
    chain = SimChain.from_servos([(1, "XL430-W250"), (2, "XL430-W250")], positions=[2048, 2048])
    port = SimPortHandler(chain)          # a dynamixel_sdk.PortHandler; use it with PacketHandler
    port.clock.sleep(1.0)                 # simulated time: motion integrates up to clock.now()

The simulator replaces the servos, not the code above them; it never imports kinematics, hal or
control.
"""

from __future__ import annotations

from armctl.sim.chain import SimChain, StatusReply
from armctl.sim.clock import SimClock, WallClock
from armctl.sim.faults import Faults
from armctl.sim.hand import Hand
from armctl.sim.port import PortCounters, SimPortHandler
from armctl.sim.servo import SimServo

__all__ = [
    "Faults",
    "Hand",
    "PortCounters",
    "SimChain",
    "SimClock",
    "SimPortHandler",
    "SimServo",
    "StatusReply",
    "WallClock",
]
