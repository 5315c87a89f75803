"""Benchmarks (not installed with the package): run ``python -m benchmarks.optimizers``."""
