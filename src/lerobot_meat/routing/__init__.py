"""Routing statistics of MEAT's MoE layers (paper section 4.6, Appendices A and B).

- `metrics`: pure functions for Appendix A (eq. 12-23), Table 3's phase NMI and switch rate, Appendix B.
- `recorder`: forward hooks that collect routing per layer, token and step in bounded memory, into
  `records` (the recorded routing as plain arrays).
- `sources`: dataset replay and simulated rollouts through LeRobot's processors / env factory / rollout().
- `analysis`: every Appendix A / Table 3 figure per layer of recorded routing.
- `tables`, `figures`, `phase_usage`: the report's Markdown tables (Tables 3/6/7), figures (Figs. 6-10) and
  expert usage by phase; `report`: one model's report files (JSON, CSV, Markdown, PNG) and the comparison.
- `cli`: the `lerobot-meat-routing` command.

The training-time collapse monitor is part of the policy core (`lerobot_meat.routing_health`); this package
is lab tooling that the core never imports.
"""
