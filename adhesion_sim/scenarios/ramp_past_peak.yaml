name: ramp_past_peak
description: >-
  The Case 2 ramp continued past the dry adhesion peak (mu* = 0.298, T_m about 17.6 kN*m at
  8.8 s) into wheel slip.
duration: 10.5
n_axles: 1
publish_rate: 1000.0
initial_speed: 10.0
torque: {type: ramp, start: 0.0, rate: 2000.0}
rail: {initial: dry}
