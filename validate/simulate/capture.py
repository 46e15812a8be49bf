"""Synthetic static captures, written as the very session a real rig would produce.

The *true* geometry renders the observations; the session's rig and control-field
files carry the *nominal* geometry, which differs from the truth by the injected
systematic errors (control-field scale and survey errors, camera extrinsic
errors). Repetition does not average those away, which is the point of injecting them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

import numpy as np
import pandas as pd

from ..geometry.rig import ControlField, Rig
from ..geometry.transforms import make_transform, rotvec_to_matrix
from ..io.point_files import poses_to_frame
from ..io.session import GroundTruth, Session
from .render import RenderConfig, render_frame
from .scene import Scene, SceneConfig, default_pose, make_scene, visible_leds


@dataclass
class CaptureConfig:
    """What the synthetic capture contains, and its noise and injected errors."""

    n_frames: int = 100                 # repeated frames per static pose
    frame_rate_hz: float = 30.0
    pixel_sigma_px: float = 1.2         # spot-centre noise of the detections (see docs/simulation.md)
    dropout_probability: float = 0.02   # chance an LED spot is missed in a frame
    spurious_per_camera: float = 0.0    # mean number of false spots per camera and frame
    labelled: bool = True               # detections carry LED ids
    render_frames: int = 0              # how many of the first frames also get images
    control_field_scale_ppm: float = 0.0  # nominal = true scaled about the room centre
    control_field_error_mm: float = 0.0   # random survey error per coordinate (std)
    extrinsic_error: dict = field(default_factory=dict)  # {camera: [rx, ry, rz deg, x, y, z mm]}
    seed: int = 2019

    @classmethod
    def from_dict(cls, d: dict) -> "CaptureConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown capture parameter(s) {sorted(unknown)}; known: {sorted(known)}")
        return cls(**d)

    def to_dict(self) -> dict:
        return asdict(self)


def nominal_geometry(scene: Scene, cfg: CaptureConfig, rng: np.random.Generator):
    """The rig and control field a lab would *believe*, from the true ones and the injected errors."""
    X = scene.control_field.xyz
    centre = np.array([0.0, 0.0, scene.config.room_mm[2] / 2.0])
    Xn = centre + (X - centre) * (1.0 + cfg.control_field_scale_ppm * 1e-6)
    Xn = Xn + rng.normal(0.0, cfg.control_field_error_mm, X.shape) if cfg.control_field_error_mm else Xn
    field_ = ControlField(scene.control_field.ids, Xn, scene.control_field.sigma)
    T = scene.rig.T_rig_cam.copy()
    for name, err in (cfg.extrinsic_error or {}).items():
        k = scene.rig.index(name)
        e = np.asarray(err, dtype=float)
        dT = make_transform(rotvec_to_matrix(np.radians(e[:3])), e[3:])
        T[k] = T[k] @ dT
    return scene.rig.with_extrinsics(T), field_


def simulate_static(scene: Scene | None = None, poses: np.ndarray | None = None,
                    cfg: CaptureConfig | None = None, render: RenderConfig | None = None,
                    metadata: dict | None = None) -> Session:
    """A static capture: ``cfg.n_frames`` repeated frames at each pose of ``poses``.

    Parameters
    ----------
    scene : Scene, the true geometry (default: :func:`make_scene`).
    poses : (p, 4, 4) ``T_world_rig``, true poses (default: one, :func:`default_pose`).
    cfg, render : capture and rendering parameters.
    metadata : extra session metadata (operator, site, ...).

    Returns
    -------
    Session with nominal rig and field, detections, optional images and ground truth.
    """
    scene = scene or make_scene()
    cfg = cfg or CaptureConfig()
    render = render or RenderConfig()
    poses = np.asarray(default_pose() if poses is None else poses, dtype=float).reshape(-1, 4, 4)
    rng = np.random.default_rng(cfg.seed)
    rig_nominal, field_nominal = nominal_geometry(scene, cfg, rng)
    names = np.array(scene.rig.names)
    brightness = render.spot_peak_dn * np.clip(
        1.0 + render.spot_peak_spread * rng.standard_normal(len(scene.control_field)), 0.3, 1.6)

    rows, gt_rows, pose_rows, images, frame_rows = [], [], [], {}, []
    frame = 0
    for T in poses:
        cam, led, uv_true = visible_leds(scene, T)
        for _ in range(cfg.n_frames):
            t = frame / cfg.frame_rate_hz
            keep = rng.random(led.size) >= cfg.dropout_probability
            uv = uv_true + rng.normal(0.0, cfg.pixel_sigma_px, uv_true.shape)
            c, l, u = cam[keep], led[keep], uv[keep]
            n_spur = rng.poisson(cfg.spurious_per_camera, scene.rig.n_cameras) if cfg.spurious_per_camera else \
                np.zeros(scene.rig.n_cameras, int)
            sc = np.repeat(np.arange(scene.rig.n_cameras), n_spur)
            w = np.array([scene.rig.cameras[k].width for k in sc])
            h = np.array([scene.rig.cameras[k].height for k in sc])
            su = np.stack([rng.uniform(0, 1, sc.size) * (w - 1), rng.uniform(0, 1, sc.size) * (h - 1)], 1) \
                if sc.size else np.zeros((0, 2))
            all_c = np.concatenate([c, sc])
            all_uv = np.concatenate([u, su])
            true_led = np.concatenate([scene.control_field.ids[l], np.full(sc.size, "")])
            true_uv = np.concatenate([uv_true[keep], np.full((sc.size, 2), np.nan)])
            order = np.argsort(all_c, kind="stable")
            df = pd.DataFrame({"frame": frame, "time_s": t, "camera": names[all_c[order]],
                               "u_px": all_uv[order, 0], "v_px": all_uv[order, 1]})
            if cfg.labelled:
                df["led_id"] = pd.Series(true_led[order]).replace("", np.nan).to_numpy()
            rows.append(df)
            g = df[["frame", "time_s", "camera", "u_px", "v_px"]].copy()
            g["true_led_id"] = true_led[order]
            g["true_u_px"] = true_uv[order, 0]
            g["true_v_px"] = true_uv[order, 1]
            gt_rows.append(g)
            pose_rows.append((frame, t, T))
            if frame < cfg.render_frames:
                frame_rows.append((frame, t))
                for k, camera in enumerate(scene.rig.cameras):
                    sel = c == k
                    images[(frame, camera.name)] = render_frame(
                        (camera.height, camera.width), u[sel], brightness[l[sel]], render, rng)
            frame += 1

    det = pd.concat(rows, ignore_index=True)
    gt_det = pd.concat(gt_rows, ignore_index=True)
    gt_poses = poses_to_frame([p[0] for p in pose_rows], [p[1] for p in pose_rows],
                              np.stack([p[2] for p in pose_rows]))
    meta = {
        "session_id": f"SIM-static-{cfg.seed}",
        "rig_serial": scene.rig.serial,
        "site": "synthetic room",
        "operator": "simulator",
        "description": "synthetic static capture",
        "instruments": [],
        "environment": {"temperature_C": 20.0, "humidity_percent": 45.0},
        "synthetic": {"scene": scene.config.to_dict(), "capture": cfg.to_dict(), "render": render.to_dict()},
    }
    meta.update(metadata or {})
    frames = pd.DataFrame(frame_rows, columns=["frame", "time_s"]) if frame_rows else None
    return Session(meta, rig_nominal, field_nominal, det, frames, images,
                   GroundTruth(gt_poses, gt_det, scene.rig, scene.control_field))


def default_session(**capture_overrides) -> Session:
    """The default scenario's static capture (used by the demo and the tests)."""
    return simulate_static(make_scene(SceneConfig()), cfg=CaptureConfig(**capture_overrides))
