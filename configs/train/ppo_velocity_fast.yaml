# PPO on the safe problem (issue 14, method 6: method 2 at training-loop settings near 60 k agent-steps/s: 1,024 envs, 16 steps, one epoch): the safety filter on and a
# penalty on its activity. The reward weights are method 2's (ppo_velocity_filter.yaml).
env_config: paper          # a packaged scenario (climb_env/config/scenarios/paper.yaml)
env_overrides:
  wall_pool_size: 256        # training walls: seeds 0..255
  wall_seed_offset: 0
  safety.filter: true
  action_type: velocity     # a velocity the filter rarely needs to cap (the waypoint action asks for more than 5 m/s)
  reward.filter_activity: 1.0
  reward.separation: 4.0
  reward.target_distance: 4.0
  reward.smoothness: 0.3
  reward.compactness: 1.5
  reward.line_of_sight: 2.0
  reward.wall_contact: 100.0
algorithm: ppo
n_envs: 1024                 # x 5 UAVs = 5120 slots
total_timesteps: 80000000
learning_rate: 0.0003
lr_schedule: linear
n_steps: 16                  # rollout = 16 x 5120 = 81920 agent-steps
batch_size: 16384
n_epochs: 1
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
vf_coef: 0.5
max_grad_norm: 0.5
log_std_init: -1.0
net_arch: [64, 64]
activation: tanh
normalize_obs: true
normalize_reward: true
seed: 3
checkpoint_interval: 2000000
device: cpu
torch_threads: 2
progress_bar: false
eval:
  interval: 20000000
  episodes: 8
  wall_pool_size: 64
  wall_seed_offset: 1000000   # held-out walls
