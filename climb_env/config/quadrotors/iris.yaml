# 3DR Iris, a camera quadrotor (GoPro gimbal). Source of the numbers: PX4 SITL Gazebo
# model models/iris/iris.sdf (github.com/PX4/PX4-SITL_gazebo-classic): base_link mass and
# inertia, the motor plugins' motorConstant, momentConstant, maxRotVelocity,
# timeConstantUp, the rotor poses. (ETH RotorS' iris.xacro lists Izz = 0.0977 > Ixx + Iyy,
# which no rigid body has, so it is not used.)
# The Iris is an X frame with rotors at (+0.13, -+0.22) and (-0.13, +-0.20) m; this model is
# the paper's "+" frame, so `arm` is the mean hub distance sqrt(0.13^2 + 0.21^2) = 0.247 m
# and the preset flies as a "+" vehicle (an approximation: the X frame's arms differ).
name: iris
mass: 1.5                  # kg, iris.sdf base_link mass
Ixx: 0.029125              # kg m^2, iris.sdf base_link ixx
Iyy: 0.029125              # kg m^2, iris.sdf base_link iyy
Izz: 0.055225              # kg m^2, iris.sdf base_link izz
arm: 0.247                 # m, derived from the rotor poses (see above)
kl: 5.84e-06               # N/(rad/s)^2, iris.sdf motorConstant
kd: 3.504e-07              # N m/(rad/s)^2 = momentConstant 0.06 m * motorConstant
w_max: 1100.0              # rad/s, iris.sdf maxRotVelocity
motor_time_constant: 0.0125  # s, iris.sdf timeConstantUp (spin-down 0.025 s not modelled)
# Rotor inertia: a cuboid blade of 0.005 kg, 0.2 m x 0.015 m (iris.sdf rotor mass and
# 0.1 m radius), izz = m (0.2^2 + 0.015^2) / 12.
Ir: 1.6760e-05             # kg m^2
g: 9.81                    # m/s^2
