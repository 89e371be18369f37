"""NYUv2 test-time protocols (issue 15, item 3): the input crop before the network, the intrinsics that follow it,
and the evaluation crop mapped into it, on a labelled .mat + splits.mat written here in the official format.

Known answers: the GT of each pixel encodes its 640x480 position, so the scored pixels of every protocol are read
back and compared with the crops written out as literals; a Gaussian dot at the projection of a known 3D point must
land where the sample's K says; the default test K at the network equals the training K (prepare_nyu's undistort +
16 px crop); a constant-depth model scores what NumPy computes on the literal region; the CLI selects each protocol.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.io
import torch
from test_real_formats import blob, centroid, write_labeled_mat

from mi_lib.evaluate import protocols as evaluate
from mi_lib.config.loading import resolve
from mi_lib.data import io, nyu
from mi_lib.data.loader import make_dataset
from mi_lib.data.registry import get_dataset, get_protocol
from mi_lib.evaluate.metrics import evaluate_depth

H, W = 480, 640
X = np.array([0.3, -0.2, 2.0])  # a point in the RGB camera frame, metres


def coded_depth() -> np.ndarray:
    """(480, 640) float32 metres whose value says its pixel: 1 + (640 y + x) 1e-5 (inside the 0.1-10 m caps)."""
    yy, xx = np.mgrid[0:H, 0:W]
    return (1.0 + (W * yy + xx) * 1e-5).astype(np.float32)


def decode(values) -> set:
    """Pixels (y, x) of the 640x480 frame that :func:`coded_depth` values came from."""
    k = np.rint((np.asarray(values, np.float64) - 1.0) / 1e-5).astype(np.int64)
    return set(zip((k // W).tolist(), (k % W).tolist()))


def box(y0, y1, x0, x1) -> set:
    return {(y, x) for y in range(y0, y1) for x in range(x0, x1)}


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """Image 0: colours that vary with the pixel; image 1: a dot at X's projection through RGB_K. Both: coded depth."""
    r = tmp_path_factory.mktemp("nyu")
    yy, xx = np.mgrid[0:H, 0:W]
    coded = np.stack([xx % 256, yy % 256, 60 * (xx // 256) + 20 * (yy // 256)], -1)
    u, v = (nyu.RGB_K @ X)[:2] / X[2]
    dot = np.repeat(blob(H, W, u, v, sigma=3.0)[..., None], 3, -1)
    write_labeled_mat(r / "nyu_depth_v2_labeled.mat", np.stack([coded, dot]).astype(np.uint8),
                      np.stack([coded_depth()] * 2), ["bedroom_0001", "office_0002"])
    scipy.io.savemat(r / "splits.mat", {"trainNdxs": np.array([[1]]), "testNdxs": np.array([[1], [2]])})
    return r


def scored(sample, protocol) -> set:
    """The 640x480 pixels that evaluate_depth_model scores for ``sample``: GT inside the caps and the mapped crop."""
    gt = sample["depth_gt_full"][0].numpy()
    c = protocol.crop_at(*gt.shape)
    keep = np.zeros(gt.shape, bool)
    keep[c[0]:c[1], c[2]:c[3]] = True
    return decode(gt[keep & (gt > protocol.min_depth) & (gt < protocol.max_depth)])


class ConstantDepth(torch.nn.Module):
    """A depth 'model' predicting 1 m everywhere (median scaling makes it the constant-depth reference)."""

    def predict_depth(self, img):
        return torch.ones(img.shape[0], 1, *img.shape[2:])


# (crop, input_crop) -> the region fed to the network, and the pixels scored (rows y0:y1, columns x0:x1 at 640x480)
PROTOCOLS = {
    ("bian", None): ((16, 464, 16, 624), (45, 464, 41, 601)),  # default: training crop in, Bian's crop inside it
    ("bian", "none"): ((0, 480, 0, 640), (45, 471, 41, 601)),  # SC-Depth: whole image in (the old default)
    ("p2net", None): ((44, 471, 40, 601), (44, 471, 40, 601)),  # P2Net: its crop of image and GT, all scored
    ("p2net", "edge"): ((16, 464, 16, 624), (44, 464, 40, 601)),  # IndoorDepth: training crop in, P2Net's inside
    ("p2net", "none"): ((0, 480, 0, 640), (44, 471, 40, 601)),  # the old "p2net": a GT mask only
}


@pytest.mark.parametrize("choice", list(PROTOCOLS))
def test_input_region_and_scored_pixels_pixel_for_pixel(root, choice):
    region, scored_box = PROTOCOLS[choice]
    p = get_protocol("nyu", *choice)
    assert p.input_crop == region and p.crop == {"bian": nyu.BIAN_CROP, "p2net": nyu.P2NET_CROP}[choice[0]]
    cfg = resolve("full", overrides={"data.name": "nyu", "data.root": str(root)})
    ds = make_dataset(cfg, "test", protocol=p)  # 256x320
    s = ds[0]
    y0, y1, x0, x1 = region
    assert ds.input_crop == region and s["depth_gt_full"].shape == (1, y1 - y0, x1 - x0)
    np.testing.assert_array_equal(s["depth_gt_full"][0].numpy(), coded_depth()[y0:y1, x0:x1])  # the fed region
    assert scored(s, p) == box(*scored_box)


def test_old_and_new_default_differ_only_where_they_should(root):
    new, old = get_protocol("nyu"), get_protocol("nyu", input_crop="none")
    assert new.crop == old.crop == (45, 471, 41, 601) and old.input_crop == nyu.FULL_FRAME
    s_new = get_dataset("nyu", root=str(root), split="test")[0]
    s_old = get_dataset("nyu", root=str(root), split="test", input_crop=nyu.FULL_FRAME)[0]
    lost = scored(s_old, old) - scored(s_new, new)
    assert lost == box(464, 471, 41, 601) and not scored(s_new, new) - scored(s_old, old)  # Bian rows below the cut
    assert old.crop_at(240, 320) == (22, 236, 20, 300)  # the old default's crop at half size, as before
    assert new.crop_at(448, 608) == (29, 448, 25, 585)  # Bian's crop in the 608x448 training-crop frame


def test_unresized_input_is_the_region_and_k_shifts_with_it(root):
    images = nyu.LabeledMat(root / "nyu_depth_v2_labeled.mat")
    s = get_dataset("nyu", root=str(root), split="test", height=448, width=608)[0]  # the edge region, no resize
    np.testing.assert_array_equal((s[("color", 0, 0)].permute(1, 2, 0).numpy() * 255).round(),
                                  images.image(0)[16:464, 16:624].astype(np.float32))
    K = s[("K", 0)][:3, :3].numpy()
    np.testing.assert_allclose(K, nyu.RGB_K - np.array([[0, 0, 16], [0, 0, 16], [0, 0, 0]]), atol=1e-4)
    s2 = get_dataset("nyu", root=str(root), split="test", height=448, width=608, input_crop=nyu.FULL_FRAME)[0]
    assert s2[("color", 0, 0)].shape == (3, 448, 608) and not torch.equal(s2[("color", 0, 0)], s[("color", 0, 0)])


@pytest.mark.parametrize("input_crop", [nyu.EDGE_REGION, nyu.FULL_FRAME, nyu.P2NET_CROP])
def test_a_known_point_lands_where_the_sample_k_projects_it(root, input_crop):
    s = get_dataset("nyu", root=str(root), split="test", input_crop=input_crop)[1]  # 256x320
    K = s[("K", 0)][:3, :3].double().numpy()
    u, v = (K @ X)[:2] / X[2]
    y0, y1, x0, x1 = input_crop
    sx, sy = 320 / (x1 - x0), 256 / (y1 - y0)
    cu, cv = centroid(s[("color", 0, 0)][0].numpy())
    # the project scales K as u' = s u (make_sample); the resize maps pixel centres, u' = s (u + 1/2) - 1/2
    assert abs(cu - (u + 0.5 * (sx - 1))) < 0.15 and abs(cv - (v + 0.5 * (sy - 1))) < 0.15, (cu, cv, u, v)


def test_default_test_k_at_the_network_is_the_training_k(root, tmp_path):
    """prepare_nyu writes undistort_rgb's K (the 608x448 training crop); the default test input must give the same
    K at the network, while the whole image (the old input) gives 5-7 % shorter focal lengths."""
    sdir = tmp_path / "nyu" / "train" / "bedroom_0001"
    sdir.mkdir(parents=True)
    frame = np.zeros((H, W, 3), np.uint8)
    img, K_train = nyu.undistort_rgb(frame)
    for k in range(3):
        io.write_png(sdir / f"{k:06d}.png", img)
    np.savetxt(sdir / "K.txt", K_train)
    (sdir / "frames.txt").write_text("".join(f"{k:06d}.png\n" for k in range(3)))
    train = nyu.NYUDataset(tmp_path / "nyu", "train")[0][("K", 0)]
    test = get_dataset("nyu", root=str(root), split="test")[0][("K", 0)]
    old = get_dataset("nyu", root=str(root), split="test", input_crop=nyu.FULL_FRAME)[0][("K", 0)]
    torch.testing.assert_close(test, train)
    assert test[0, 0] / old[0, 0] == pytest.approx(640 / 608) and test[1, 1] / old[1, 1] == pytest.approx(480 / 448)


@pytest.mark.parametrize("choice", [("bian", None), ("bian", "none"), ("p2net", None)])
def test_constant_model_scores_the_literal_region(root, choice):
    p = get_protocol("nyu", *choice)
    y0, y1, x0, x1 = PROTOCOLS[choice][1]
    gt = coded_depth()[y0:y1, x0:x1].astype(np.float64)
    pred = np.clip(np.median(gt), 0.1, 10.0)
    ds = get_dataset("nyu", root=str(root), split="test", input_crop=p.input_crop)
    res = evaluate.evaluate_depth_model(ConstantDepth(), ds, p, progress=False)
    assert res["n"] == 2 and res["model"]["abs_rel"] == pytest.approx(np.mean(np.abs(gt - pred) / gt), rel=1e-5)
    e, _ = evaluate_depth(torch.from_numpy(gt).float(), torch.ones(gt.shape))  # the same through metrics directly
    assert res["constant_depth"]["rmse"] == pytest.approx(e["rmse"], rel=1e-5)


def test_a_dataset_fed_for_another_protocol_is_refused(root):
    ds = get_dataset("nyu", root=str(root), split="test")  # the training crop
    with pytest.raises(ValueError, match=r"region \(16, 464, 16, 624\).*expects \(44, 471, 40, 601\)"):
        evaluate.evaluate_depth_model(ConstantDepth(), ds, get_protocol("nyu", "p2net"), progress=False)


def test_bad_choices():
    with pytest.raises(ValueError, match="unknown crop 'kitti'"):
        get_protocol("nyu", crop="kitti")
    with pytest.raises(ValueError, match="unknown input_crop 'half'"):
        get_protocol("nyu", input_crop="half")
    with pytest.raises(ValueError, match="NYUv2's protocol"):
        get_protocol("euroc", crop="p2net")
    with pytest.raises(ValueError, match="leaves the 640x480 image"):
        nyu.check_region((0, 481, 0, 640))


def test_cli_selects_the_protocol(root, tiny_ckpt, tmp_path, capsys):
    got = {}
    for flags in ([], ["--crop", "p2net"], ["--input-crop", "none"]):
        out = tmp_path / "_".join(flags or ["default"])
        assert evaluate.main(["--checkpoint", str(tiny_ckpt), "--data", "nyu", "--root", str(root), "--out",
                              str(out), "--figures", "0", *flags]) == 0
        m = json.loads((out / "metrics.json").read_text())
        got[tuple(flags)] = m
        assert m["n"] == 2
    assert got[()]["protocol"]["input_crop"] == [16, 464, 16, 624]
    assert got[("--crop", "p2net")]["protocol"]["input_crop"] == got[("--crop", "p2net")]["protocol"]["crop"] == \
        [44, 471, 40, 601]
    assert got[("--input-crop", "none")]["protocol"] == {"note": get_protocol("nyu", input_crop="none").note,
                                                          "crop": [45, 471, 41, 601], "input_crop": [0, 480, 0, 640]}
    y0, y1, x0, x1 = PROTOCOLS[("p2net", None)][1]
    gt = coded_depth()[y0:y1, x0:x1].astype(np.float64)
    assert got[("--crop", "p2net")]["constant_depth"]["abs_rel"] == pytest.approx(
        np.mean(np.abs(gt - np.median(gt)) / gt), rel=1e-5)
    assert "P2Net's protocol" in capsys.readouterr().out
    assert evaluate.main(["--checkpoint", str(tiny_ckpt), "--data", "tum", "--crop", "p2net", "--out",
                          str(tmp_path / "x")]) == 2
