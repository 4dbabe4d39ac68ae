"""Robustness and stability analysis: seed B's RMC criterion, the worst vertex, layer-to-layer stability, run-to-run."""
