"""Policies: the paper's formation planner and scripted baseline, and the evaluation CLI."""
