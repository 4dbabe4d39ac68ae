"""The printer and its data: calibration, droplet kernels, the LPV plant, references, patterns, metrics."""
