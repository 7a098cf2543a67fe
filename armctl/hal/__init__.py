"""Hardware abstraction: Dynamixel servos through dynamixel-sdk (Protocol 2.0 and 1.0), in radians.

- `armctl.hal.arm`: `connect(config, port=None) -> JointArm`, the joint-level arm (one sync read
  and one sync write per control cycle, clamped goals, torque, watchdog, status);
- `armctl.hal.calibration`: zero tick, direction and safe range per joint, rad <-> ticks, the file;
- `armctl.hal.calibrate`: the interactive procedure behind `armctl calibrate`;
- `armctl.hal.bus`: registers over the SDK with bounded retries and decoded hardware errors;
- `armctl.hal.port`: `open_port(name, ...)`, a serial device or the simulated bus ("sim");
- `armctl.hal.stuffing`: detection and correction of dynamixel-sdk 4.1.0's byte-stuffing defects.
- `armctl.hal.protocol1`: what Protocol 1.0 servos (AX, MX-P1) do differently, behind `Bus` and
  `JointArm` (`bus.protocol: 1.0`);
- `armctl.hal.discovery`, `armctl.hal.setup`, `armctl.hal.doctor`: finding servos at any baud
  rate and protocol, `armctl setup` and `armctl doctor`.
"""
