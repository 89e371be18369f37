"""MonoIndoor Lab: self-supervised monocular depth estimation for indoor scenes (Ji et al., ICCV 2021).

Layers (bottom to top): geometry -> losses -> networks -> residual_pose -> model -> train / evaluate / predict /
ablation / upper_bound / bench / demo. Beside them: data (synthetic world, real datasets, the sample layout),
metrics, viz, config, checkpoint. Training: ``from mi_lib.train import train`` (``mi_lib.train`` is the module;
there is no ``mi_lib.train()`` function that the module's import would shadow).
"""
import importlib

#: the package's public names -> the module that defines them. Imported on first use (PEP 562), so that
#: ``import mi_lib.data.synthetic`` (the renderer, data_scripts/make_synthetic.py) does not pull in the networks,
#: torchvision and torch._dynamo, about half the start-up time of a short script.
_LAZY = {
    **{m: None for m in ("data", "geometry", "losses", "metrics")},
    **{n: "checkpoint" for n in ("export_checkpoint", "load_model", "load_pretrained", "save_checkpoint",
                                 "shipped_checkpoint")},
    **{n: "config" for n in ("PRESETS", "Config", "DataConfig", "ModelConfig", "TrainConfig", "resolve")},
    **{n: "geometry" for n in ("axis_angle_to_matrix", "backproject", "disp_to_depth", "intrinsics_pyramid",
                               "invert_pose", "make_T", "matrix_to_axis_angle", "pose_vec_to_mat", "project",
                               "scale_intrinsics", "warp", "warp_depth")},
    **{n: "losses" for n in ("dssim", "photometric_error", "smoothness_loss", "depth_consistency")},
    **{n: "metrics" for n in ("compute_ate", "compute_depth_errors", "compute_rpe", "evaluate_depth")},
    "MonoIndoor": "model", "ResidualPoseNet": "residual_pose", "compose_residual": "residual_pose",
}


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'mi_lib' has no attribute {name!r}")
    module = _LAZY[name]
    value = importlib.import_module(f".{module or name}", __name__)
    value = value if module is None else getattr(value, name)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__version__ = "0.1.0"

__all__ = ["geometry", "losses", "metrics", "MonoIndoor", "ResidualPoseNet", "compose_residual", "Config",
           "ModelConfig", "TrainConfig", "DataConfig", "PRESETS", "resolve", "load_model", "load_pretrained",
           "save_checkpoint", "export_checkpoint", "shipped_checkpoint", "disp_to_depth", "pose_vec_to_mat",
           "axis_angle_to_matrix", "matrix_to_axis_angle", "invert_pose", "make_T", "backproject", "project", "warp",
           "warp_depth", "scale_intrinsics", "intrinsics_pyramid", "dssim", "photometric_error", "smoothness_loss",
           "depth_consistency", "compute_depth_errors", "evaluate_depth", "compute_ate", "compute_rpe"]

