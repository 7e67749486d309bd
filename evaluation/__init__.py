"""Evaluation: the metrics, the batched episode runner and the `climb-eval` command."""
