"""The NYU Depth v2 test set's files (the paper's Sec. 4.2 evaluation): the 654 labelled images of
``nyu_depth_v2_labeled.mat`` (HDF5 / MATLAB v7.3; h5py gives images (N, 3, W, H) uint8 and depths (N, W, H) metres)
at ``testNdxs`` (1-based) of ``splits.mat`` (MATLAB v5). :mod:`mi_lib.data.nyu` reads the rest of NYUv2.
"""
from __future__ import annotations

import numpy as np

from mi_lib.data.io import require_file

__all__ = ["LabeledMat", "read_split_indices"]


class LabeledMat:
    """Lazy reader of ``nyu_depth_v2_labeled.mat`` (HDF5). ``image(i)`` (480, 640, 3) uint8 RGB, ``depth(i)``
    (480, 640) float32 metres, ``scenes()`` the scene name of every image. Indices are 0-based."""

    def __init__(self, path):
        import h5py
        self.path = require_file(path, "NYU labelled .mat (nyu_depth_v2_labeled.mat)")
        try:
            self._f = h5py.File(self.path, "r")
        except OSError as e:
            raise ValueError(f"{self.path}: not an HDF5 / MATLAB v7.3 file (partial download?): {e}") from None
        for key in ("images", "depths"):
            if key not in self._f:
                raise ValueError(f"{self.path}: missing dataset '{key}' (expected images (N,3,W,H), depths (N,W,H))")
        im, de = self._f["images"], self._f["depths"]
        if im.ndim != 4 or im.shape[1] != 3 or de.shape != (im.shape[0], im.shape[2], im.shape[3]):
            raise ValueError(f"{self.path}: expected images (N, 3, W, H) and depths (N, W, H), got {im.shape} and "
                             f"{de.shape}")
        self.n = im.shape[0]

    def __len__(self) -> int:
        return self.n

    def image(self, i: int) -> np.ndarray:
        return np.ascontiguousarray(self._f["images"][i].transpose(2, 1, 0))  # (3, W, H) -> (H, W, 3)

    def depth(self, i: int) -> np.ndarray:
        return np.ascontiguousarray(self._f["depths"][i].T.astype(np.float32))  # (W, H) -> (H, W)

    def scenes(self) -> list[str]:
        if "scenes" not in self._f:
            raise ValueError(f"{self.path}: missing 'scenes' (cell array of scene names)")
        refs = np.asarray(self._f["scenes"]).reshape(-1)
        return ["".join(map(chr, np.asarray(self._f[r]).reshape(-1))) for r in refs]


def read_split_indices(path, key: str = "testNdxs") -> np.ndarray:
    """0-based indices (sorted) from ``splits.mat`` (MATLAB v5: ``trainNdxs`` 795, ``testNdxs`` 654, 1-based)."""
    import scipy.io
    path = require_file(path, "NYU splits.mat")
    try:
        m = scipy.io.loadmat(path)
    except Exception as e:  # scipy raises ValueError / MatReadError / TypeError for bad files
        raise ValueError(f"{path}: cannot read MATLAB v5 file ({type(e).__name__}: {e})") from None
    if key not in m:
        raise ValueError(f"{path}: missing '{key}' (expected trainNdxs and testNdxs)")
    idx = np.asarray(m[key]).reshape(-1).astype(np.int64)
    if idx.size == 0 or idx.min() < 1:
        raise ValueError(f"{path}: '{key}' must hold 1-based indices, got min {idx.min() if idx.size else None}")
    return np.sort(idx - 1)
