"""Robustness and stability analysis: Altın et al.'s RMC criterion, worst vertex, layer and run-to-run stability."""
