"""The simulation: the true plant, the compiled tick, the case, its reference and draws, metrics and results."""
