"""Datasets: the synthetic indoor world, real indoor datasets, and the common sample layout (see common.py)."""
from .common import make_sample, check_resolution

__all__ = ["make_sample", "check_resolution"]
