"""The simulation wing: the task (actions, measurements, rewards, ends, observations), the batched
core that advances B environments of N UAVs, and its kernels."""
