"""The estimator's compiled kernels built on every worker at once on a fresh installation.

A kernel compiles the first time a process calls it and is then read from the on-disk cache
(:mod:`rigval.compiled`). On a fresh installation every worker of a process pool would compile the
same kernels side by side: on the main job's first run two workers each spent about 17 s on them. The
tasks here split the estimator's kernels between the workers instead, each on a tiny problem whose
arrays have the types the real calls give them (so that the cache serves the real calls), before the
pool takes its first task (:func:`rigval.parallel.executor`, ``warm_up=``):

* :func:`resection` compiles the robust resection (the attempt kernel with its Levenberg-Marquardt loop,
  the collinearity rows), the attempt kernel first;
* :func:`leaves_and_tracking` compiles the small kernels the resection calls (in the order it calls
  them, so the other worker finds most of them in the cache), then the tracking's (the predicted
  image, the matching, the SE(3) prediction and quaternions), then the projection of points.

Side by side on 2 cores with an empty cache, in the main job's first run, the two compiled for 7.5-8.9 s and
7.3-9.4 s (four runs; their processes started 2.3 s into the run). Before the attempt kernel came first, the
resection's task compiled the check of the observations and the rotation vectors itself before it, and
ended about a second later.

A run on sessions of images (:func:`tasks_for`) compiles the spot extraction for its images' type on one
worker (17-19 s in one process, empty cache) and everything else on the other (18-20 s): the robust
resection, the acquisition without a prior, the tracking's kernels; before, every worker compiled the spot extraction itself after the
warm-up, and the command's process the acquisition.

With a filled cache each task takes milliseconds. No result depends on them.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np


def _tiny_scene():
    """A 2-camera rig looking down -z and +x, 8 LEDs before each camera, their exact pixels (pinhole)."""
    from ..geometry.camera import Camera
    from ..geometry.rig import Rig
    cameras = [Camera(f"warm{k}", 640, 480, 500.0, 500.0, 320.0, 240.0, np.zeros(5)) for k in range(2)]
    T_rig_cam = np.tile(np.eye(4), (2, 1, 1))
    T_rig_cam[1, :3, :3] = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]   # camera 1's z is the rig's x
    rig = Rig(cameras, T_rig_cam)
    grid = np.array([[x, y] for x in (-300.0, -100.0, 100.0, 300.0) for y in (-200.0, 200.0)])
    X_cam = np.column_stack([grid, np.full(len(grid), 2000.0)])
    idx = np.repeat([0, 1], len(grid))
    X_world = np.concatenate([X_cam @ T_rig_cam[k, :3, :3].T + T_rig_cam[k, :3, 3] for k in range(2)])
    uv = np.concatenate([500.0 * X_cam[:, :2] / X_cam[:, 2:] + [320.0, 240.0]] * 2)
    return rig, idx, uv, X_world


def _prior() -> np.ndarray:
    """``T_world_rig`` 1 deg about x and 10 mm along x off the tiny scene's pose, made with NumPy alone (the
    compiled rotation vector's kernel is the other worker's)."""
    a = np.radians(1.0)
    T = np.eye(4)
    T[1:3, 1:3] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    T[0, 3] = 10.0
    return T


def resection():
    """Compile the robust resection (a fit from a prior 1 deg and 10 mm off): its attempt kernel first, so
    that the small kernels it calls come from the cache the other worker fills meanwhile, then
    :func:`rigval.estimator.pose.resection.resect` around it (whose check of the observations the other
    worker has compiled by then)."""
    from .pose.collinearity import ObservationProblem
    from .pose.resection import resect
    from .pose.robust_fit import AttemptSettings, attempt
    rig, idx, uv, X = _tiny_scene()
    T = _prior()
    attempt(ObservationProblem(rig, idx, uv, X), T[:3, :3].copy(), T[:3, 3].copy(), np.full(len(idx), 100.0),
            AttemptSettings(0, 3.0, True, True, 13.8, 4, 50, 1e-10, 1e-12))
    resect(rig, idx, uv, X, T, sigma_px=0.1)


def leaves_and_tracking():
    """Compile the resection's small kernels (in the order its kernel calls them), then the tracking's, then
    the projection of points."""
    from ..geometry.camera import distort_normalized, project_camera_points
    from ..geometry.rig import ControlField
    from ..geometry.transforms import matrix_to_quaternion, rodrigues, rotvec_to_matrix, transform_from_rotvec
    from .dense import inverse6, matmul3, median, scaled_condition, solve6
    from .pose.collinearity import usable_observations
    from .pose.snooping import observation_test
    from .tracking.correspondence import match_by_group, match_mutual_nearest, predicted_image
    from .tracking.prediction import predict_pose
    N = 2.0 * np.eye(6)
    median(np.arange(5.0))
    solve6(N, np.ones(6), 1e-15)
    rodrigues(np.array([0.01, 0.0, 0.0]), np.empty((3, 3)))
    matmul3(np.eye(3), np.eye(3))
    inverse6(N)
    observation_test(np.zeros((4, 2)), np.ones((4, 2, 6)), np.ones(4, np.bool_), np.ones(4), np.eye(6))
    scaled_condition(N)
    rig, idx, uv, X = _tiny_scene()
    usable_observations(uv, X, np.ones(len(idx)), True)
    transform_from_rotvec(np.zeros(3), np.zeros(3))
    field = ControlField(np.arange(len(X)), X, np.ones(len(X)))
    poses = [transform_from_rotvec(np.radians([0.0, 0.0, a]), [a, 0.0, 0.0]) for a in (0.0, 1.0)]
    T = predict_pose([0.0, 0.1], poses, 0.2)
    pc, pl, puv = predicted_image(rig, field.xyz, T)
    match_by_group(np.ascontiguousarray(uv), np.asarray(idx, np.int64), puv, pc, rig.n_cameras, 0.5, np.inf)
    match_mutual_nearest(uv[:8], puv[:8])
    matrix_to_quaternion(T[:3, :3])
    rotvec_to_matrix(np.zeros((2, 3)))
    f, c, d = rig.per_camera_arrays()
    project_camera_points(X[:8], f[0], c[0], d[0])
    distort_normalized(uv[:8] / 1000.0, d[0])


def _tiny_image(dtype) -> np.ndarray:
    """A 64 x 64 frame of ``dtype`` with two bright round spots (sigma 1.3 px) on a background of 100 DN."""
    y, x = np.mgrid[0:64, 0:64]
    image = np.full((64, 64), 100.0)
    for u, v in ((20.3, 30.7), (45.1, 15.2)):
        image += 150.0 * np.exp(-((x - u) ** 2 + (y - v) ** 2) / (2 * 1.3 ** 2))
    return image.astype(dtype)


def images(dtypes=("uint16",)):
    """Compile the spot extraction for images of each of ``dtypes`` (a full frame, then tracking's windows
    around predicted spots).

    Parameters
    ----------
    dtypes : names of NumPy dtypes (``"uint16"``, ``"uint8"``), the images' types.
    """
    from .image.spots import extract_spots, extract_spots_roi
    for dtype in dtypes:
        image = _tiny_image(np.dtype(dtype))
        extract_spots(image)
        extract_spots_roi(image, np.array([[20.0, 31.0], [45.0, 15.0]]))


def estimator():
    """:func:`resection`, the acquisition without a prior (P3P on a base of three spots of a camera), then
    :func:`leaves_and_tracking` (whose small kernels the resection has compiled by then)."""
    from ..geometry.rig import ControlField
    from .tracking.acquisition import AcquisitionConfig, base_hypotheses
    resection()
    rig, idx, uv, X = _tiny_scene()
    base_hypotheses(rig, ControlField(np.arange(len(X)).astype(str), X, np.ones((len(X), 3))), 0, uv[:3], uv[3:8],
                    AcquisitionConfig())
    leaves_and_tracking()


#: the tasks, one per worker, that :func:`rigval.parallel.executor` runs first
KERNELS = (resection, leaves_and_tracking)


def tasks_for(folders) -> tuple:
    """The warm-up tasks of a run on the session folders ``folders`` (each a session, or a folder of
    sessions, as ``--session`` names them): :data:`KERNELS`; where a session has images, the spot extraction
    for the type of its first image on one worker (:func:`images`, 17-19 s in one process), while the other
    compiles the rest (:func:`estimator`, 18-20 s).

    Parameters
    ----------
    folders : iterable of paths; a folder that cannot be read adds nothing (reading it for the run says why).

    Returns
    -------
    tuple of callables without arguments, one per worker (:func:`rigval.parallel.executor`'s ``warm_up``).
    """
    dtypes = sorted({d for folder in folders for d in _image_dtypes(Path(folder))})
    return KERNELS if not dtypes else (functools.partial(images, tuple(dtypes)), estimator)


def _image_dtypes(folder: Path) -> set:
    """The type of the first image of each session in ``folder`` (itself a session, or its sub-folders)."""
    from ..io.errors import InputError
    from ..io.images import read_frame_images
    from ..io.session import read_session
    found = set()
    inside = [folder] if (folder / "session.yaml").is_file() else [f.parent for f in sorted(folder.glob("*/session.yaml"))]
    for session_folder in inside:
        try:
            sequence = read_session(session_folder, load_images=False, load_detections=False).image_sequence
            where = next((w for _, _, w in sequence.tasks() if w), None) if sequence is not None else None
            if where:
                first = next(iter(where))
                found.add(read_frame_images({first: where[first]})[first].dtype.name)
        except (InputError, OSError, ValueError):
            continue
    return found
