"""The real clip shipped in the package (``mi_lib/samples``) and the optional shared folder (``mi_lib.data.samples``).

The embedded clip must be a faithful reduction of the shared 640x480 TUM sample: the same frames, poses and depth
units, intrinsics that give the same K at any network resolution, and a GT warp that works on it. ``MI_LIB_SHARED``
must hide or move the shared folder for every helper, which is how the newcomer check runs the notebooks.
"""
from __future__ import annotations

import fnmatch
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mi_lib.data import samples, tum
from mi_lib.data.common import make_sample
from mi_lib.data.io import read_rgb
from mi_lib.data.registry import get_dataset
from mi_lib.lessons import n09_real_data as L

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def clip():
    return tum.load_sequence(samples.embedded_clip("tum_fr1_xyz"))


def test_embedded_clip_contents(clip):
    assert len(clip) == 16 and clip.poses is not None and clip.poses.shape == (16, 4, 4)
    rgb, depth = read_rgb(clip.rgb[0]), clip.depth_reader(clip.depth[0])
    assert rgb.shape == (240, 320, 3) and rgb.dtype == np.uint8 and depth.shape == (240, 320)
    valid = depth[depth > 0]
    assert 0.6 < valid.min() < valid.max() < 4.0 and 0.9 < np.median(valid) < 1.2  # metres (value / 5000)
    np.testing.assert_allclose(clip.K, [[262.5, 0, 159.75], [0, 262.5, 119.75], [0, 0, 1]])
    folder = samples.embedded_clip()
    assert "CC BY 4.0" in (folder / "README.md").read_text() and "Attribution 4.0" in (folder / "LICENSE").read_text()


def _gt_warp_error(s):
    """(rho of the GT warp, rho of the unwarped source) over pixels with depth that project inside (Eq. 2-4)."""
    import torch
    from mi_lib.geometry import warp
    from mi_lib.losses import photometric_error
    tgt, src, depth = s[("color", 0, 0)][None], s[("color", 1, 0)][None], s["depth_gt"][None]
    has = depth > 0
    warped, valid = warp(src, torch.where(has, depth, depth[has].median()), s[("T_gt", 1)][None], s[("K", 0)][None],
                         s[("inv_K", 0)][None])
    m = (has & (valid > 0))[0, 0]
    return (float(photometric_error(warped, tgt)[0, 0][m].mean()), float(photometric_error(src, tgt)[0, 0][m].mean()))


def test_embedded_clip_gt_warp_lowers_the_error_on_every_pair(clip):
    for a, b in [(0, 1), (0, 5), (0, 10), (5, 15), (15, 10)]:
        warped, unwarped = _gt_warp_error(L.tum_pair(clip, a, b))
        assert warped < 0.75 * unwarped, (a, b, warped, unwarped)
    # the wrong convention (the inverse relative pose) must not work as well
    import torch
    s = L.tum_pair(clip, 0, 5)
    right = _gt_warp_error(s)[0]
    s[("T_gt", 1)] = torch.linalg.inv(s[("T_gt", 1)])
    assert _gt_warp_error(s)[0] > right * 1.3


def test_embedded_clip_matches_the_shared_sample(clip):
    full_dir = samples.real_sample("tum_fr1_xyz")
    if full_dir is None:
        pytest.skip("shared/data/real/tum_fr1_xyz not present (or hidden)")
    full = tum.load_sequence(full_dir)
    assert [Path(p).name for p in full.rgb] == [Path(p).name for p in clip.rgb]
    np.testing.assert_allclose(full.poses, clip.poses, atol=1e-9)
    for h, w in ((96, 128), (256, 320)):  # the same K at any network resolution
        a = make_sample({0: read_rgb(full.rgb[0])}, full.K, h, w, 1)[("K", 0)]
        b = make_sample({0: read_rgb(clip.rgb[0])}, clip.K, h, w, 1)[("K", 0)]
        np.testing.assert_allclose(a.numpy(), b.numpy(), atol=1e-4)
    d_full, d_clip = full.depth_reader(full.depth[3]), clip.depth_reader(clip.depth[3])
    np.testing.assert_array_equal(d_full[::2, ::2], d_clip)  # nearest: every second pixel, unchanged
    img = read_rgb(full.rgb[3]).astype(np.float32).reshape(240, 2, 320, 2, 3).mean((1, 3))
    assert np.abs(img - read_rgb(clip.rgb[3])).mean() < 1.0  # 2x2 area average


def test_shared_env_hides_and_moves(monkeypatch, tmp_path):
    monkeypatch.setenv(samples.SHARED_ENV, "none")
    assert samples.shared_root() is None and samples.real_sample("tum_fr1_xyz") is None
    assert samples.embedded_clip().is_dir()  # the embedded clip never depends on shared/
    (tmp_path / "data" / "real" / "mine").mkdir(parents=True)
    monkeypatch.setenv(samples.SHARED_ENV, str(tmp_path))
    assert samples.shared_root() == tmp_path.resolve()
    assert samples.real_sample("mine") == tmp_path.resolve() / "data" / "real" / "mine"
    assert samples.real_sample("absent") is None
    monkeypatch.setenv(samples.SHARED_ENV, str(tmp_path / "missing"))
    assert samples.shared_root() is None


def test_embedded_root_in_configs_and_errors():
    assert samples.resolve_root("embedded:tum_fr1_xyz") == str(samples.embedded_clip())
    assert samples.resolve_root("data/nyu") == "data/nyu" and samples.resolve_root(None) is None
    with pytest.raises(ValueError, match="unknown embedded clip 'nope'"):
        samples.resolve_root("embedded:nope")
    from mi_lib.config.loading import resolve
    cfg = resolve(None, "real_clip")
    assert cfg.data.root == "embedded:tum_fr1_xyz"
    ds = get_dataset(cfg.data.name, cfg.data.root, "train", cfg.data.height, cfg.data.width, tuple(cfg.model.frame_ids))
    assert len(ds) == 12 and ds[0][("color", 0, 0)].shape == (3, 96, 128)


def test_package_data_ships_the_clip():
    globs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["mi_lib"]
    files = [p.relative_to(ROOT / "mi_lib").as_posix() for p in (ROOT / "mi_lib" / "samples").rglob("*")
             if p.is_file()]
    assert len(files) >= 16 * 2 + 5
    missing = [f for f in files if not any(fnmatch.fnmatch(f, g) and f.count("/") == g.count("/") for g in globs)]
    assert not missing, f"not in [tool.setuptools.package-data]: {missing[:5]}"


def test_no_notebook_reads_the_shared_folder():
    """Stored outputs must not depend on what lies outside the repository (the newcomer check proves it by running
    them with MI_LIB_SHARED=none from a copy outside the repository; this catches the obvious way in early)."""
    for nb in sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb")):
        for c in json.loads(nb.read_text())["cells"]:
            src = "".join(c["source"])
            if c["cell_type"] == "code":
                assert "../shared" not in src and "shared/data" not in src, nb.name
                assert "real_sample(" not in src and "shared_root(" not in src, nb.name
