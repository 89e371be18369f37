"""The synthetic writer's speed fixes change nothing written: the banded box test equals one test against every box,
a PNG write that fails in the writer thread fails the write, and make_synthetic.py runs without the networks."""
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from mi_lib.data.layout import SYNTHETIC_INCOMPLETE
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.data.synthetic.writer import write_sequences
from mi_lib.data.synthetic import raycast, render
from mi_lib.data.synthetic import writer

ROOT = Path(__file__).resolve().parents[1]


def _rays(ds, i, k):
    """What _render hands the box test for kept frame k of scene i: boxes relative to the camera, inverse rays."""
    scene, T = ds.scene(i), ds.pose(i, k)
    c = render._scene_tensors(scene, "cpu")
    R, o = T[:3, :3], T[:3, 3]
    d = render._camera_rays(ds.K, ds.height, ds.width, "cpu") @ torch.tensor(R, dtype=torch.float32).T
    inv = 1.0 / torch.where(d.abs() < 1e-9, torch.full_like(d, 1e-9), d)
    vis = raycast.visible_boxes(c, R, o, ds.K, ds.height, ds.width)
    ot = torch.tensor(o, dtype=torch.float32)
    vis_t = torch.from_numpy(vis)
    return c, vis, R, o, c["lo"].index_select(0, vis_t) - ot, c["hi"].index_select(0, vis_t) - ot, inv


@pytest.mark.parametrize("mode", ["handheld", "walkthrough"])
def test_banded_box_test_equals_one_test_against_every_box(mode):
    ds = SyntheticDataset("train", 3, 6, 96, 128, mode, frame_ids=(0,), seed=2, cache=False)
    tested = skipped = 0
    for i in range(3):
        for k in range(0, 6, 2):
            c, vis, R, o, lo_o, hi_o, inv = _rays(ds, i, k)
            rows = raycast.box_rows(c, vis, R, o, ds.K, ds.height)
            t_all, i_all = raycast.slab_nearest(lo_o, hi_o, inv.T.contiguous())  # the oracle: no culling
            t_band, i_band = raycast.nearest_box(lo_o, hi_o, inv, rows, ds.width)
            hit = torch.isfinite(t_all)
            assert hit.any() and torch.equal(t_band, t_all) and torch.equal(i_band[hit], i_all[hit])
            tested += len(vis)
            skipped += int(((rows[:, 1] - rows[:, 0]) < ds.height).sum())
    assert skipped > tested / 4  # the bands do leave boxes out (else this test tests nothing)


def test_box_rows_cover_every_pixel_a_box_is_hit_at():
    ds = SyntheticDataset("train", 2, 4, 64, 96, "handheld", frame_ids=(0,), seed=5, cache=False)
    for i in range(2):
        for k in range(4):
            c, vis, R, o, lo_o, hi_o, inv = _rays(ds, i, k)
            rows = raycast.box_rows(c, vis, R, o, ds.K, ds.height)
            for j in range(len(vis)):  # each box alone: the rows where it is hit lie inside its band rows
                t, _ = raycast.slab_nearest(lo_o[j:j + 1], hi_o[j:j + 1], inv.T.contiguous())
                hit_rows = np.nonzero(torch.isfinite(t).view(ds.height, ds.width).any(1).numpy())[0]
                assert not len(hit_rows) or rows[j, 0] <= hit_rows.min() and hit_rows.max() < rows[j, 1]


def test_a_png_write_failing_in_the_writer_thread_fails_the_write(tmp_path, monkeypatch):
    real = cv2.imwrite

    def imwrite(path, img):  # the disk fills up at the third frame's depth map
        return False if path.endswith("frame-000002.depth.png") else real(path, img)
    monkeypatch.setattr(writer.cv2, "imwrite", imwrite)
    with pytest.raises(OSError, match="could not write .*frame-000002.depth.png"):
        write_sequences(tmp_path, 2, 6, 32, 32, progress=False)
    assert not (tmp_path / "seq-01").exists() and (tmp_path / ".seq-01.partial").is_dir()
    assert (tmp_path / SYNTHETIC_INCOMPLETE).is_file()  # the reader refuses the folder


def test_make_synthetic_imports_the_renderer_without_the_networks():
    code = ("import runpy, sys; ns = runpy.run_path(sys.argv[1]); ns['_synthetic'](); "
            "print(sorted(m for m in ('torchvision', 'mi_lib.model', 'mi_lib.networks') if m in sys.modules)); "
            "import mi_lib.model; print(mi_lib.model.MonoIndoor.__name__)")
    out = subprocess.run([sys.executable, "-c", code, str(ROOT / "data_scripts" / "make_synthetic.py")], check=True,
                         capture_output=True, text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": ""}).stdout
    # the renderer came without the networks, and they import after it
    assert out.split() == ["[]", "MonoIndoor"]


def test_the_make_synthetic_benchmark_runs_the_script_end_to_end():
    from mi_lib.experiments.bench import time_make_synthetic
    r = time_make_synthetic(scenes=1, frames=2, height=32, width=32)
    assert r["frames"] == 2 and r["wall_s"] > 0 and r["frames_per_s"] == 2 / r["wall_s"] and r["frames_per_cpu_s"] > 0
