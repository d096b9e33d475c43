# Ground truth of the wheel-rail simulator (adhesion_sim) at one sample instant.
# Parallel arrays, one entry per axle, in the order of joint_names. SI units (REP-103);
# torques at the motor shaft.

std_msgs/Header header
string[] joint_names

# True adhesion coefficient mu(v_s) [dimensionless] and its time derivative [1/s].
float64[] mu
float64[] mu_dot
# True motor load torque T_L = F_s r / R_g, paper eq. (4) [N*m], and its derivative [N*m/s].
float64[] load_torque
float64[] load_torque_dot
# Motor electromagnetic torque T_m applied (noise-free) [N*m].
float64[] motor_torque
# Motor shaft angle theta [rad] (noise-free) and speed omega [rad/s].
float64[] motor_angle
float64[] motor_speed
# Wheel peripheral speed v_d = omega r / R_g [m/s].
float64[] wheel_speed
# Creep speed v_s = v_d - v_t, paper eq. (1) [m/s].
float64[] creep_speed
# Slope of the adhesion-creep curve d(mu)/d(v_s) at the operating point [s/m];
# <= 0 means at or past the adhesion peak.
float64[] slope
# Peak adhesion coefficient of the rail under this axle right now [dimensionless].
float64[] mu_max
# Rail condition under each axle, e.g. "dry", "wet", or "dry->wet" while blending.
string[] rail_condition

# Train speed v_t, paper eq. (6) [m/s] (one train: a scalar).
float64 train_speed
