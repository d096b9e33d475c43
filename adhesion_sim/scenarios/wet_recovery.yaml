name: wet_recovery
description: >-
  Wet rail (peak 0.10 at 1.0 m/s creep): T_m rises to 7000 N*m (demand 0.119), so the axle
  slips; at 1.25 s the driver cuts torque to 3000 N*m, the wheel decelerates back over the peak
  and re-adheres, then torque is raised again to 5000 N*m (below the wet limit).
duration: 5.0
n_axles: 1
publish_rate: 1000.0
initial_speed: 10.0
torque:
  type: piecewise_linear
  points: [[0.0, 0.0], [1.0, 7000.0], [1.25, 7000.0], [1.35, 3000.0], [2.5, 3000.0],
           [3.5, 5000.0], [5.0, 5000.0]]
rail: {initial: wet}
