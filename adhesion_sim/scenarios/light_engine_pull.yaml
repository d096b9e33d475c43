name: light_engine_pull
description: >-
  Issue #10 reproduction 1: a light engine (train mass per axle = axle load, 25 t) pulls at a
  constant 6500 N*m (mu 0.11, dry peak 0.30) from 15 m/s for 20 s. It accelerates at about
  1 m/s^2, four times a loaded train; the axle stays deep in the stable region throughout, so
  the flag must never rise.
duration: 20.0
n_axles: 1
publish_rate: 1000.0
initial_speed: 15.0
vehicle: {train_mass_per_axle: 25000.0}
torque: {type: constant, value: 6500.0}
rail: {initial: dry}
