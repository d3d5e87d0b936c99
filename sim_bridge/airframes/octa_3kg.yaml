# Generic 3 kg octocopter: ArduPilot SITL's default multicopter model flown as `sim_vehicle.py --model octa`
# (FRAME_CLASS 3, FRAME_TYPE 0 = octo PLUS, as the recorded SITL session in shared/reference reports).
# Unit in every name, source on every line:
#   [sf] ArduPilot libraries/SITL/SIM_Frame.h default_model and SIM_Frame.cpp Frame::init / octa_motors
#   [sm] ArduPilot libraries/SITL/SIM_Motor.cpp Motor::setup_params / calculate_forces / calc_thrust
#   [ap] ArduPilot AP_Math GRAVITY_MSS
#   [g]  a guess, stated as such
# SITL has no rotor speed: its motor turns a command c in 0..1 into thrust T_max*((1-e)c + e*c^2), e = MOT_THST_EXPO
# 0.65, which ArduPilot's thrust linearisation undoes, so the autopilot's throttle is a thrust fraction, as here.
# Hover throttle here = m*g / (8 * k_thrust * omega_max^2) = 0.39, SITL's hoverThrOut.
name: Generic 3 kg octocopter (ArduPilot SITL octa, plus)
mass_kg: 3.0  # [sf] default_model.mass
inertia_diag_kgm2: [0.02296875, 0.02296875, 0.0459375]  # [sf] Frame::init without moment_inertia: Ixx = m*0.25*(d/2)^2, Izz = m*0.5*(d/2)^2, d = 0.35 m
gravity_mpss: 9.80665  # [ap] GRAVITY_MSS
n_rotors: 8  # [sf] Frame("octa", 8, octa_motors)
arm_length_m: 0.35  # [sm] motor position = (cos a, sin a) * diagonal_size, default_model.diagonal_size 0.35 m
# [sf] octa_motors, ArduPilot's motor order 1..8: 0, 180, 45, 135, -45, -135, -90, 90 deg (clockwise from the nose)
arm_angle_frd_rad: [0.0, 3.141592653589793, 0.7853981633974483, 2.356194490192345, -0.7853981633974483, -2.356194490192345, -1.5707963267948966, 1.5707963267948966]  # [sf] octa_motors angles
yaw_torque_sign: [-1, -1, 1, 1, 1, 1, -1, -1]  # [sf] octa_motors AP_MOTORS_MATRIX_YAW_FACTOR_CW = -1, CCW = +1 (torque about z down)
k_thrust_ns2: 1.1641322412155744e-5  # [sf] m*g / (8 * hoverThrOut 0.39 * omega_max^2): 9.43 N per rotor at omega_max
# [sm] yaw torque = 0.05 * diagonal_size * thrust * c; at the hover command c = 0.551 (e 0.65) that is 0.00964 m * thrust
k_drag_nms2: 1.1221502253882042e-7  # [sm] 0.05 * 0.35 * 0.5508 * k_thrust (constant here, linear in c in SITL)
rotor_speed_max_radps: 900.0  # [g] ~8600 rpm for a ~10-inch prop; only scales k_thrust (SITL has no rotor speed)
motor_time_constant_s: 0.01  # [g] SITL's motor is almost instant (slew_max 150/s: full range in 7 ms)
# body drag against the air, body axes: F = -(lin * v_rel + quad * |v_rel| * v_rel) per axis
drag_linear_ns_per_m: [0.745, 0.745, 0.745]  # [sm] momentum drag at hover: 8 * mdrag_coef 0.2 * sqrt(1.225 * 0.385/8 m^2) * sqrt(m*g/8)
drag_quadratic_ns2_per_m2: [0.1068, 0.1068, 0.1068]  # [sf] 1/2 * 1.225 * areaCd 0.1743 m^2 (areaCd from refSpd 15.08 m/s at refAngle 45 deg)
angular_drag_nms_per_rad: 0.00134  # [sf] rot_accel -= gyro * radians(400)/refRotRate 120, times Ixx (roll/pitch; yaw 0.0027)
ground_friction_speed_mps: 0.0  # [g] on the ground horizontal speed is zeroed (static friction), as for the T-18
