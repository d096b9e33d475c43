# Online wheel-rail adhesion estimate of every observed axle at one sample instant.
# Parallel arrays, one entry per axle, in the order of joint_names (like sensor_msgs/JointState).
# Units follow REP-103 (SI). Torques are referred to the motor shaft.

# stamp = the stamp of the joint_states sample this estimate was computed from.
std_msgs/Header header

# Axle (motor) joint names, e.g. "axle_1_motor_joint".
string[] joint_names

# Adhesion coefficient mu = R_g * T_L / (W g r), paper eq. (9) [dimensionless].
float64[] mu
# Time derivative d(mu)/dt, paper eq. (10) [1/s].
float64[] mu_dot
# Estimated motor load torque T_L [N*m].
float64[] load_torque
# Estimated time derivative of the load torque dT_L/dt [N*m/s].
float64[] load_torque_dot
# Estimated motor shaft speed omega [rad/s].
float64[] motor_speed

# True while the axle is at or past the adhesion peak (estimated slope d(mu)/dv_s <= 0):
# a traction controller should stop raising, or reduce, torque. See docs/flag.md.
bool[] peak
# True once the observer has converged and its residual is within bounds; when false the
# numbers above must not be used for control.
bool[] valid
