"""GT depth is read only when something uses it (issue: an 8-bit depth PNG killed self-supervised training).

Self-supervised training (``make_dataset(cfg, "train")``) never reads the depth files of a real dataset; scoring
(``evaluate``, also ``--split train``) and supervision (``upper_bound``) do, and a wrongly encoded depth file then
gives one clear error.
"""
from __future__ import annotations

import numpy as np
import pytest

from mi_lib.evaluate import protocols as evaluate
from mi_lib.config.loading import apply_overrides, resolve
from mi_lib.data.loader import make_dataset
from mi_lib.train.loop import main as train_main

from test_real_formats import make_tum

TINY = ["model.width=8", "data.height=64", "data.width=64", "train.batch_size=1", "train.max_steps=2",
        "train.threads=1", "train.epochs=1", "train.val_every=-1"]


@pytest.fixture()
def tum8(tmp_path):
    """A TUM sequence in the official layout whose depth PNGs are 8-bit (a wrong export)."""
    make_tum(tmp_path / "rgbd_dataset_freiburg1_fixture", depth_value=50, depth_dtype=np.uint8)
    return tmp_path


def test_training_set_reads_no_depth_scoring_set_does(tum8):
    cfg = apply_overrides(resolve("monodepth2", None, TINY), {"data.name": "tum", "data.root": str(tum8),
                                                               "model.frame_ids": [0, -1, 1]})
    sample = make_dataset(cfg, "train")[0]
    assert "depth_gt" not in sample and ("color", -1, 0) in sample  # the frames are there, the depth is not
    with pytest.raises(ValueError, match=r"expected a 16-bit"):
        make_dataset(cfg, "train", depth=True)[0]  # asked for: read, and the bad file is named


def test_train_cli_succeeds_and_evaluate_names_the_bad_depth(tum8, tmp_path, capsys):
    out = tmp_path / "run"
    assert train_main(["--data", "tum", "--root", str(tum8), "--out", str(out), "--set", *TINY]) == 0
    assert (out / "last.pt").is_file()
    capsys.readouterr()
    rc = evaluate.main(["--checkpoint", str(out / "last.pt"), "--split", "train", "--out", str(tmp_path / "ev")])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]
    assert rc == 2 and len(err) == 1 and "expected a 16-bit" in err[0] and "depth/100.0" in err[0]


def test_a_truncated_tum_colour_frame_is_named_when_the_dataset_is_built(tmp_path):
    """Checked from the file headers before training (as for ``--data folder`` / ``rgbd``), not at step N."""
    from mi_lib.data.tum import TUMDataset
    seq = tmp_path / "rgbd_dataset_freiburg1_fixture"
    make_tum(seq)
    TUMDataset(tmp_path, height=64, width=64)
    victim = sorted((seq / "rgb").iterdir())[1]
    data = victim.read_bytes()
    victim.write_bytes(data[: len(data) // 2])  # a copy cut short
    with pytest.raises(ValueError, match=rf"{victim.name}: truncated image"):
        TUMDataset(tmp_path, height=64, width=64)
