"""Camera model, rig, control field and SE(3)/SO(3) helpers (NumPy, OpenCV)."""

from .camera import Camera, distort_normalized, pad_distortion, project_camera_points
from .rig import ControlField, Rig
from .transforms import (invert_transform, look_at_rotation, make_transform, matrix_to_quaternion, mean_pose,
                         matrix_to_rotvec, perturb_pose, pose_difference, quaternion_to_matrix,
                         rotvec_to_matrix, skew, transform_from_rotvec, transform_points)

__all__ = [
    "Camera", "ControlField", "Rig", "distort_normalized", "pad_distortion", "project_camera_points",
    "invert_transform", "look_at_rotation", "make_transform", "matrix_to_quaternion", "mean_pose",
    "matrix_to_rotvec", "perturb_pose", "pose_difference", "quaternion_to_matrix",
    "rotvec_to_matrix", "skew", "transform_from_rotvec", "transform_points",
]
