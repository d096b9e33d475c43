name: braking_onto_wet
description: >-
  Issue #10 reproduction 2: electric braking from 20 m/s, T_m to -7000 N*m by 0.2 s (mu -0.12,
  dry peak 0.30), wet rail (peak 0.10) from 2.0 s, so the wheel slides; the brake is eased to
  -2000 N*m from 2.4 s to 2.45 s and the wheel re-adheres. The flag must rise on the slide
  (sign-symmetric) and clear after re-adhesion.
duration: 5.0
n_axles: 1
publish_rate: 1000.0
initial_speed: 20.0
torque:
  type: piecewise_linear
  points: [[0.0, 0.0], [0.2, -7000.0], [2.4, -7000.0], [2.45, -2000.0], [5.0, -2000.0]]
rail:
  initial: dry
  changes:
    - {condition: wet, at_time: 2.0}
