"""Every results table from the CLI (issue: Tables 5 and 7 could not be produced): ``mi_lib.evaluate`` prints the
7-Scenes depth per scene beside Table 5 and the EuRoC odometry per sequence beside Table 7, on files written here
in each dataset's official layout; ``mi_lib.experiments.ablation --table 1`` runs the scale-network rows."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from mi_lib.experiments import ablation
from mi_lib.evaluate import protocols as evaluate
from mi_lib.checkpoint import build_model
from mi_lib.data.registry import PAPER_TABLES

from test_real_formats import make_mav0


@pytest.fixture(scope="module")
def ckpt(tiny_ckpt):
    return tiny_ckpt  # tests/conftest.py


def write_7scenes(root, scenes=("chess", "fire"), n=4):
    """Scenes in the extracted official layout: seq-01 (TrainSplit), seq-02 (TestSplit), frames with depth (mm)."""
    for k, scene in enumerate(scenes):
        for seq in ("seq-01", "seq-02"):
            d = root / scene / seq
            d.mkdir(parents=True)
            for i in range(n):
                cv2.imwrite(str(d / f"frame-{i:06d}.color.png"), np.full((48, 64, 3), 30 * i + k, np.uint8))
                depth = (1000 * (1 + k) + 20 * np.arange(64)[None, :] + np.zeros((48, 1))).astype(np.uint16)
                cv2.imwrite(str(d / f"frame-{i:06d}.depth.png"), depth)
                np.savetxt(d / f"frame-{i:06d}.pose.txt", np.eye(4))
        (root / scene / "TrainSplit.txt").write_text("sequence1\n")
        (root / scene / "TestSplit.txt").write_text("sequence2\n")
        np.savetxt(root / scene / "camera-intrinsics.txt", [[60, 0, 31.5], [0, 60, 23.5], [0, 0, 1]])


def test_7scenes_per_scene_beside_table_5(ckpt, tmp_path, capsys):
    write_7scenes(tmp_path / "7s")
    rc = evaluate.main(["--checkpoint", str(ckpt), "--data", "7scenes", "--root", str(tmp_path / "7s"),
                        "--out", str(tmp_path / "ev"), "--figures", "0"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "Table 5" in out
    for scene in ("chess", "fire"):  # each scene: ours, then the paper's MonoIndoor before and after FT
        assert f"{scene}: full" in out and f"{scene}: paper MonoIndoor, after FT" in out
    after = PAPER_TABLES["7scenes"]["chess MonoIndoor after FT"]
    line = next(ln for ln in out.splitlines() if ln.startswith("chess: paper MonoIndoor, after FT"))
    assert line.split()[-2:] == [f"{after['abs_rel']:.3f}", f"{after['a1']:.3f}"]
    per = json.loads((tmp_path / "ev" / "metrics.json").read_text())["per_scene"]
    assert list(per) == ["chess", "fire"]
    both = json.loads((tmp_path / "ev" / "metrics.json").read_text())["full"]["abs_rel"]
    assert np.isclose(both, (per["chess"]["abs_rel"] + per["fire"]["abs_rel"]) / 2)  # 1 test frame each


def test_per_scene_errors_groups_by_scene_name():
    res = {"per_image": [{"abs_rel": 0.1}, {"abs_rel": 0.3}, {"abs_rel": 0.5}],
           "scenes": ["chess/seq-03", "fire/seq-01", "chess/seq-05"]}
    assert evaluate.per_scene_errors(res) == {"chess": {"abs_rel": pytest.approx(0.3)}, "fire": {"abs_rel": 0.3}}


def test_euroc_odometry_beside_table_7(ckpt, tmp_path, capsys):
    for seq in ("V1_03_difficult", "V2_01_easy"):
        make_mav0(tmp_path / "euroc" / seq, n=5)
    rc = evaluate.main(["--checkpoint", str(ckpt), "--data", "euroc", "--root", str(tmp_path / "euroc"),
                        "--split", "odometry", "--out", str(tmp_path / "ev")])
    out = capsys.readouterr().out
    assert rc == 0, out
    rows = json.loads((tmp_path / "ev" / "odometry.json").read_text())
    assert list(rows) == ["V1_03_difficult: full", "V1_03: paper Monodepth2", "V1_03: paper MonoIndoor",
                          "V2_01_easy: full", "V2_01: paper Monodepth2", "V2_01: paper MonoIndoor"]
    for k in ("V1_03_difficult: full", "V2_01_easy: full"):
        assert set(rows[k]) == {"ate", "rpe_m", "rpe_deg"} and all(np.isfinite(v) for v in rows[k].values())
    assert rows["V2_01: paper MonoIndoor"] == PAPER_TABLES["euroc_odometry"]["V2_01 MonoIndoor"]
    assert "ATE(m)" in out and "V2_01: paper MonoIndoor" in out


def test_ablation_table_1_trains_the_scale_network_rows(tmp_path, capsys, monkeypatch):
    seen = []

    def fake_train(cfg, resume=True, progress=True):  # the rows' configs, without minutes of training
        seen.append((cfg.preset, cfg.model.scale_net, cfg.model.scale_attention, cfg.model.scale_head,
                     cfg.model.num_residual))
        torch.manual_seed(0)
        return {"model": build_model(cfg)}
    monkeypatch.setattr(ablation, "train", fake_train)
    rc = ablation.main(["--table", "1", "--out", str(tmp_path / "ab"), "--steps", "1", "--eval-samples", "2",
                        "--set", "data.num_scenes=1", "data.val_scenes=1", "data.frames_per_scene=4"])
    out = capsys.readouterr().out
    assert rc == 0, out
    presets = [s[0].split(",")[0] for s in seen]
    assert presets == ["scalecnn", "scalenet", "regressor_plain", "regressor_attn", "full"]
    assert all(s[4] == 1 for s in seen)  # every Table 1 row has the residual pose block, as the paper
    assert seen[0][1] == "cnn" and seen[1][1] == "resnet" and seen[2][2:4] == (False, "direct")
    for label in ablation.TABLE1_LABELS.values():
        assert label in out
    assert "paper (EuRoC V2_01, Table 1)" in out and "0.125" in out  # the paper's row III +att +prob beside ours
