"""Every device-dependent branch, checked on the CPU (issue 15, item 6), so the first GPU run has nothing left to find:
``train.amp`` (bfloat16 autocast on the CPU, float16 + loss scaler on CUDA; the geometry stays float32), the move of
every batch key to the device, the resume's CPU-side checkpoint read, and the GPU check's quick CPU mode."""
import pytest
import torch

from mi_lib.experiments import gpu_check
from mi_lib.train import loop as train_mod
from mi_lib.train import run as run_mod  # the run's set-up: model build, checkpoint reads
from mi_lib.experiments.bench import fake_batch
from mi_lib.checkpoint import build_model
from mi_lib.config.loading import resolve
from mi_lib.data.loader import EpochSampler, make_dataset, make_loader, to_device
from mi_lib.geometry import warp
from mi_lib.train.device import amp_context, amp_dtype, amp_scaler, pick_device
from mi_lib.train.loop import train

TINY = {"data.height": 64, "data.width": 64, "data.num_scenes": 1, "data.frames_per_scene": 6, "data.val_scenes": 1,
        "train.batch_size": 2, "train.log_every": 1, "train.ckpt_every": 1000, "model.width": 8,
        "train.val_every": -1}
CPU = torch.device("cpu")


def _cfg(tmp_path, name="run", **kw):
    return resolve("full", overrides={**TINY, "train.out_dir": str(tmp_path / name), **kw})


# --- train.amp ------------------------------------------------------------------------------------------------------

def test_amp_dtype_per_device():
    assert amp_dtype(CPU, False) is None and amp_dtype(torch.device("cuda"), False) is None
    assert amp_dtype(CPU, True) == torch.bfloat16
    assert amp_dtype(torch.device("cuda"), True) == torch.float16
    with pytest.raises(ValueError, match="train.amp=true.*'meta'.*train.amp=false"):
        amp_dtype(torch.device("meta"), True)
    assert not amp_scaler(torch.bfloat16).is_enabled() and not amp_scaler(None).is_enabled()


def test_amp_runs_the_networks_in_bfloat16_and_the_geometry_in_float32():
    torch.manual_seed(0)
    model = build_model(resolve("full", overrides={"model.width": 8})).train()
    batch = fake_batch(2, 64, 64, CPU)
    with amp_context(CPU, torch.bfloat16):
        out = model(batch)
    assert out[("disp", 0)].dtype == torch.bfloat16  # autocast is on: the decoder ran in half precision
    for key in [("depth", 0, 0), ("depth", 0, 3), ("depth_src", 1), "scale", "scale_probs", "attention", ("T", -1),
                ("T", 1), ("T_init", 1), ("T_res", 1, 0), ("color", -1, 0), ("color", 1, 2), ("color_stage", 1, 0)]:
        assert out[key].dtype == torch.float32, key
    # the synthesized view is the float32 warp of the source with the (float32) depth and pose
    K, inv_K = batch[("K", 0)], batch[("inv_K", 0)]
    want, _ = warp(batch[("color", 1, 0)], out[("depth", 0, 0)], out[("T", 1)], K, inv_K)
    torch.testing.assert_close(out[("color", 1, 0)], want, rtol=0, atol=1e-6)


def _spy_model_dtype(monkeypatch):
    """Record the dtype of the depth encoder's first feature at every training forward pass."""
    seen = []

    def build(cfg, **kw):
        model = build_model(cfg, **kw)
        model.depth_encoder.register_forward_hook(lambda m, i, o: seen.append(o[0].dtype))
        return model
    monkeypatch.setattr(run_mod, "build_model", build)
    return seen


@pytest.mark.parametrize("amp, dtype", [(False, torch.float32), (True, torch.bfloat16)])
def test_train_amp_on_the_cpu_is_bfloat16_autocast(tmp_path, monkeypatch, amp, dtype):
    seen = _spy_model_dtype(monkeypatch)
    rows = []
    res = train(_cfg(tmp_path, **{"train.amp": amp, "train.max_steps": 2, "train.device": "cpu"}), progress=False,
                callback=lambda step, row: rows.append(row))
    assert res["stopped"] == "done" and res["step"] == 2
    assert seen == [dtype, dtype]
    assert all(torch.isfinite(torch.tensor(r["loss"])) for r in rows) and len(rows) == 2


def test_cuda_asked_without_cuda_is_refused():
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    with pytest.raises(ValueError, match="no CUDA device"):
        pick_device("cuda")
    assert pick_device("auto") == CPU


# --- every batch key to the device ----------------------------------------------------------------------------------

def _real_batch(tmp_path):
    cfg = _cfg(tmp_path)
    data = make_dataset(cfg, "val", depth=True)  # with depth_gt, as evaluation reads it
    return next(iter(make_loader(data, EpochSampler(len(data)), 2, 0, 0, 0)))


def test_to_device_moves_every_tensor_of_a_real_batch(tmp_path):
    batch = _real_batch(tmp_path)
    tensors = {k for k, v in batch.items() if isinstance(v, torch.Tensor)}
    for key in [("color", 0, 0), ("color", -1, 3), ("color_aug", 1, 0), ("K", 0), ("inv_K", 3), ("T_gt", -1),
                ("T_gt", 1), "depth_gt", "index"]:
        assert key in tensors, key
    moved = to_device(batch, torch.device("meta"))  # a device that is not the CPU
    assert set(moved) == set(batch)
    for k in tensors:
        assert moved[k].device.type == "meta" and moved[k].shape == batch[k].shape, k
    assert moved["scene"] == batch["scene"]  # the non-tensors pass unchanged
    assert all(v.device.type == "meta" for v in fake_batch(1, 64, 64, torch.device("meta")).values())


def test_the_trainer_moves_each_batch_with_to_device(tmp_path, monkeypatch):
    calls = []

    def spy(batch, device):
        out = to_device(batch, device)
        calls.append((device, {k for k, v in batch.items() if isinstance(v, torch.Tensor)},
                      {k for k, v in out.items() if isinstance(v, torch.Tensor) and v.device == device}))
        return out
    monkeypatch.setattr(train_mod, "to_device", spy)
    train(_cfg(tmp_path, **{"train.max_steps": 2, "train.device": "cpu"}), progress=False)
    assert len(calls) == 2
    for device, tensors, on_device in calls:
        assert device == CPU and tensors == on_device and ("color_aug", 1, 0) in tensors


def test_resume_reads_the_checkpoint_on_the_cpu(tmp_path, monkeypatch):
    """A map_location that follows train.device would put the RNG state on the GPU, where set_rng_state refuses it:
    here every read that is not on the CPU lands on the ``meta`` device, which stands in for the GPU."""
    real = run_mod.load_checkpoint

    def read(path, map_location="cpu"):
        ckpt = real(path)
        if map_location != "cpu":
            ckpt["rng"]["torch"] = ckpt["rng"]["torch"].to("meta")
        return ckpt
    monkeypatch.setattr(run_mod, "load_checkpoint", read)
    train(_cfg(tmp_path, **{"train.max_steps": 1}), progress=False)
    res = train(_cfg(tmp_path, **{"train.max_steps": 2}), progress=False)
    assert res["step"] == 2 and res["stopped"] == "done"


# --- the GPU check ---------------------------------------------------------------------------------------------------

def test_gpu_check_quick_cpu_mode_runs_every_check(capsys):
    assert gpu_check.main(["--device", "cpu", "--quick"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# mi_lib gpu-check on CPU")
    table = out.splitlines()[1:6]
    assert table[0].split() == ["check", "setting", "img_per_s", "peak_mb", "status"]
    for line, check in zip(table[1:], ["step fp32", "step amp", "train", "eval"]):
        assert line.split()[:len(check.split())] == check.split() and line.split()[-1] == "ok", line
    assert "from fp32" in out and "AbsRel" in out


def test_gpu_check_without_cuda_says_so_and_exits_3(capsys):
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    assert gpu_check.main([]) == gpu_check.NO_CUDA == 3
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "no CUDA device" in out[0] and "--device cpu --quick" in out[0]
    assert gpu_check.main(["--device", "cpu"]) == 2  # the full sizes are for a GPU
