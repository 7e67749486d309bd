# PPO, one policy shared by the 5 UAVs of the paper's scenario (waypoint actions).
env_config: paper          # a packaged scenario (climb_env/config/scenarios/paper.yaml)
env_overrides:
  wall_pool_size: 256        # training walls: seeds 0..255
  wall_seed_offset: 0
  # Shaping: the targets are separation/target violations and attitude rates below the baseline's.
  reward.separation: 4.0
  reward.target_distance: 4.0
  reward.smoothness: 0.1
algorithm: ppo
n_envs: 128                  # x 5 UAVs = 640 slots
total_timesteps: 26000000    # agent-steps
learning_rate: 0.0003
lr_schedule: constant
n_steps: 64                  # rollout = 64 x 640 = 40960 agent-steps
batch_size: 8192
n_epochs: 4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
vf_coef: 0.5
max_grad_norm: 0.5
log_std_init: -1.0           # std 0.37: fewer crashes into the rock early on
net_arch: [64, 64]
activation: tanh
normalize_obs: true
normalize_reward: true
seed: 0
checkpoint_interval: 1000000
device: cpu
torch_threads: 1              # 2 torch threads fight numba's threads on 2 cores (10x slower forward)
progress_bar: true
eval:
  interval: 3000000
  episodes: 8
  wall_pool_size: 64
  wall_seed_offset: 1000000   # held-out walls
