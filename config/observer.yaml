# Observer parameters for the simulator's default vehicle (HXD1-like heavy-haul locomotive).
# The four physical parameters suffice; everything else has a documented default.
adhesion_observer:
  ros__parameters:
    motor_inertia: 40.0     # J_m [kg m^2] at the motor shaft (rotor + reflected wheelset)
    gear_ratio: 2.6         # R_g [-]
    wheel_radius: 0.625     # r [m]
    axle_load: 25000.0      # W [kg]
