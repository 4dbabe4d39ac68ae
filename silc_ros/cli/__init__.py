"""Command-line front ends: ``silc-sim``, ``silc-rmc``, ``silc-cell``."""
