# armctl calibration of arm 'mx28_3link'; written by `armctl calibrate`.
# angle = direction * (tick - zero_tick) * rad_per_tick; ticks are the truth,
# min_rad/max_rad repeat the range in link radians for reading.
arm: mx28_3link
joints:
- link: upper
  id: 1
  model: MX-28-P1
  model_number: 29
  zero_tick: 2040
  direction: 1
  min_tick: 332
  max_tick: 3748
  min_rad: -2.620679
  max_rad: 2.620679
- link: fore
  id: 2
  model: MX-28-P1
  model_number: 29
  zero_tick: 2061
  direction: 1
  min_tick: 353
  max_tick: 3769
  min_rad: -2.620679
  max_rad: 2.620679
- link: hand
  id: 3
  model: MX-28-P1
  model_number: 29
  zero_tick: 2052
  direction: -1
  min_tick: 455
  max_tick: 3649
  min_rad: -2.450366
  max_rad: 2.450366
