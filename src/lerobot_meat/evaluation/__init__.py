"""Evaluation beyond `lerobot-eval`'s success rate: stage-wise success (`stage_success`, `stages_cli`),
held-out chunk error (`chunk_error`, `chunk_error_report`, `chunk_error_cli`) and real-trial bookkeeping
(`trials`, `trials_cli`)."""
