"""Evaluation beyond `lerobot-eval`'s success rate: stage-wise success (`stage_success`, `cli`)."""
