# The default arm armctl uses when no --config is given (`armctl demo`, `armctl teleop`).
# Three XL430-W250 links on the simulated bus; two posts stand between the folded arm and the
# space in front of it, so reaching forward means bending around them.
# Copy config/xl430_3link.yaml (the documented version of this file) to describe your own arm.
name: default_arm
arm:
  base: [0.0, 0.0]
  links:
    - {name: upper, length: 0.10, limits: [-2.6, 2.6], radius: 0.008}
    - {name: fore,  length: 0.10, limits: [-2.6, 2.6], radius: 0.008}
    - {name: hand,  length: 0.06, limits: [-2.6, 2.6], radius: 0.006}
obstacles:
  - {center: [0.16, 0.06], radius: 0.025}
  - {center: [0.05, -0.16], radius: 0.03}
  - {center: [-0.12, 0.10], radius: 0.02}
servos:
  - {id: 1, model: XL430-W250}
  - {id: 2, model: XL430-W250}
  - {id: 3, model: XL430-W250}
bus:
  port: sim
  baudrate: 1000000
  protocol: 2.0
  latency_timer_ms: 1   # no USB adapter on the simulated bus; a lost status costs 4 ms, not 34
  retries: 3
control:
  rate_hz: 100
  max_speed: 1.5
  max_accel: 8.0
  max_jerk: 50.0      # rad/s^3: the commanded motion is jerk-limited (Ruckig) to this
  method: dls
  avoidance: constraint
  margin: 0.01
  on_exit: hold
  home: [0.3, 1.2, 0.8]
calibration: null   # the simulated arm uses the nominal calibration
