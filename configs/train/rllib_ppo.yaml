# PPO on RLlib (climb-train's rllib backend), one policy shared by the 5 UAVs of the paper's scenario.
# Unset rllib.ray_address starts a local Ray; set it (e.g. --set rllib.ray_address=HEAD_IP:6379) to
# join a running cluster, whose env runners may be on other machines.
backend: rllib
env_config: paper
env_overrides:
  wall_pool_size: 256        # training walls: seeds 0..255
  wall_seed_offset: 0
  reward.separation: 4.0
  reward.target_distance: 4.0
  reward.smoothness: 0.1
algorithm: ppo
total_timesteps: 26000000    # agent-steps (env steps x 5 UAVs)
learning_rate: 0.0003
n_epochs: 4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
vf_coef: 0.5
max_grad_norm: 0.5
net_arch: [64, 64]
activation: tanh
seed: 0
rllib:
  ray_address: null          # null: a local Ray on this machine
  num_env_runners: 2         # sampling actors, one CPU each; add machines to the cluster to run more
  envs_per_env_runner: 64    # environments in each runner's batched core (x 5 UAV slots)
  train_batch_size: 8192     # env steps per iteration (40960 agent-steps: 64 steps of 2 x 64 x 5 slots, SB3's rollout)
  minibatch_size: 2048       # env steps (10240 agent-steps) per SGD step
  num_cpus: null             # local Ray: all CPUs
