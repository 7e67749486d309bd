# The paper's scenario (Nadour et al., §VI): 5 UAVs, the climber moving
# horizontally along the wall at constant speed at a height of 20 m, each UAV
# tracking its formation point with the cascade controller.
n_agents: 5
action_type: waypoint
control_rate: 25.0        # Hz, policy / formation updates
physics_rate: 500.0       # Hz, RK4 of the full quadrotor model
episode_seconds: 60.0
quadrotor: hummingbird
geometry:
  dc: 5.0                 # UAV-climber safety distance, m
  da: 3.0                 # UAV-UAV safety distance, m
  shs_radius: 20.0        # l, the SHS radius, m
  climber_height: 20.0    # z_c
climber:
  profile: constant
  speed: 0.5              # m/s, a climber's horizontal traverse
wall:
  length: 120.0
  e: 0.1
  n_ridges: 3
  n_dihedrals: 3
  dihedral_height: [2.0, 6.0]
  n_chimneys: 1
  n_offwidths: 1
  n_overhangs: 1
  roughness: 0.05
camera:
  fov_deg: 90.0
  focal_px: 800.0
  pixel_noise: 1.0
