"""Gain tuning over lockstep landings: the paper's metrics, the objective, the optimiser."""
