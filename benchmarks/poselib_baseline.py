"""PoseLib as a baseline: our rig and poses in its conventions (``pip install -e ".[bench]"``).

Imported by the benchmarks only; the suite never needs PoseLib to run.
"""

from __future__ import annotations

from rigval.geometry import matrix_to_quaternion


def available() -> bool:
    try:
        import poselib  # noqa: F401
    except ImportError:
        return False
    return True


NOT_INSTALLED = "not installed (pip install -e '.[bench]')"


def pose(T_a_b):
    """PoseLib's CameraPose (x_a = R x_b + t) of a 4x4 transform ``T_a_b``."""
    import poselib
    p = poselib.CameraPose()
    q = matrix_to_quaternion(T_a_b[:3, :3])
    p.q = [q[3], q[0], q[1], q[2]]
    p.t = T_a_b[:3, 3]
    return p


def rig_arguments(rig):
    """``(camera_ext, cameras)`` of ``refine_generalized_absolute_pose``: each camera's ``T_cam_rig`` and its
    OpenCV model with all 8 distortion coefficients (PoseLib's ``FULL_OPENCV``)."""
    cams = [{"model": "FULL_OPENCV", "width": c.width, "height": c.height,
             "params": [c.fx, c.fy, c.cx, c.cy, *c.dist8]} for c in rig.cameras]
    return [pose(T) for T in rig.T_cam_rig], cams


def points_per_camera(rig, camera_index, uv, points_world):
    """PoseLib's per-camera lists of 2D points (px) and 3D points (mm)."""
    return ([uv[camera_index == k] for k in range(rig.n_cameras)],
            [points_world[camera_index == k] for k in range(rig.n_cameras)])
