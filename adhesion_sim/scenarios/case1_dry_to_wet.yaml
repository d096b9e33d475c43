name: case1_dry_to_wet
description: >-
  Paper Case 1: dry rail, constant T_m = 6500 N*m (mu about 0.11); the leading axle runs onto
  wet rail at 2.5 s, whose peak (0.10) is below the demand, so the axle slips.
duration: 5.0
n_axles: 1
publish_rate: 1000.0
initial_speed: 10.0
adhesion_model: exponential
torque: {type: ramp, start: 0.0, rate: 65000.0, max: 6500.0}
rail:
  initial: dry
  blend_length: 0.5
  changes:
    - {condition: wet, at_time: 2.5}
