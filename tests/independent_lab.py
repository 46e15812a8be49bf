"""A "captured lab" written for the tests, independently of ``rigval.simulate``.

Its own rig (three cameras looking out of a rig at odd angles, each with its own intrinsics and
distortion), its own LED field (a hall with LEDs on columns and walls at irregular heights, each
LED facing into the hall), visibility from the LEDs' emission cone and the camera's range, and
projection by ``cv2.projectPoints`` alone. Nothing here imports ``rigval.simulate``; the suite's
readers see only the files it writes.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

HALL_MM = (14000.0, 9000.0, 5000.0)     # x, y, z extent; the origin at the hall's centre, floor at z = 0


@dataclass
class LabCamera:
    name: str
    K: np.ndarray             # (3, 3)
    dist: np.ndarray          # (5,) OpenCV k1 k2 p1 p2 k3
    size: tuple               # (width, height) px
    T_rig_cam: np.ndarray     # (4, 4)


def lab_rig() -> list[LabCamera]:
    """Three cameras, 72-118 degrees apart, tilted up and down, with different lenses."""
    specs = [("front", 1850.0, 1844.0, (2048, 1536), (0.0, 8.0, 0.0), (-0.11, 0.09, 0.0004, -0.0002, -0.01)),
             ("left", 2230.0, 2236.0, (2448, 2048), (118.0, -12.0, 4.0), (-0.06, 0.04, -0.0003, 0.0001, 0.0)),
             ("right", 1620.0, 1617.0, (2048, 1536), (-125.0, 20.0, -3.0), (-0.15, 0.12, 0.0, 0.0003, -0.02))]
    cams = []
    for name, fx, fy, size, (yaw, pitch, roll), dist in specs:
        # camera z looks along the rig's horizontal direction `yaw`, tilted by `pitch`
        R_rig_cam = (Rotation.from_euler("zyx", [yaw, 0, 0], degrees=True)
                     * Rotation.from_euler("xyz", [-90.0 - pitch, 0, 0], degrees=True)
                     * Rotation.from_euler("z", roll, degrees=True)).as_matrix()
        # look direction of that camera in the rig frame is R @ [0, 0, 1]; cameras sit 150 mm out
        T = np.eye(4)
        T[:3, :3] = R_rig_cam
        T[:3, 3] = 150.0 * (R_rig_cam @ [0.0, 0.0, 1.0]) + [0.0, 0.0, 40.0]
        cx, cy = size[0] / 2 + 7.3, size[1] / 2 - 5.1
        cams.append(LabCamera(name, np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), np.array(dist), size, T))
    return cams


def lab_field(seed: int = 3):
    """LEDs on the four walls and on six columns, at irregular heights: ids (N,), xyz (N, 3) mm,
    emission normals (N, 3)."""
    rng = np.random.default_rng(seed)
    X, Y = HALL_MM[0] / 2, HALL_MM[1] / 2
    pts, normals = [], []
    for along, fixed, normal in ((np.arange(-X + 700, X, 1500.0), ("y", -Y), (0, 1, 0)),
                                 (np.arange(-X + 1100, X, 1500.0), ("y", Y), (0, -1, 0)),
                                 (np.arange(-Y + 800, Y, 1400.0), ("x", -X), (1, 0, 0)),
                                 (np.arange(-Y + 500, Y, 1400.0), ("x", X), (-1, 0, 0))):
        for a in along:
            for h in rng.choice([700.0, 1500.0, 2300.0, 3200.0, 4100.0], 3, replace=False):
                p = [a + rng.uniform(-250, 250), fixed[1]] if fixed[0] == "y" else [fixed[1], a + rng.uniform(-250, 250)]
                pts.append([*p, h + rng.uniform(-150, 150)])
                normals.append(normal)
    for cx, cy in ((-3500, -1800), (0, 2200), (3500, -1800), (-3500, 2200), (3500, 2200), (0, -2200)):
        for ang in (0, 90, 180, 270):
            n = np.array([np.cos(np.radians(ang)), np.sin(np.radians(ang)), 0.0])
            pts.append([cx + 200 * n[0], cy + 200 * n[1], rng.uniform(1200, 3600)])
            normals.append(n)
    xyz = np.array(pts, float)
    ids = np.array([f"LED-{i:03d}" for i in range(len(xyz))])
    return ids, xyz, np.array(normals, float)


def random_rig_pose(rng) -> np.ndarray:
    """A ``T_world_rig`` anywhere in the hall's middle (1 m from walls and columns' ring) at any heading,
    tilted by up to 20 degrees."""
    t = [rng.uniform(-5000, 5000), rng.uniform(-3000, 3000), rng.uniform(900, 2400)]
    R = (Rotation.from_euler("z", rng.uniform(-180, 180), degrees=True)
         * Rotation.from_rotvec(np.r_[rng.normal(0, 1, 2), 0.0] / np.sqrt(2) * np.radians(rng.uniform(0, 20))))
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R.as_matrix(), t
    return T


def observe(cams, xyz, normals, T_world_rig, *, max_range_mm=12000.0, cone_deg=70.0, margin_px=6.0):
    """What each camera sees: list of (camera index, LED index (n,), uv (n, 2)) by cv2.projectPoints."""
    out = []
    for k, cam in enumerate(cams):
        T_cam_world = np.linalg.inv(T_world_rig @ cam.T_rig_cam)
        Xc = xyz @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        centre = (T_world_rig @ cam.T_rig_cam)[:3, 3]
        to_cam = centre - xyz
        dist = np.linalg.norm(to_cam, axis=1)
        facing = np.einsum("ij,ij->i", to_cam, normals) / dist > np.cos(np.radians(cone_deg))
        rvec, _ = cv2.Rodrigues(T_cam_world[:3, :3])
        uv, _ = cv2.projectPoints(xyz.reshape(-1, 1, 3), rvec, T_cam_world[:3, 3], cam.K, cam.dist)
        uv = uv.reshape(-1, 2)
        w, h = cam.size
        # the lens model is only valid inside the field of view: keep points within 60 deg of the axis
        in_view = Xc[:, 2] > np.cos(np.radians(60.0)) * np.linalg.norm(Xc, axis=1)
        inside = (uv[:, 0] > margin_px) & (uv[:, 0] < w - 1 - margin_px) & (uv[:, 1] > margin_px) & \
            (uv[:, 1] < h - 1 - margin_px)
        keep = np.flatnonzero(in_view & inside & facing & (dist < max_range_mm))
        out.append((k, keep, uv[keep]))
    return out


def spots(cams, xyz, normals, T_world_rig, rng, *, sigma_px=0.1, dropout=0.05, spurious=1):
    """A frame of unlabelled spots: camera index (m,), uv (m, 2), true LED index (m,) (-1: spurious)."""
    ci, uvs, truth = [], [], []
    for k, leds, uv in observe(cams, xyz, normals, T_world_rig):
        keep = rng.random(leds.size) >= dropout
        w, h = cams[k].size
        extra = rng.uniform([0, 0], [w, h], (spurious, 2))
        ci.append(np.full(keep.sum() + spurious, k))
        uvs.append(np.vstack([uv[keep] + rng.normal(0, sigma_px, (keep.sum(), 2)), extra]))
        truth.append(np.r_[leds[keep], np.full(spurious, -1)])
    order = rng.permutation(sum(len(t) for t in truth))
    return np.concatenate(ci)[order], np.vstack(uvs)[order], np.concatenate(truth)[order]


def as_rigval(cams, ids, xyz, sigma_mm=0.02):
    """The lab's rig and field as the suite's objects (what its rig and field files would say)."""
    from rigval.geometry.camera import Camera
    from rigval.geometry.rig import ControlField, Rig
    rig = Rig(tuple(Camera(c.name, c.size[0], c.size[1], c.K[0, 0], c.K[1, 1], c.K[0, 2], c.K[1, 2], c.dist)
                    for c in cams), np.stack([c.T_rig_cam for c in cams]), serial="LAB-RIG-0007")
    return rig, ControlField(ids, xyz, np.full(xyz.shape, sigma_mm))
