name: noisy_sensors
description: >-
  Paper Case 2 measured by a 4096-count encoder and a torque signal with 1 % RMS noise.
duration: 6.0
n_axles: 1
publish_rate: 1000.0
initial_speed: 10.0
torque: {type: ramp, start: 0.0, rate: 2000.0}
rail: {initial: dry}
sensors: {encoder_counts: 4096, torque_noise_relative: 0.01, seed: 7}
