"""MonoIndoor Lab: self-supervised monocular depth estimation for indoor scenes (Ji et al., ICCV 2021).

Layers (bottom to top): geometry -> losses -> networks -> model -> train / evaluate / predict / ablation / bench.
"""
from . import geometry
from .geometry import (disp_to_depth, pose_vec_to_mat, axis_angle_to_matrix, matrix_to_axis_angle, invert_pose,
                       make_T, backproject, project, warp, warp_depth, scale_intrinsics, intrinsics_pyramid)

__version__ = "0.1.0"
