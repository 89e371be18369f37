"""7-Scenes-layout reader: synthetic disk round trip, split files, half-written folders, default intrinsics, the
real redkitchen sample (skipped when ../shared is absent), statistics on real sequences."""
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from mi_lib.data import stats
from mi_lib.data.sevenscenes import SEVEN_SCENES_K, SevenScenesDataset, find_sequences, load_sequence
from mi_lib.data.samples import real_sample
from mi_lib.data.synthetic.dataset import SyntheticDataset
from mi_lib.data.synthetic.writer import write_sequences
from mi_lib.geometry import warp

REAL = real_sample("7scenes_redkitchen") or Path("/nonexistent")  # None when absent or hidden (MI_LIB_SHARED)
H, W = 64, 96


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth7")
    write_sequences(out, num_scenes=2, frames=5, height=H, width=W, mode="handheld", seed=3, split="train",
                    progress=False)
    return out


def test_round_trip_gives_the_same_samples(written):
    disk = SevenScenesDataset(written, height=H, width=W)
    mem = SyntheticDataset("train", num_scenes=2, frames_per_scene=5, height=H, width=W, mode="handheld", seed=3)
    assert len(disk) == len(mem) == 2 * 3
    for i in range(len(mem)):
        a, b = disk[i], mem[i]
        assert set(a) - {"scene"} == set(b) - {"scene"}
        for key, va in a.items():
            if key == "depth_gt":
                assert (va - b[key]).abs().max() <= 0.5e-3 + 1e-6  # 1 mm quantisation
            elif key in ("index", "scene"):
                continue
            elif key[0] in ("color", "color_aug"):
                assert torch.equal(va, b[key])  # the dataset already quantises to 8 bit; PNG is lossless
            else:  # K, inv_K, T_gt
                torch.testing.assert_close(va, b[key], atol=1e-5, rtol=1e-5)
    png = cv2.imread(str(written / "seq-01" / "frame-000000.depth.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16 and png.shape == (H, W)
    assert (written / "TrainSplit.txt").read_text() == "sequence1\nsequence2\n"


def test_split_files_list_and_stride(written):
    assert len(SevenScenesDataset(written, split="train", height=H, width=W)) == 6
    with pytest.raises(FileNotFoundError, match="TestSplit.txt"):
        SevenScenesDataset(written, split="test", height=H, width=W)
    seqs = [written / "seq-01", written / "seq-02"]
    assert len(SevenScenesDataset(seqs, height=H, width=W, stride=2)) == 2 * (5 - 4)
    assert len(SevenScenesDataset(seqs[0], height=H, width=W, frame_ids=(0,))) == 5
    with pytest.raises(ValueError, match="no usable frames"):  # fewer frames than the frame ids need
        SevenScenesDataset(seqs, height=H, width=W, frame_ids=(0, -3, 3))
    with pytest.raises(ValueError, match="multiple of 32"):
        SevenScenesDataset(seqs, height=H, width=100)
    lst = written / "frames.txt"
    lst.write_text("seq-01 000002\nseq-02 000001\n")
    ds = SevenScenesDataset(written, height=H, width=W, files=lst)
    assert [(ds.sequences[s].name, i) for s, i in ds.items] == [("seq-01", 2), ("seq-02", 1)]


def test_half_written_and_missing(written, tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        SevenScenesDataset(tmp_path / "nope", height=H, width=W)
    root = tmp_path / "root"
    shutil.copytree(written / "seq-01", root / "seq-01")
    shutil.copytree(written / "seq-02", root / ".seq-02.partial")
    assert [os.path.basename(p) for p in find_sequences(root)] == ["seq-01"]  # partial folders are not listed
    with pytest.raises(ValueError, match="half-written"):
        SevenScenesDataset(root / ".seq-02.partial", height=H, width=W)
    os.remove(root / "seq-01" / "frame-000003.pose.txt")
    with pytest.raises(FileNotFoundError, match="frame-000003.pose.txt"):
        SevenScenesDataset(root, height=H, width=W)
    empty = tmp_path / "empty"
    (empty / ".seq-01.partial").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="half-written"):
        SevenScenesDataset(empty, height=H, width=W)


def test_writer_refuses_bad_input_and_leaves_nothing_complete(tmp_path):
    for kw, words in [(dict(num_scenes=0), "num_scenes"), (dict(frames=-1), "frames"), (dict(height=50), "32"),
                      (dict(mode="boat"), "mode"), (dict(split="dev"), "split")]:
        args = {**dict(num_scenes=1, frames=2, height=32, width=32, progress=False), **kw}
        with pytest.raises(ValueError, match=words):
            write_sequences(tmp_path / "o", **args)
    assert not list((tmp_path).glob("o/seq-*"))
    write_sequences(tmp_path / "o", 1, 2, 32, 32, progress=False)
    with pytest.raises(ValueError, match="already exists"):
        write_sequences(tmp_path / "o", 1, 2, 32, 32, progress=False)
    write_sequences(tmp_path / "o", 1, 3, 32, 32, progress=False, overwrite=True)
    assert len(load_sequence(tmp_path / "o" / "seq-01")) == 3
    assert sorted(p.name for p in (tmp_path / "o").iterdir() if p.name.startswith(".")) == []


def test_default_intrinsics_and_invalid_depth(tmp_path):
    """No camera-intrinsics.txt -> the colour camera's fx = fy = 525, cx = 320, cy = 240 (DSAC*, ACE); depth 0 and
    65535 -> invalid (0)."""
    seq = tmp_path / "seq-01"
    seq.mkdir()
    for k in range(3):
        cv2.imwrite(str(seq / f"frame-{k:06d}.color.png"), np.full((480, 640, 3), 40 * k, np.uint8))
        d = np.full((480, 640), 2000, np.uint16)
        d[0, 0], d[0, 1] = 0, 65535
        cv2.imwrite(str(seq / f"frame-{k:06d}.depth.png"), d)
        np.savetxt(seq / f"frame-{k:06d}.pose.txt", np.eye(4))
    ds = SevenScenesDataset(tmp_path, height=96, width=128)
    np.testing.assert_array_equal(ds.sequences[0].K, SEVEN_SCENES_K)
    assert SEVEN_SCENES_K[0, 0] == SEVEN_SCENES_K[1, 1] == 525.0  # the colour camera, as DSAC* and ACE
    s = ds[0]
    torch.testing.assert_close(s[("K", 0)][:3, :3], torch.tensor(SEVEN_SCENES_K * [[0.2], [0.2], [1]]).float())
    full = ds.load_depth(ds.sequences[0], 0)
    assert full[0, 0] == 0 and full[0, 1] == 0 and full[5, 5] == pytest.approx(2.0)
    torch.testing.assert_close(s[("T_gt", 1)], torch.eye(4))


@pytest.mark.skipif(not REAL.is_dir(), reason="shared 7-Scenes sample not present")
def test_real_redkitchen_sample_warps_and_has_stats():
    ds = SevenScenesDataset(REAL, height=96, width=128, frame_ids=(0, -5, 5))
    assert len(ds) == 10 and ds.sequences[0].extra["frame_numbers"][0] == 150
    warped, unwarped = [], []
    for i in (0, 9):
        s = ds[i]
        D = s["depth_gt"][None]
        for f in (-5, 5):
            out, valid = warp(s[("color", f, 0)][None], D.clamp_min(0.1), s[("T_gt", f)][None], s[("K", 0)][None],
                              s[("inv_K", 0)][None])
            m = (valid > 0) & (D > 0)
            warped.append((out - s[("color", 0, 0)][None]).abs().mean(1, keepdim=True)[m].mean().item())
            unwarped.append((s[("color", f, 0)] - s[("color", 0, 0)]).abs().mean().item())
    assert np.mean(warped) < 0.5 * np.mean(unwarped)  # measured ~7.6 vs ~26 on a 0..255 scale
    r = stats.rotation_stats(ds)
    assert r["rotation_deg"].shape == (19,) and 0.1 < r["rotation_summary"]["median"] < 2.0
    p = stats.parallax_stats(ds, width=128, max_pairs=3, pixel_step=8)
    assert p["rotation_summary"]["median"] > p["parallax_summary"]["median"]  # 30 Hz hand-held: rotation dominates
    d = stats.depth_range_stats(ds, every=10)
    assert 2.0 < d["max_summary"]["median"] < 3.5
