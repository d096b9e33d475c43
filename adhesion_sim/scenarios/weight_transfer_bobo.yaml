name: weight_transfer_bobo
description: >-
  Bo-Bo locomotive, four axles, weight transfer under traction (vehicle.load_transfer, kg per
  kN of the total adhesion force: body pitch 5, bogie 3.3): T_m ramps to 12000 N*m per axle on
  dry rail, about 200 kN in all, so the leading axle unloads by about 1.7 t (7 %) and the
  trailing one loads as much; then a wet patch from 30 m, which the unloaded leading axle
  meets first. The observer, given the static axle load, reads mu high on the unloaded axles
  and low on the loaded ones.
duration: 3.8
n_axles: 4
publish_rate: 1000.0
initial_speed: 8.0
vehicle:
  load_transfer: [-8.3, -1.7, 1.7, 8.3]
torque: {type: ramp, start: 0.0, rate: 20000.0, max: 12000.0}
rail:
  initial: dry
  blend_length: 0.5
  changes:
    - {condition: wet, at_position: 30.0}
