"""Notebook 06 lesson code (mi_lib.lessons.n06_residual_pose): the pairs, the known pose error and the pose errors,
the figure, the tables and the stage-1 log summary. The stage loop, the composition and the residual PoseNet's forward
are written in the notebook's cells and asserted equal to mi_lib.networks.residual_pose there (tests/test_residual_pose.py
tests the library)."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from mi_lib.geometry import rotation_angle_deg, warp  # noqa: E402
from mi_lib.lessons import n06_residual_pose as L  # noqa: E402
from mi_lib.lessons.common import sample_pair  # noqa: E402


@pytest.fixture(scope="module")
def pair():
    return L.load_pairs(64, 96, num_scenes=2, frames_per_scene=4)[0]


def test_pair_layout(pair):
    assert pair["target"].shape == (1, 3, 64, 96) and pair["depth"].shape == (1, 1, 64, 96)
    assert pair["T_gt"].shape == (1, 4, 4) and pair["rot_gt_deg"] > 0


def test_pairs_follow_the_requested_world():
    """mode/stride reach the dataset: the walkthrough pair's GT pose is that world's, not the hand-held one's."""
    from mi_lib.data.synthetic.dataset import SyntheticDataset
    got = L.load_pairs(64, 96, indices=[3], num_scenes=2, frames_per_scene=4, mode="walkthrough", stride=1)[0]
    ds = SyntheticDataset("test", num_scenes=2, frames_per_scene=4, height=64, width=96, frame_ids=(0, 1),
                          mode="walkthrough", stride=1)
    torch.testing.assert_close(got["T_gt"][0].float(), torch.as_tensor(ds[3][("T_gt", 1)]).float())
    for key, value in sample_pair(ds[3]).items():  # the sample's target, source +1, GT depth, K and pose
        assert torch.equal(got[key], value), key
    assert torch.equal(got["source"][0], ds[3][("color", 1, 0)]) and got["depth"].shape == (1, 1, 64, 96)
    hand = L.load_pairs(64, 96, indices=[3], num_scenes=2, frames_per_scene=4)[0]
    assert not torch.allclose(got["T_gt"], hand["T_gt"]) and not torch.equal(got["depth"], hand["depth"])


def test_spoil_family():
    torch.testing.assert_close(L.spoil(5.0, 3.0, s=0.0), torch.eye(4)[None])
    rot, trans, _ = L.pose_errors(L.spoil(5.0, 3.0), torch.eye(4)[None])
    assert rot == pytest.approx(5.0, abs=1e-4) and trans == pytest.approx(3.0, abs=1e-4)
    # E(s) is the error scaled by s: rotations about the same axis add up, the translation scales with s
    R = lambda T: T[:, :3, :3]  # noqa: E731
    torch.testing.assert_close(R(L.spoil(4.0, 6.0, s=0.25)) @ R(L.spoil(4.0, 6.0, s=0.75)), R(L.spoil(4.0, 6.0)),
                               atol=1e-6, rtol=0)
    torch.testing.assert_close(4 * L.spoil(4.0, 6.0, s=0.25)[:, :3, 3], L.spoil(4.0, 6.0)[:, :3, 3])


def test_pose_errors():
    T_gt = L.spoil(20.0, 30.0, axis=(1.0, -0.3, 0.2), direction=(0.2, 0.1, 1.0))
    for E in (L.spoil(3.0, 0.0), L.spoil(0.0, 5.0)):  # an error on either side: the rotation error is E's angle
        rot, _, _ = L.pose_errors(T_gt @ E, T_gt)
        assert rot == pytest.approx(float(rotation_angle_deg(E.double())[0]), abs=1e-4)
        assert L.pose_errors(E @ T_gt, T_gt)[0] == pytest.approx(rot, abs=1e-4)
    assert L.pose_errors(T_gt, T_gt)[:2] == pytest.approx((0.0, 0.0), abs=1e-5)  # atan2: exact at 0 deg
    scaled = T_gt.clone()
    scaled[:, :3, 3] *= 2.0  # the same direction twice as far: translation error, no direction error
    _, trans, tdir = L.pose_errors(scaled, T_gt)
    assert trans == pytest.approx(float(T_gt[0, :3, 3].norm()) * 100, rel=1e-5) and tdir == pytest.approx(0.0, abs=1e-3)
    flipped = T_gt.clone()
    flipped[:, :3, 3] *= -1.0
    assert L.pose_errors(flipped, T_gt)[2] == pytest.approx(180.0, abs=1e-3)


def _stage_data(pair, k):
    """The layout draw_stage reads: k + 1 stages, the view of stage i the source warped with T_gt E(1 - i / k)."""
    E = [L.spoil(4.0, 4.0, s=1 - i / k) for i in range(k + 1)]
    stages = []
    for i, e in enumerate(E):
        view, _ = warp(pair["source"], pair["depth"], pair["T_gt"] @ e, pair["K"], pair["inv_K"])
        stages.append({"view": view, "photo": 0.2 - 0.1 * i / k, "photo_once": 0.19 - 0.1 * i / k,
                       "rot_err": 4.0 * (1 - i / k)})
    mask = warp(pair["source"], pair["depth"], pair["T_gt"], pair["K"], pair["inv_K"])[1]
    return {"stages": stages, "target": pair["target"], "mask": mask, "gt_photo": 0.05, "label": f"{k} steps"}


@pytest.mark.parametrize("k,stage,shown", [(1, 0, 0), (3, 2, 2), (2, 9, 2), (2, -1, 0)])  # stage clipped to 0..k
def test_draw_stage(pair, k, stage, shown):
    data = _stage_data(pair, k)
    fig = L.draw_stage(data, stage)
    titles = [ax.get_title() for ax in fig.axes]
    assert len(fig.axes) == 5  # three images, the curves and their twin axis
    assert titles[1] == f"stage {shown}: V_{shown + 1} (uses A_0..A_{shown})"
    assert titles[2] == f"error: {data['stages'][shown]['photo']:.4f} (GT pose 0.0500)" and titles[3] == f"{k} steps"
    curves = fig.axes[3].get_lines()
    assert list(curves[0].get_ydata()) == [s["photo"] for s in data["stages"]]
    assert list(fig.axes[4].get_lines()[0].get_ydata()) == [s["rot_err"] for s in data["stages"]]
    plt.close(fig)


def _stats(rot, photo_once, rot_gt=0.98):
    n = len(rot)
    return {"rot_err": np.array(rot), "trans_dir_err": np.linspace(30.0, 20.0, n), "photo_once": np.array(photo_once),
            "photo": np.array(photo_once) + 0.001, "gt_photo": 0.0158, "identity_photo": 0.1191, "rot_gt": rot_gt}


def test_format_stats():
    lines = L.format_stats(_stats([1.506, 1.312], [0.0575, 0.0309])).splitlines()
    assert len(lines) == 1 + 2 + 2 and lines[0].startswith("stage")
    assert lines[1].split()[-4:] == ["1.506", "30.00", "0.0575", "0.0585"] and "initial A_0" in lines[1]
    assert "+ residual 1" in lines[2] and lines[2].split()[-4:] == ["1.312", "20.00", "0.0309", "0.0319"]
    assert lines[3].split()[-1] == "0.0158"
    assert lines[4].split()[-2:] == ["0.980", "0.1191"]  # the identity row: the GT rotation is its rotation error
    no_rot_gt = _stats([1.0], [0.05])
    del no_rot_gt["rot_gt"]
    assert L.format_stats(no_rot_gt).splitlines()[-1].split()[-1] == "0.1191"


def test_format_preset_stats():
    stats = {"monodepth2": _stats([1.768], [0.0549]), "full": _stats([1.506, 1.312], [0.0575, 0.0309])}
    text = L.format_preset_stats(stats).splitlines()
    assert len(text) == 1 + 2 + 2 and text[0].startswith("model")
    # no residual block: the initial pose is the final one
    assert text[1].split() == ["monodepth2", "0", "0.0549", "0.0549", "1.768", "30"]
    assert text[2].split() == ["full", "1", "0.0575", "0.0309", "1.312", "20"]
    assert text[3].split() == ["GT", "pose", "0.0158"] and text[4].split() == ["identity", "0.1191", "0.980"]


def test_automask_summary():
    steps = np.arange(25, 1025, 25)  # 40 logged values
    v = np.full(40, 0.5)
    v[20:] = 0.2  # drops at the 21st value (step 525); the 4-value means: 0.425, 0.35, then 0.275 at step 575
    s = L.automask_summary({"step": steps, "automask_frac": v})
    assert s["first"] == pytest.approx(0.5) and s["end"] == pytest.approx(0.2) and s["last"] == pytest.approx(0.2)
    assert s["takeoff"] == 575
    stuck = L.automask_summary({"step": steps, "automask_frac": np.full(40, 0.45)})
    assert stuck["takeoff"] is None and stuck["last"] == pytest.approx(0.45)
    # one low value does not count as a take-off with run=4, it does with run=1
    spike = np.full(40, 0.5)
    spike[10] = 0.05
    assert L.automask_summary({"step": steps, "automask_frac": spike})["takeoff"] is None
    assert L.automask_summary({"step": steps, "automask_frac": spike}, run=1)["takeoff"] == 275
    with pytest.raises(ValueError):
        L.automask_summary({"step": steps[:3], "automask_frac": v[:3]})


def test_automask_summary_of_a_log_file(tmp_path):
    """Reads through notebook 08's train_log_series, which notebook 06 uses for the shipped stage-1 logs."""
    from mi_lib.train.log import train_log_series
    path = tmp_path / "log_stage1.csv"
    rows = ["step,split,automask_frac,val_abs_rel"]
    rows += [f"{25 * i},train,{0.5 if i <= 12 else 0.05}," for i in range(1, 21)]
    rows += ["500,val,,0.2"]
    path.write_text("\n".join(rows) + "\n")
    s = L.automask_summary(train_log_series(path))
    # first low value at step 325; the 4-value mean ending at step 350 is (0.5 + 0.5 + 0.05 + 0.05) / 4 = 0.275
    assert s["end"] == pytest.approx(0.05) and s["first"] == pytest.approx(0.5) and s["takeoff"] == 350
