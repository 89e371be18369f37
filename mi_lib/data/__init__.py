"""Datasets: the synthetic indoor world, real indoor datasets, and the common sample layout (see common.py)."""
