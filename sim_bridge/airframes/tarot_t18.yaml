# Tarot T-18 octorotor (flat X8), the paper's airframe: every physical constant the simulator uses.
# Unit in every name, source on every line:
#   [mr] multirotor 0.5.0 (PyPI, hazrmard/multirotor) multirotor/models/tarott18.py, the paper's simulator
#   [g]  a guess, stated as such, for what that model lacks (motor lag, body drag, ground contact); each is
#        switchable through sim_bridge.core.SimOptions
# Frames: body FRD (x forward, y right, z down). [mr] uses a z-up body; its arm angles are measured from x towards
# its +y (= our -y), so an arm at [mr] angle a sits at our FRD angle -a, and its yaw-torque sign flips with z.
# The rotors are [mr]'s, in [mr]'s order. Radians are written in full so the file gives [mr]'s numbers bit for bit.
name: Tarot T-18 octorotor (flat X8)
mass_kg: 10.66  # [mr] VehicleParams.mass
inertia_diag_kgm2: [0.2206, 0.2206, 0.4238]  # [mr] inertia_matrix (diagonal; products of inertia 0)
gravity_mpss: 9.81  # [mr] SimulationParams.g
n_rotors: 8  # [mr] eight 18-inch propellers
arm_length_m: 0.635  # [mr] distances
# FRD arm angles from body x towards body y (right): -67.5, -22.5, 22.5, 67.5, 112.5, 157.5, 202.5, 247.5 deg
arm_angle_frd_rad: [-1.1780972450961724, -0.39269908169872414, 0.39269908169872414, 1.1780972450961724, 1.9634954084936207, 2.748893571891069, 3.5342917352885173, 4.319689898685965]  # [mr] angles, mirrored into FRD
# yaw reaction torque about body +z (down) per rotor = sign * k_drag * omega^2 ([mr] clockwise flags, flipped for z down)
yaw_torque_sign: [1, -1, 1, -1, 1, -1, 1, -1]  # [mr] clockwise flags, sign flipped for FRD
k_thrust_ns2: 9.8419e-5  # [mr] PropellerParams.k_thrust, N/(rad/s)^2: thrust = k * omega^2 (18-inch prop)
k_drag_nms2: 1.8503e-6  # [mr] PropellerParams.k_drag, N*m/(rad/s)^2: reaction torque = k * omega^2
rotor_speed_max_radps: 700.0  # issue 2 / [mr] get_vehicle_ability range 0..700 rad/s
motor_time_constant_s: 0.05  # [g] first-order rotor-speed lag of an 18-inch prop on a ~100 kV motor
# body drag against the air, body axes: F = -(lin * v_rel + quad * |v_rel| * v_rel) per axis
drag_linear_ns_per_m: [0.5, 0.5, 1.0]  # [g] N/(m/s): induced/rotor drag, roughly 0.05 * m per axis
drag_quadratic_ns2_per_m2: [0.0, 0.0, 0.0]  # [g] off; ~0.18 (1/2 * 1.225 * C_d 1.0 * A 0.3 m^2) to enable
angular_drag_nms_per_rad: 0.0  # [g] rotational damping, off (the paper's model has none)
ground_friction_speed_mps: 0.0  # [g] on the ground horizontal speed is zeroed (static friction)
