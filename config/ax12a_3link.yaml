# A 3-link planar arm of ROBOTIS AX-12A servos, the classic classroom Dynamixel, on Protocol 1.0.
# Same layout as config/xl430_3link.yaml, which documents every key; this file shows what differs
# for Protocol 1.0 servos (see the README, "Protocol 1.0 servos"):
# - bus.protocol: 1.0. AX servos have no SYNC READ and no BULK READ, so each control cycle is one
#   SYNC WRITE of Goal Position and one READ per servo (MX servos on Protocol 1.0: one BULK READ).
# - AX positions are 10 bits over 300 degrees (0..1023, zero at 512): a joint turns at most
#   +-150 degrees (+-2.618 rad), and the calibrated range is what the CW/CCW Angle Limits get.
# - There is no servo watchdog in Protocol 1.0: if the host dies, the servos hold their last goal
#   (inside the calibrated range) with Torque Limit = Max Torque. on_exit and Ctrl-C/SIGTERM
#   handling are what end a run; lower Max Torque (EEPROM 14) to bound how hard a servo pushes.
# - New AX-12A servos come as ID 1 at 1 Mbaud: `armctl setup --config config/ax12a_3link.yaml`
#   gives each its ID and baud rate, one servo connected at a time; `armctl doctor` checks it all.
# Relative paths in this file are relative to THIS file's directory.

name: ax12a_3link

arm:
  base: [0.0, 0.0]
  links:                     # AX-12A brackets: a bit longer than the XL430 arm's links
    - {name: upper, length: 0.11, limits: [-2.45, 2.45], radius: 0.012}
    - {name: fore,  length: 0.10, limits: [-2.2, 2.2], radius: 0.012}
    - {name: hand,  length: 0.07, limits: [-2.0, 2.0], radius: 0.010}

obstacles:
  - {center: [-0.13, 0.12], radius: 0.025}         # a post behind the arm, on the left
  - {point: [0.0, -0.14], normal: [0.0, 1.0]}      # the desk edge: keep above y = -0.14

servos:                      # one per link, in link order
  - {id: 1, model: AX-12A}   # AX-12A, AX-18A, or MX-28/MX-64/MX-106 on Protocol 1.0 firmware
  - {id: 2, model: AX-12A}
  - {id: 3, model: AX-12A}

bus:
  port: sim                  # `sim` (simulated AX-12A servos speaking Protocol 1.0) or /dev/ttyUSB0
  baudrate: 1000000          # the AX-12A's factory rate; must match the servos' Baud Rate (4)
  protocol: 1.0              # AX and MX-P1 servos; the models above must be Protocol 1.0 models
  latency_timer_ms: 1        # after tuning the adapter (see README); the FTDI default is 16
  timeout_ms: 2.0
  retries: 3

control:
  rate_hz: 100               # 3 READs + 1 SYNC WRITE a cycle: ~0.7 ms on the wire at 1 Mbaud
  max_speed: 1.5             # rad/s per joint; also the servos' Moving Speed (AX-12A: 6.2 max)
  max_accel: 6.0             # rad/s^2 per joint (AX servos take no acceleration limit of their own)
  method: dls
  avoidance: constraint
  margin: 0.01
  on_exit: hold              # hold (torque stays on) or torque_off
  home: [0.3, 1.1, 0.8]

calibration: ../calib/ax12a_3link.yaml   # written by `armctl calibrate`
