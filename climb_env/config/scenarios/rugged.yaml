# A harder face: more chimneys, ridges and overhangs, big dihedrals, rougher
# rock, and a faster climber who stops and goes.
n_agents: 5
action_type: waypoint
control_rate: 25.0
physics_rate: 500.0
episode_seconds: 60.0
quadrotor: hummingbird
geometry:
  dc: 5.0
  da: 3.0
  shs_radius: 20.0
  climber_height: 20.0
climber:
  profile: stop_and_go
  speed: 1.0
  move_duration: 6.0
  stop_duration: 2.0
wall:
  length: 160.0
  e: 0.1
  n_ridges: 6
  ridge_height: [1.0, 6.0]
  n_dihedrals: 6
  dihedral_height: [3.0, 10.0]
  dihedral_angle_deg: [90.0, 130.0]
  n_chimneys: 4
  chimney_depth: [3.0, 8.0]
  n_offwidths: 3
  n_overhangs: 4
  overhang_depth: [1.0, 3.0]
  overhang_height: [2.0, 5.0]
  roughness: 0.15
