"""Routing statistics of MEAT's MoE layers (paper Appendix A)."""
