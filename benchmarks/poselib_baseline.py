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


def camera(c):
    """PoseLib's ``Camera`` object of our camera ``c``, in the smallest of its models that is exact for the lens
    (PoseLib's fastest call: its ``Camera`` objects are about 1.3 x faster than camera dictionaries, and each
    model evaluates only its own coefficients): ``PINHOLE`` without distortion, ``OPENCV`` for k1 k2 p1 p2,
    ``FULL_OPENCV`` for the rational model, ``OPENCV_FISHEYE`` for the equidistant lens."""
    import poselib
    k = [c.fx, c.fy, c.cx, c.cy]
    if c.lens_model == "equidistant":
        return poselib.Camera("OPENCV_FISHEYE", [*k, *c.lens[:4]], c.width, c.height)
    d = c.dist8
    if not d.any():
        return poselib.Camera("PINHOLE", k, c.width, c.height)
    if not d[4:].any():
        return poselib.Camera("OPENCV", [*k, *d[:4]], c.width, c.height)
    return poselib.Camera("FULL_OPENCV", [*k, *d], c.width, c.height)


def rig_arguments(rig):
    """``(camera_ext, cameras)`` of ``refine_generalized_absolute_pose``: each camera's ``T_cam_rig`` and its
    :func:`camera`."""
    return [pose(T) for T in rig.T_cam_rig], [camera(c) for c in rig.cameras]


def points_per_camera(rig, camera_index, uv, points_world):
    """PoseLib's per-camera lists of 2D points (px) and 3D points (mm)."""
    return ([uv[camera_index == k] for k in range(rig.n_cameras)],
            [points_world[camera_index == k] for k in range(rig.n_cameras)])
