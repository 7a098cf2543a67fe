# A 3-link planar arm of ROBOTIS XL430-W250 servos: the documented example arm config.
# Copy it, edit it for your arm, then run `armctl calibrate --config <your file>`.
#
# Units: metres, radians, seconds. x forward, y left, angles counter-clockwise positive.
# Relative paths in this file (calibration, control.log) are relative to THIS file's directory.
# Every key is checked: a typo is an error that names the file, the key and a close match.

name: xl430_3link            # used in messages and as the calibration's arm name

arm:                         # the same section problem files use (docs/reference.md)
  base: [0.0, 0.0]           # where the first joint sits
  links:                     # parents before children; joint i rotates link i
    - {name: upper, length: 0.10, limits: [-2.6, 2.6], radius: 0.008}   # radius: half thickness
    - {name: fore,  length: 0.10, limits: [-2.6, 2.6], radius: 0.008}
    - {name: hand,  length: 0.06, limits: [-2.6, 2.6], radius: 0.006}

obstacles:                   # circles, half-planes and thick segments (docs/reference.md)
  - {center: [0.16, 0.06], radius: 0.025}          # a post in front of the arm
  - {center: [-0.12, 0.10], radius: 0.02}          # a post behind it, on the left
  - {point: [0.0, -0.12], normal: [0.0, 1.0]}      # the desk edge: keep above y = -0.12

servos:                      # one per link, in link order
  - {id: 1, model: XL430-W250}   # model: any name from dynamixel-sdk's control tables
  - {id: 2, model: XL430-W250}
  - {id: 3, model: XL430-W250}

bus:
  port: sim                  # `sim` (simulated servos) or a device, e.g. /dev/ttyUSB0, COM3
  baudrate: 1000000          # must match the servos' Baud Rate (8) register
  protocol: 2.0              # only Protocol 2.0
  latency_timer_ms: 16       # the USB adapter's latency timer; 1 after tuning it (see README)
  timeout_ms: 2.0            # slack added to every status timeout
  retries: 3                 # extra tries after a lost status before giving up
  fast_sync_read: true       # one status packet for all servos where they answer it (FW 45+)

control:
  rate_hz: 100               # control loop rate
  max_speed: 1.5             # rad/s per joint, the commanded motion's limit
  max_accel: 8.0             # rad/s^2 per joint
  max_jerk: 50.0             # rad/s^3 per joint: how fast acceleration may change (smoothness)
  # The host shapes the motion: every cycle the IK's goal goes through a jerk-limited, time-
  # optimal trajectory (Ruckig) within these three limits. The servos' own Profile Velocity and
  # Acceleration are set 20x looser, so they track the stream instead of re-shaping it, yet a
  # goal that jumps is still moved to at a bounded speed.
  method: dls                # IK: transpose, pinv, dls or sdls
  avoidance: constraint      # constraint, nullspace or none
  margin: 0.01               # m kept between every link and every obstacle
  damping: 0.05              # m, the damped least squares lambda
  tolerance: 0.001           # m, a target counts as reached within this
  on_exit: hold              # hold (torque stays on) or torque_off
  home: [0.3, 1.2, 0.8]      # rad per link, for `armctl home`
  log: null                  # a CSV path to log every control cycle, or null

calibration: ../calib/xl430_3link.yaml   # written by `armctl calibrate`
