"""ONNX export of a model's depth path (issue 32, "ONNX export"; Sec. 3.2: depth = S x relative depth).

``python -m mi_lib.evaluate.export CHECKPOINT_OR_SHIPPED_NAME --onnx model.onnx [--height H --width W]`` writes the
depth network (with the scale network when the model factorizes depth) as one ONNX graph: images (N, 3, H, W) in
[0, 1] -> depth (N, 1, H, W) metres, what ``model.predict_depth`` gives, at the one input size chosen (default: the
training size). ``python -m mi_lib.evaluate.predict PATH --backend onnxruntime --onnx model.onnx`` runs it.
onnx and onnxruntime are the optional extra ``pip install -e ".[onnx]"``.
"""
from __future__ import annotations

import argparse
import inspect
import sys
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from mi_lib.checkpoint import load_model, shipped_checkpoint
from mi_lib.cli import description, user_errors
from mi_lib.data.common import check_resolution
from mi_lib.data.io import atomic_path

__all__ = ["OPSET", "INPUT_NAME", "OUTPUT_NAME", "DepthGraph", "resolve_checkpoint", "export_onnx", "OnnxDepth",
           "main"]

OPSET = 17
INPUT_NAME, OUTPUT_NAME = "images", "depth"


class DepthGraph(nn.Module):
    """The traced part of a model: ``predict_depth`` (depth decoder's scale 0, times S when factorized)."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.model.predict_depth(images)


def resolve_checkpoint(name_or_path: str) -> Path:
    """A checkpoint file, or the name of a shipped model (``full``, ``monodepth2``, ...) -> its path."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    if p.suffix or "/" in name_or_path or "\\" in name_or_path:
        raise FileNotFoundError(f"checkpoint not found: {p}")
    return shipped_checkpoint(name_or_path)


def export_onnx(model: nn.Module, path, height: int, width: int, opset: int = OPSET) -> Path:
    """Write ``model``'s depth path as ONNX to ``path`` (atomically) for input (N, 3, height, width), N dynamic;
    the legacy TorchScript exporter (``dynamo=False``: needs only the ``onnx`` package). Returns ``path``."""
    check_resolution(height, width)
    graph = DepthGraph(model.eval().cpu()).eval()
    x = torch.rand(1, 3, height, width, generator=torch.Generator().manual_seed(0))
    path = Path(path)
    with atomic_path(path, suffix=".onnx") as tmp, torch.no_grad(), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Constant folding")  # the decoder's strided slices: harmless
        warnings.filterwarnings("ignore", message="You are using the legacy TorchScript")  # dynamo=False, chosen
        # the networks' input checks read channel counts, constant for a fixed input size (tests/test_export.py's
        # parity test is the guard that the trace is right)
        warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
        torch.onnx.export(graph, (x,), tmp, input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                          dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
                          opset_version=opset, **_legacy_exporter())
    return path


def _legacy_exporter() -> dict:
    """``dynamo=False`` where torch.onnx.export has the switch (torch >= 2.5; older versions only trace)."""
    return {"dynamo": False} if "dynamo" in inspect.signature(torch.onnx.export).parameters else {}


class OnnxDepth:
    """An exported depth graph under onnxruntime (CPU): ``OnnxDepth(path)(x)`` maps (N, 3, H, W) float32 in [0, 1]
    to (N, 1, H, W) float32 metres; ``height``, ``width``: the input size it was exported at."""

    def __init__(self, path):
        try:
            import onnxruntime
        except ImportError:
            raise ValueError('--backend onnxruntime needs onnxruntime: pip install -e ".[onnx]" '
                             '(or pip install onnxruntime)') from None
        if not Path(path).is_file():
            raise FileNotFoundError(f"ONNX model not found: {path} (write one with python -m mi_lib.evaluate.export)")
        try:
            self.session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own (Fail, InvalidProtobuf, ...) for a damaged file
            raise ValueError(f"cannot load ONNX model {path}: {str(e).splitlines()[0]}") from None
        shape = self.session.get_inputs()[0].shape
        if len(shape) != 4 or not all(isinstance(v, int) for v in shape[2:]):
            raise ValueError(f"{path}: expected an input (N, 3, H, W) of fixed H, W (mi_lib.evaluate.export); "
                             f"got {shape}")
        self.height, self.width = int(shape[2]), int(shape[3])

    def __call__(self, images: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(images, dtype=np.float32)
        return self.session.run([OUTPUT_NAME], {INPUT_NAME: x})[0]


@user_errors
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m mi_lib.evaluate.export", description=description(__doc__))
    p.add_argument("checkpoint", help="a checkpoint from mi_lib.train, or a shipped model's name (full, monodepth2, ...)")
    p.add_argument("--onnx", required=True, help="the ONNX file to write")
    p.add_argument("--height", type=int, default=0, help="input height, a multiple of 32 (default: the training height)")
    p.add_argument("--width", type=int, default=0, help="input width, a multiple of 32 (default: the training width)")
    a = p.parse_args(argv)
    model, cfg = load_model(resolve_checkpoint(a.checkpoint))
    h, w = a.height or cfg.data.height, a.width or cfg.data.width
    try:
        import onnx  # noqa: F401  (torch.onnx.export needs it)
    except ImportError:
        raise ValueError('ONNX export needs the onnx package: pip install -e ".[onnx]" (or pip install onnx)') from None
    export_onnx(model, a.onnx, h, w)
    scale = "with its scale network" if model.scale_net is not None else "no scale network"
    print(f"wrote {a.onnx}: depth of {a.checkpoint} ({scale}) at {h}x{w} (images (N, 3, {h}, {w}) in [0, 1] -> "
          f"depth (N, 1, {h}, {w}) metres)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
