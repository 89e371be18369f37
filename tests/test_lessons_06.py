"""Notebook 06 lessons (mi_lib.lessons.n06_residual_pose): exact residual composition and the figure callbacks."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from mi_lib.config import resolve  # noqa: E402
from mi_lib.lessons import n06_residual_pose as L  # noqa: E402
from mi_lib.model import MonoIndoor  # noqa: E402


@pytest.fixture(scope="module")
def pair():
    return L.load_pairs(64, 96, num_scenes=2, frames_per_scene=4)[0]


def _check(fig):
    assert isinstance(fig, matplotlib.figure.Figure) and fig.axes
    plt.close(fig)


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
    hand = L.load_pairs(64, 96, indices=[3], num_scenes=2, frames_per_scene=4)[0]
    assert not torch.allclose(got["T_gt"], hand["T_gt"]) and not torch.equal(got["depth"], hand["depth"])


def test_params():
    p = L.pose_net_params((16,))[16]
    assert p["total"] == p["shared encoder"] + p["initial head"] + p["residual head(s)"]


def test_spoil_family():
    torch.testing.assert_close(L.spoil(5.0, 3.0, s=0.0), torch.eye(4)[None])
    rot, trans, _ = L.pose_errors(L.spoil(5.0, 3.0), torch.eye(4)[None])
    assert rot == pytest.approx(5.0, abs=1e-4) and trans == pytest.approx(3.0, abs=1e-4)


@pytest.mark.parametrize("rot,trans,k", [(4.0, 4.0, 1), (0.0, 0.0, 1), (10.0, 20.0, 3), (1.0, 0.0, 5)])
def test_analytic_stages(pair, rot, trans, k):
    a = L.analytic_stages(pair, rot, trans, k)
    assert len(a["stages"]) == k + 1
    torch.testing.assert_close(a["stages"][-1]["T"], pair["T_gt"], atol=1e-5, rtol=0)
    assert a["stages"][-1]["photo_once"] == pytest.approx(a["gt_photo"], abs=1e-4)
    errs = [s["rot_err"] for s in a["stages"]]
    assert all(e1 <= e0 + 1e-6 for e0, e1 in zip(errs, errs[1:]))
    if rot > 0:
        assert a["stages"][0]["photo"] > a["gt_photo"]
    for stage in (0, k, 99):
        _check(L.draw_stage(a, stage))


def test_analytic_rejects_zero_steps(pair):
    with pytest.raises(ValueError):
        L.analytic_stages(pair, 4.0, 4.0, 0)


def test_model_stages(pair):
    torch.manual_seed(0)
    model = MonoIndoor(resolve("full,tiny").model).eval()
    m = L.model_stages(model, pair)
    out = m["pose_out"]
    torch.testing.assert_close(m["stages"][-1]["T"], out["T"])
    torch.testing.assert_close(out["T"], out["T_init"] @ out["T_res"][0])
    for stage in (0, 1):
        _check(L.draw_stage(m, stage))
    st = L.model_stage_stats(model, [pair, pair])
    assert st["n"] == 2 and len(st["rot_err"]) == 2
    assert "residual 1" in L.format_stats(st)


@pytest.mark.parametrize("rot,trans,k,stage", [(4.0, 4.0, 1, 0), (0.0, 0.0, 2, 2), (15.0, 30.0, 4, 9)])
def test_draw_analytic(pair, rot, trans, k, stage):
    _check(L.draw_analytic(pair, rot, trans, k, stage))
