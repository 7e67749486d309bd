env_config: configs/paper.yaml
env_overrides:
  wall_pool_size: 256
  wall_seed_offset: 0
  reward.separation: 4.0
  reward.target_distance: 4.0
  reward.smoothness: 0.3
  reward.compactness: 1.5
  reward.line_of_sight: 2.0
algorithm: ppo
n_envs: 128
total_timesteps: 60000000
learning_rate: 0.0003
lr_schedule: constant
n_steps: 64
batch_size: 8192
n_epochs: 4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
vf_coef: 0.5
max_grad_norm: 0.5
log_std_init: -1.0
net_arch:
- 64
- 64
activation: tanh
normalize_obs: true
normalize_reward: true
seed: 0
checkpoint_interval: 1000000
device: cpu
torch_threads: 1
progress_bar: true
eval:
  interval: 3000000
  episodes: 8
  wall_pool_size: 64
  wall_seed_offset: 1000000
  seconds: null
sac:
  buffer_size: 1000000
  learning_starts: 10000
  batch_size: 1024
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
