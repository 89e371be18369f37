"""mi_lib.evaluate.diagnose: each diagnostic on known answers, and the shipped models diagnosed as the issue measured them
(monodepth2 puts out one map for every image and loses to the layout prior; full reads its image)."""
import math

import pytest
import torch

from mi_lib.evaluate import diagnose as D
from mi_lib import geometry
from mi_lib.checkpoint import load_pretrained
from mi_lib.config.loading import resolve
from mi_lib.data.loader import make_dataset


def _rot_y(deg, t=(0.0, 0.0, 0.1)):
    a = math.radians(deg)
    T = torch.eye(4, dtype=torch.float64)
    T[0, 0], T[0, 2], T[2, 0], T[2, 2] = math.cos(a), math.sin(a), -math.sin(a), math.cos(a)
    T[:3, 3] = torch.tensor(t, dtype=torch.float64)
    return T


def test_pose_errors_of_the_truth_and_of_the_identity():
    gt = torch.stack([_rot_y(2.0), _rot_y(-4.0, (0.1, 0.0, 0.0))])
    exact = D.pose_errors(gt, gt)
    assert exact["rot_err_deg"] == pytest.approx(0.0, abs=1e-6) and exact["trans_cos"] == pytest.approx(1.0)
    assert exact["gt_rot_deg"] == pytest.approx(3.0)  # the mean of 2 and 4 degrees
    ident = torch.eye(4, dtype=torch.float64).expand(2, 4, 4).clone()
    ident[:, :3, 3] = gt[:, :3, 3]  # right translation, no rotation: the error is the GT rotation itself
    assert D.pose_errors(ident, gt)["rot_err_deg"] == pytest.approx(3.0)
    flipped = gt.clone()
    flipped[:, :3, 3] *= -1
    assert D.pose_errors(flipped, gt)["trans_cos"] == pytest.approx(-1.0)


def test_input_dependence_is_zero_for_one_map_and_one_for_the_truth():
    g = torch.Generator().manual_seed(0)
    gt = 1.0 + 4.0 * torch.rand(6, 8, 10, generator=g)
    assert D.input_dependence(gt, gt, 0.1, 20.0) == pytest.approx(1.0)
    scaled = gt * torch.linspace(0.5, 3.0, 6).view(-1, 1, 1)  # a per-image scale is divided out
    assert D.input_dependence(scaled, gt, 0.1, 20.0) == pytest.approx(1.0)
    one_map = gt[:1].expand(6, -1, -1) * torch.linspace(1, 2, 6).view(-1, 1, 1)
    assert D.input_dependence(one_map, gt, 0.1, 20.0) == pytest.approx(0.0, abs=1e-6)  # float32 maps


def test_sigmoid_use_quantiles_and_saturation():
    s = torch.cat([torch.zeros(10), torch.full((80,), 0.5), torch.ones(10)])
    u = D.sigmoid_use(s)
    assert u["saturated"] == pytest.approx(0.2) and u["p05"] == pytest.approx(0.0) and u["p95"] == pytest.approx(1.0)


def test_median_scaled_matches_each_images_gt_median():
    gt = torch.stack([torch.full((1, 4, 5), 2.0), torch.full((1, 4, 5), 6.0)])
    d = D.median_scaled(torch.full_like(gt, 0.5), gt)
    assert torch.allclose(d[0], torch.full_like(d[0], 2.0)) and torch.allclose(d[1], torch.full_like(d[1], 6.0))


def test_metric_errors_without_median_scaling_and_with_one_global_scale():
    gt = torch.stack([torch.full((4, 5), 2.0), torch.full((4, 5), 6.0)])
    pred = 2.0 * gt  # twice too far everywhere: median scaling hides it, the metric AbsRel does not
    rep = D.metric_errors(pred, gt, [0.5, 0.5], 0.1, 20.0)
    assert rep["abs_rel_metric"] == pytest.approx(1.0) and rep["abs_rel_global"] == pytest.approx(0.0, abs=1e-6)
    assert rep["scale_ratio_median"] == pytest.approx(0.5)
    one_map = torch.stack([torch.full((4, 5), 4.0)] * 2)  # one depth for both rooms: one scale cannot fit both
    rep = D.metric_errors(one_map, gt, [0.5, 1.5], 0.1, 20.0)
    assert rep["abs_rel_metric"] == pytest.approx((1.0 + 1 / 3) / 2)
    assert rep["abs_rel_global"] == pytest.approx((abs(4.0 - 2) / 2 + abs(4.0 - 6) / 6) / 2)  # the median scale is 1


def test_the_gt_depth_explains_the_frames_better_than_a_constant():
    cfg = resolve("full,tiny", "demo_synthetic", ["data.val_scenes=1", "data.diagnostics.val_frames_per_scene=6"])
    test = make_dataset(cfg, "test")
    batch = next(D._batches(test, 4))
    gt = batch["depth_gt"]
    const = D.median_scaled(torch.ones_like(gt), gt)
    assert D.photometric_ratio(batch, gt) < 0.8 * D.photometric_ratio(batch, const)
    assert geometry.rotation_angle_deg(batch[("T_gt", 1)].double()).mean() > 0  # a real motion between frames


@pytest.mark.parametrize("name, collapsed", [("monodepth2", True), ("full", False)])
def test_the_shipped_rows_diagnosed(name, collapsed):
    model, cfg = load_pretrained(name)
    rep = D.diagnose(model, cfg)  # the whole test split: 152 images of 4 unseen rooms
    assert rep["n"] == 152 and rep["abs_rel_layout_prior"] < rep["abs_rel_constant"]  # the prior is the harder bar
    assert rep["layout_prior_loss_over_gt"] > 1.5  # the images can teach depth: GT explains them far better
    if collapsed:  # one fixed ramp for every image, worse than the training set's mean map
        assert rep["input_dependence"] < 0.05 and rep["abs_rel_over_layout_prior"] > 1.0
    else:
        assert rep["input_dependence"] > 0.2 and rep["abs_rel_over_layout_prior"] < 1.0
    text = D.format_diagnosis(rep, name)
    assert "layout prior" in text and "identity" in text and text.startswith(f"{name}: 152 test images")


def test_cli_prints_the_report_and_writes_json(tmp_path, capsys):
    assert D.main(["df", "--max-samples", "16", "--json", str(tmp_path / "d.json")]) == 0
    out = capsys.readouterr().out
    assert "scale S:" in out and "span 1.00x" in out  # df's S is one constant: the dead scale head
    assert (tmp_path / "d.json").read_text().startswith("{")


def test_the_ablation_table_carries_both_references_and_the_diagnostic_columns():
    from mi_lib.experiments.ablation import format_ablation
    err = {"abs_rel": 0.2, "sq_rel": 0.2, "rmse": 0.7, "a1": 0.7, "a2": 0.9, "a3": 0.97}
    rows = {"monodepth2": {**err, "input_dependence": 0.002, "rot_err_deg": 1.5, "identity_rot_deg": 1.0,
                           "abs_rel_metric": 0.61},
            "layout_prior": err, "constant_depth": err}
    lines = format_ablation(rows, "budget").splitlines()
    assert lines[1].endswith("dep.  rot/id  metric")
    assert lines[2].split()[-3:] == ["0.00", "1.50", "0.610"]  # worse than predicting no motion; not metric
    assert lines[3].split()[-3:] == ["-", "-", "-"] and lines[3].startswith("layout_prior")
    assert "rot/id" not in format_ablation({"constant_depth": err}, "budget")  # plain rows: the old columns


def test_a_split_without_source_frames_gets_the_depth_diagnostics_only():
    """NYUv2's labelled test images have no neighbours and no poses: depth, dependence and sigmoid, no pose."""
    from mi_lib.evaluate.diagnose import layout_prior
    cfg = resolve("full,tiny", "demo_synthetic", ["data.val_scenes=1", "data.diagnostics.val_frames_per_scene=6"])
    test = make_dataset(cfg, "test")

    class Singles(torch.utils.data.Dataset):
        def __len__(self):
            return len(test)

        def __getitem__(self, i):
            return {k: v for k, v in test[i].items() if not (isinstance(k, tuple) and len(k) == 3 and k[1] != 0)
                    and not (isinstance(k, tuple) and k[0] == "T_gt")}
    model, _ = load_pretrained("full")
    c = D._collect(model.eval(), layout_prior(test), Singles(), 4, 0.1, 20.0)
    assert c["T"] == [] and c["loss"]["gt"] == [] and len(torch.cat(c["pred"])) == 4
