"""Which points of a field each camera of a rig sees, at many rig poses at once."""

from __future__ import annotations

import numpy as np

from .transforms import invert_transform

#: nearest a point may be in front of a camera to be seen (mm)
MIN_DEPTH_MM = 100.0


def visible_points(rig, points_world: np.ndarray, T_world_rig: np.ndarray, *, normals: np.ndarray | None = None,
                   max_view_angle_deg: float = 90.0, max_range_mm: float = np.inf, margin_px: float = 4.0,
                   chunk: int = 256):
    """Which points each camera sees at each of many poses, in one vectorised pass per camera and chunk.

    Parameters
    ----------
    rig : the rig (its cameras and ``T_rig_cam``).
    points_world : (N, 3) mm, world frame.
    T_world_rig : (F, 4, 4) rig poses, mm.
    normals : (N, 3) unit emission normals (world frame): a point is seen only within ``max_view_angle_deg`` of
        its normal (an LED's cone). None: every point in front of a camera counts (no cone known).
    max_range_mm : a point farther from the camera centre is not seen.
    margin_px : a point is seen at least this far inside the image.
    chunk : poses per pass (bounds the memory: ``chunk`` x N x 3 floats per camera).

    Returns
    -------
    frame : (k,) int, index into ``T_world_rig``; camera_index : (k,) int; point_index : (k,) int;
    uv : (k, 2) px (noise-free). Ordered by frame, then camera, then point.
    """
    X = np.asarray(points_world, float)
    T_world_rig = np.asarray(T_world_rig, float).reshape(-1, 4, 4)
    cos_max = np.cos(np.radians(max_view_angle_deg))
    frames, cams, leds, uvs = [], [], [], []
    for lo in range(0, T_world_rig.shape[0], chunk):
        T = T_world_rig[lo:lo + chunk]
        T_rig_world = invert_transform(T)
        for k, cam in enumerate(rig.cameras):
            T_cam_world = rig.T_cam_rig[k] @ T_rig_world                        # (f, 4, 4)
            Xc = np.einsum("fij,nj->fni", T_cam_world[:, :3, :3], X) + T_cam_world[:, None, :3, 3]
            to_cam = (T @ rig.T_rig_cam[k])[:, None, :3, 3] - X[None]            # point to camera centre
            dist = np.linalg.norm(to_cam, axis=2)
            seen = (Xc[..., 2] > MIN_DEPTH_MM) & (dist < max_range_mm)
            if normals is not None:
                seen &= np.einsum("fnj,nj->fn", to_cam, normals) / dist > cos_max
            f, n = np.nonzero(seen)
            P = Xc[f, n]
            uv = cam.project(P) if f.size else np.zeros((0, 2))
            # Strongly distorted rays far outside the field can fold back into the image: keep
            # only points whose undistorted direction is also inside the ideal image (a fisheye's
            # ideal image is unbounded: its rays within the angle its lens maps one to one).
            if cam.lens_model == "radtan":
                ideal = P[:, :2] / P[:, 2:3] * cam.focal + cam.principal_point
                inside = cam.in_image(ideal, -200.0)
            else:
                inside = np.hypot(P[:, 0], P[:, 1]) < np.tan(cam.monotonic_angle) * P[:, 2]
            ok = cam.in_image(uv, margin_px) & inside if f.size else np.zeros(0, bool)
            frames.append(f[ok] + lo)
            cams.append(np.full(int(ok.sum()), k))
            leds.append(n[ok])
            uvs.append(uv[ok])
    frame, cam, led, uv = (np.concatenate(frames), np.concatenate(cams), np.concatenate(leds),
                           np.concatenate(uvs).reshape(-1, 2))
    order = np.lexsort((led, cam, frame))
    return frame[order], cam[order], led[order], uv[order]
