"""Benchmarks of cdpr_jax (run as scripts, e.g. `python benchmarks/dynamics.py`)."""
