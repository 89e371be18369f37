"""Datasets: the synthetic indoor world, real indoor datasets, and the common sample layout (see common.py)."""
from .common import check_resolution, make_sample

__all__ = ["make_sample", "check_resolution", "SyntheticDataset", "SevenScenesDataset", "RGBDDataset",
           "get_dataset"]


def __getattr__(name):  # lazy, so importing the sample layout does not import every loader
    if name == "SyntheticDataset":
        from .synthetic import SyntheticDataset
        return SyntheticDataset
    if name == "SevenScenesDataset":
        from .sevenscenes import SevenScenesDataset
        return SevenScenesDataset
    if name == "RGBDDataset":
        from .rgbd import RGBDDataset
        return RGBDDataset
    if name == "get_dataset":
        from .registry import get_dataset
        return get_dataset
    raise AttributeError(name)
