# armctl calibration of arm 'ax12a_3link'; written by `armctl calibrate`.
# angle = direction * (tick - zero_tick) * rad_per_tick; ticks are the truth,
# min_rad/max_rad repeat the range in link radians for reading.
arm: ax12a_3link
joints:
- link: upper
  id: 1
  model: AX-12A
  model_number: 12
  zero_tick: 507
  direction: 1
  min_tick: 17
  max_tick: 997
  min_rad: -2.507951
  max_rad: 2.507951
- link: fore
  id: 2
  model: AX-12A
  model_number: 12
  zero_tick: 519
  direction: -1
  min_tick: 79
  max_tick: 959
  min_rad: -2.252038
  max_rad: 2.252038
- link: hand
  id: 3
  model: AX-12A
  model_number: 12
  zero_tick: 511
  direction: 1
  min_tick: 111
  max_tick: 911
  min_rad: -2.047307
  max_rad: 2.047307
