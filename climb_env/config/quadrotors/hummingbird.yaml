# AscTec Hummingbird, a "+" quadrotor widely flown with on-board cameras (vision-based
# MAV research). Its layout is exactly the paper's model (rotor 1 front, cw; 2 left, ccw;
# 3 back, cw; 4 right, ccw). Source of every number: ETH ASL RotorS simulator,
# rotors_description/urdf/hummingbird.xacro (github.com/ethz-asl/rotors_simulator),
# whose properties are "taken from Novel Dynamic Inversion Architecture Design for
# Quadrocopter Control" (J. Wang et al.).
name: hummingbird
mass: 0.68                 # kg, xacro "mass"
Ixx: 0.007                 # kg m^2, xacro body_inertia ixx
Iyy: 0.007                 # kg m^2, xacro body_inertia iyy
Izz: 0.012                 # kg m^2, xacro body_inertia izz
arm: 0.17                  # m, xacro "arm_length"
kl: 8.54858e-06            # N/(rad/s)^2, xacro "motor_constant"
kd: 1.3677728e-07          # N m/(rad/s)^2 = moment_constant 0.016 m * motor_constant
w_max: 838.0               # rad/s, xacro "max_rot_velocity"
motor_time_constant: 0.0125  # s, xacro "time_constant_up" (the slower spin-down 0.025 s is not modelled)
# Rotor inertia about its axis: the xacro's cuboid rotor (mass_rotor 0.009 kg,
# 0.1 m x 0.015 m), izz = m (0.1^2 + 0.015^2) / 12, without the simulator's x10 slowdown.
Ir: 7.66875e-06            # kg m^2
g: 9.81                    # m/s^2
