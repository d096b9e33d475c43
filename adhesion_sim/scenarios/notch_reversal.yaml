name: notch_reversal
description: >-
  A notch wound down and straight back up (a driver or speed governor holding the line speed):
  four axles at 9069 N*m (mu 0.15, dry peak 0.30) from 28 m/s, the torque ramped down to a
  tenth over 1.8 s and back up over 1.8 s. At the reversal the estimated load torque lags the
  motor torque, which reads as a wheel acceleration; the rail stays dry and every axle deep in
  the stable region, so the flag must never rise (found by the fleet survey, session 5).
duration: 8.0
n_axles: 4
publish_rate: 1000.0
initial_speed: 28.0
vehicle: {train_mass_per_axle: 120000.0}
torque:
  type: piecewise_linear
  points: [[0.0, 9069.0], [2.0, 9069.0], [3.8, 907.0], [5.6, 9069.0], [8.0, 9069.0]]
rail: {initial: dry}
sensors: {encoder_counts: 4096, torque_noise_relative: 0.005, seed: 1}
