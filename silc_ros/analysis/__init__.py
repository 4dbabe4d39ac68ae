"""Robustness and stability analysis: Altın et al.'s RMC criterion, the worst vertex, layer-to-layer stability, run-to-run."""
