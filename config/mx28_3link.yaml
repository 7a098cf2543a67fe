# A 3-link planar arm of ROBOTIS MX-28 servos on their Protocol 1.0 firmware (MX-28T/AR as
# shipped). Same layout as config/xl430_3link.yaml, which documents every key; see
# config/ax12a_3link.yaml for what Protocol 1.0 changes. What differs from the AX-12A arm:
# - MX servos answer BULK READ: a control cycle is one SYNC WRITE and one BULK READ, 57 bytes for
#   three servos at 1 Mbaud (`armctl bench bus`), with one status round trip like Protocol 2.0.
# - Positions are 12 bits over 360 degrees (0..4095, zero at 2048), like the X series.
# - New MX-28 come as ID 1 at 57600 baud; `armctl setup` gives each its ID and 1 Mbaud. An MX-28
#   flashed with Protocol 2.0 firmware is model MX-28 on `protocol: 2.0` instead.
# Relative paths in this file are relative to THIS file's directory.

name: mx28_3link

arm:
  base: [0.0, 0.0]
  links:
    - {name: upper, length: 0.12, limits: [-2.6, 2.6], radius: 0.012}
    - {name: fore,  length: 0.11, limits: [-2.6, 2.6], radius: 0.012}
    - {name: hand,  length: 0.07, limits: [-2.4, 2.4], radius: 0.010}

obstacles:
  - {center: [-0.14, 0.12], radius: 0.025}         # a post behind the arm, on the left
  - {point: [0.0, -0.15], normal: [0.0, 1.0]}      # the desk edge: keep above y = -0.15

servos:
  - {id: 1, model: MX-28}    # on a Protocol 1.0 bus, MX-28 is the MX-28-P1 control table
  - {id: 2, model: MX-28}
  - {id: 3, model: MX-28}

bus:
  port: sim                  # `sim` (simulated MX-28 servos speaking Protocol 1.0) or /dev/ttyUSB0
  baudrate: 1000000
  protocol: 1.0
  latency_timer_ms: 1        # after tuning the adapter (see README); the FTDI default is 16
  retries: 3

control:
  rate_hz: 100
  max_speed: 2.0             # rad/s per joint; also the servos' Moving Speed (MX-28: 5.8 max)
  max_accel: 8.0
  method: dls
  avoidance: constraint
  margin: 0.01
  on_exit: hold
  home: [0.3, 1.1, 0.8]

calibration: ../calib/mx28_3link.yaml   # written by `armctl calibrate`
