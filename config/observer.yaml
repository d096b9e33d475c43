# Observer parameters for the simulator's default vehicle (HXD1-like heavy-haul locomotive).
# The four physical parameters suffice; everything else has a documented default.
# Keyed '/**' so the file applies to the observer under any node name or namespace
# (-r __ns:=/loco1, -r __node:=obs_b); key it by the node's full name to address one node.
/**:
  ros__parameters:
    motor_inertia: 40.0     # J_m [kg m^2] at the motor shaft (rotor + reflected wheelset)
    gear_ratio: 2.6         # R_g [-]
    wheel_radius: 0.625     # r [m]
    axle_load: 25000.0      # W [kg]
