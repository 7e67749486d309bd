"""Training RL policies with stable-baselines3."""
