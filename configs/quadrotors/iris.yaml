# 3DR Iris, a camera quadrotor (GoPro gimbal). Source of every number: ETH ASL RotorS
# simulator, rotors_description/urdf/iris.xacro (github.com/ethz-asl/rotors_simulator).
# The Iris is an X frame with rotors at (+-0.13, +-0.22/0.20) m; this model is the paper's
# "+" frame, so `arm` is the mean hub distance sqrt(0.13^2 + 0.21^2) = 0.247 m and the
# preset is flown as a "+" vehicle (an approximation: the X frame's roll and pitch arms differ).
name: iris
mass: 1.5                  # kg, xacro "mass"
Ixx: 0.0347563             # kg m^2, xacro body_inertia ixx
Iyy: 0.0458929             # kg m^2, xacro body_inertia iyy
Izz: 0.0977                # kg m^2, xacro body_inertia izz
arm: 0.247                 # m, derived from arm_length_front/back_x/y (see above)
kl: 8.54858e-06            # N/(rad/s)^2, xacro "motor_constant"
kd: 1.3677728e-07          # N m/(rad/s)^2 = moment_constant 0.016 m * motor_constant
w_max: 838.0               # rad/s, xacro "max_rot_velocity" (thrust/weight only 1.63)
motor_time_constant: 0.0125  # s, xacro "time_constant_up"
# Cuboid rotor of the xacro (mass_rotor 0.005 kg, radius_rotor 0.1 m, width 0.015 m):
# izz = m (4 r^2 + 0.015^2) / 12, without the simulator's x10 slowdown factor.
Ir: 1.6760e-05             # kg m^2
g: 9.81                    # m/s^2
