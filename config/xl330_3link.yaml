# A 3-link planar arm of ROBOTIS XL330-M288 servos (5 V, lighter and faster than the XL430).
# Same layout as config/xl430_3link.yaml, which documents every key; this file shows the changes
# for a smaller arm: shorter links, a servo mounted the other way round (see its calibration,
# direction -1), and a 4 Mbaud bus.
# Relative paths in this file are relative to THIS file's directory.

name: xl330_3link

arm:
  links:
    - {name: upper, length: 0.08, limits: [-2.4, 2.4], radius: 0.006}
    - {name: fore,  length: 0.08, limits: [-2.4, 2.4], radius: 0.006}
    - {name: hand,  length: 0.05, limits: [-2.2, 2.2], radius: 0.005}

obstacles:
  - {center: [0.12, 0.06], radius: 0.02}
  - {center: [-0.04, 0.15], radius: 0.02}
  - {from: [-0.10, -0.10], to: [0.20, -0.10], radius: 0.005}   # a rail along the desk

servos:
  - {id: 11, model: XL330-M288}
  - {id: 12, model: XL330-M288}
  - {id: 13, model: XL330-M288}

bus:
  port: sim
  baudrate: 4000000
  latency_timer_ms: 1
  retries: 3

control:
  rate_hz: 100
  max_speed: 2.0
  max_accel: 10.0
  max_jerk: 50.0        # rad/s^3: the commanded motion is jerk-limited (Ruckig) to this
  method: dls
  avoidance: constraint
  margin: 0.008
  on_exit: torque_off
  home: [0.4, 1.1, 0.7]

calibration: ../calib/xl330_3link.yaml
