name: six_axles
description: >-
  Co'Co' locomotive, six axles 2 m apart, T_m = 6500 N*m each (mu about 0.11). A wet patch
  from 30 m passes under every axle in turn; axles 5 and 6 also meet an oily (contaminated)
  patch at 2.0 s and slip.
duration: 5.0
n_axles: 6
publish_rate: 1000.0
initial_speed: 12.0
torque: {type: ramp, start: 0.0, rate: 30000.0, max: 6500.0}
rail:
  initial: dry
  blend_length: 0.5
  changes:
    - {condition: wet, at_position: 30.0}
    - {condition: contaminated, at_time: 2.0, axles: [axle_5_motor_joint, axle_6_motor_joint]}
