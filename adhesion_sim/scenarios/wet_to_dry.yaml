name: wet_to_dry
description: >-
  Wet rail (peak 0.10): steady pull at 5000 N*m (mu 0.083), a notch to 6200 N*m (mu 0.103)
  at 2.0 s makes the axle slip; dry rail (peak 0.30) arrives abruptly at 2.6 s and the wheel
  re-adheres under the same torque. The flag must rise on the slip and clear after the
  re-adhesion on dry rail.
duration: 6.0
n_axles: 1
publish_rate: 1000.0
initial_speed: 10.0
torque:
  type: piecewise_linear
  points: [[0.0, 0.0], [0.5, 5000.0], [2.0, 5000.0], [2.05, 6200.0], [6.0, 6200.0]]
rail:
  initial: wet
  changes:
    - {condition: dry, at_time: 2.6}
