name: case2_torque_ramp
description: >-
  Paper Case 2: dry rail throughout, T_m rising from 0 at 2000 N*m/s; the axle stays in the
  creep (stable) region, mu grows linearly.
duration: 6.0
n_axles: 1
publish_rate: 1000.0
initial_speed: 10.0
torque: {type: ramp, start: 0.0, rate: 2000.0}
rail: {initial: dry}
