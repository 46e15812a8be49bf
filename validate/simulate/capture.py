"""Synthetic static captures, written as the very session a real rig would produce.

The *true* geometry renders the observations; the session's rig and control-field
files carry the *nominal* geometry, which differs from the truth by the injected
systematic errors (control-field scale and survey errors, camera extrinsic
errors). Repetition does not average those away, which is the point of injecting them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..config import POSITIVE, ConfigMixin
from ..geometry.rig import ControlField
from ..geometry.transforms import make_transform, rotvec_to_matrix
from ..io.point_files import poses_to_frame
from ..io.session import GroundTruth, Session
from .render import RenderConfig, render_frame
from .scene import Scene, default_pose, make_scene, visible_leds, visible_leds_many


@dataclass
class CaptureConfig(ConfigMixin):
    """What the synthetic capture contains, and its noise and injected errors."""

    BOUNDS = {"n_frames": (1, 10_000_000), "frame_rate_hz": POSITIVE, "pixel_sigma_px": (0.0, 100.0),
              "dropout_probability": (0.0, 0.99), "spurious_per_camera": (0.0, 1000.0), "render_frames": (0, None),
              "control_field_scale_ppm": (-1e5, 1e5), "control_field_error_mm": (0.0, None), "exposure_s": (0.0, 1.0),
              "time_jitter_s": (0.0, None), "seed": (0, None)}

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
    exposure_s: float = 0.002           # exposure time: spots smear along their path (images)
    time_jitter_s: float = 0.0          # std of the error of recorded timestamps
    occlusions: list = field(default_factory=list)  # [{camera: cam0 | all, first_frame: 10, n_frames: 10}]
    dead_leds: list = field(default_factory=list)   # LED ids of the field that never light (dead or covered)
    seed: int = 2019



def nominal_geometry(scene: Scene, cfg: CaptureConfig, rng: np.random.Generator):
    """The rig and control field a lab would *believe*, from the true ones and the injected errors.

    Parameters
    ----------
    scene : Scene, the true geometry.
    cfg : CaptureConfig, the errors injected (extrinsic and control-point errors).
    rng : numpy Generator, seeded.

    Returns
    -------
    rig : Rig, the nominal rig file's.
    field : ControlField, the nominal field file's (world frame, mm).
    """
    X = scene.control_field.xyz
    centre = np.array([0.0, 0.0, scene.config.room_mm[2] / 2.0])
    Xn = centre + (X - centre) * (1.0 + cfg.control_field_scale_ppm * 1e-6)
    Xn = Xn + rng.normal(0.0, cfg.control_field_error_mm, X.shape) if cfg.control_field_error_mm else Xn
    field_ = ControlField(scene.control_field.ids, Xn, scene.control_field.sigma,
                          normals=scene.control_field.normals)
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
    cfg = cfg or CaptureConfig()
    poses = np.asarray(default_pose() if poses is None else poses, dtype=float).reshape(-1, 4, 4)
    T = np.repeat(poses, cfg.n_frames, axis=0)
    times = np.arange(T.shape[0]) / cfg.frame_rate_hz
    meta = {"session_id": f"SIM-static-{cfg.seed}", "description": "synthetic static capture"}
    meta.update(metadata or {})
    return simulate_sequence(scene, times, T, T, T, cfg, render, meta)


def simulate_motion(motion, duration_s: float, scene: Scene | None = None, cfg: CaptureConfig | None = None,
                    render: RenderConfig | None = None, metadata: dict | None = None) -> Session:
    """A dynamic capture of ``duration_s`` seconds at ``cfg.frame_rate_hz`` along ``motion``.

    ``motion`` is a callable ``times -> (n, 4, 4) T_world_rig`` (``rigval.simulate.motion``);
    rendered spots are smeared over ``cfg.exposure_s`` around each frame time.

    Parameters
    ----------
    motion : callable, ``times (n,) s -> (n, 4, 4)`` true ``T_world_rig``, mm.
    duration_s : float, s.
    scene, cfg, render, metadata : as :func:`simulate_static` takes them.

    Returns
    -------
    Session
    """
    cfg = cfg or CaptureConfig()
    times = np.arange(int(round(duration_s * cfg.frame_rate_hz))) / cfg.frame_rate_hz
    half = cfg.exposure_s / 2.0
    meta = {"session_id": f"SIM-{type(motion).__name__}-{cfg.seed}", "description": "synthetic dynamic capture",
            "motion": {"kind": type(motion).__name__,
                       **{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(motion).items()}}}
    meta.update(metadata or {})
    return simulate_sequence(scene, times, motion(times), motion(times - half), motion(times + half), cfg,
                             render, meta)


def _occluded(cfg: CaptureConfig, frame: int, names) -> np.ndarray:
    out = np.zeros(len(names), bool)
    for occ in cfg.occlusions or []:
        first = int(occ.get("first_frame", 0))
        if first <= frame < first + int(occ.get("n_frames", 1)):
            cam = occ.get("camera", "all")
            out |= np.ones(len(names), bool) if cam == "all" else (np.asarray(names) == cam)
    return out


def simulate_sequence(scene: Scene | None, times: np.ndarray, poses: np.ndarray, poses_start: np.ndarray,
                      poses_end: np.ndarray, cfg: CaptureConfig | None = None,
                      render: RenderConfig | None = None, metadata: dict | None = None) -> Session:
    """The session of a sequence of frames at true ``times`` (n,) and true poses (n, 4, 4).

    ``poses_start`` and ``poses_end`` are the poses at the start and end of each exposure
    (equal to ``poses`` for a still rig). Detections are the noisy mid-exposure projections,
    with dropouts, occluded cameras, spurious spots and timestamp jitter as ``cfg`` says.

    Parameters
    ----------
    scene : Scene or None (:func:`rigval.simulate.scene.make_scene`).
    times : (n,) array, s.
    poses, poses_start, poses_end : (n, 4, 4) arrays, true ``T_world_rig`` at mid, start and end of exposure, mm.
    cfg, render, metadata : as :func:`simulate_static` takes them.

    Returns
    -------
    Session
    """
    scene = scene or make_scene()
    cfg = cfg or CaptureConfig()
    render = render or RenderConfig()
    rng = np.random.default_rng(cfg.seed)
    rig_nominal, field_nominal = nominal_geometry(scene, cfg, rng)
    names = np.array(scene.rig.names)
    brightness = render.spot_peak_dn * np.clip(
        1.0 + render.spot_peak_spread * rng.standard_normal(len(scene.control_field)), 0.3, 1.6)

    images, frame_rows = {}, []
    stamped = times + (rng.normal(0.0, cfg.time_jitter_s, times.shape) if cfg.time_jitter_s else 0.0)
    seen_frame, seen_cam, seen_led, seen_uv = visible_leds_many(scene, poses)
    bounds = np.searchsorted(seen_frame, np.arange(len(poses) + 1))
    size = np.array([[c.width, c.height] for c in scene.rig.cameras], float)
    n_cam = scene.rig.n_cameras
    parts = []              # per frame: camera index, uv, LED index (-1: spurious), true uv; camera-sorted
    dead = np.isin(scene.control_field.ids.astype(str), [str(i) for i in cfg.dead_leds])
    for frame in range(len(poses)):
        a, b = bounds[frame], bounds[frame + 1]
        cam, led, uv_true = seen_cam[a:b], seen_led[a:b], seen_uv[a:b]
        occluded = _occluded(cfg, frame, names) if cfg.occlusions else np.zeros(n_cam, bool)
        keep = (rng.random(led.size) >= cfg.dropout_probability) & ~occluded[cam]
        if cfg.dead_leds:
            keep &= ~dead[led]
        uv = uv_true + rng.normal(0.0, cfg.pixel_sigma_px, uv_true.shape)
        keep &= np.all((uv >= -0.5) & (uv <= size[cam] - 0.5), axis=1)     # a camera reports no spot off its image
        c, l, u = cam[keep], led[keep], uv[keep]
        n_spur = rng.poisson(cfg.spurious_per_camera, n_cam) if cfg.spurious_per_camera else np.zeros(n_cam, int)
        n_spur[occluded] = 0
        sc = np.repeat(np.arange(n_cam), n_spur)
        su = np.stack([rng.uniform(0, 1, sc.size) * (size[sc, 0] - 1), rng.uniform(0, 1, sc.size) * (size[sc, 1] - 1)],
                      1) if sc.size else np.zeros((0, 2))
        all_c = np.concatenate([c, sc])
        order = np.argsort(all_c, kind="stable")
        parts.append((all_c[order], np.concatenate([u, su])[order], np.concatenate([l, np.full(sc.size, -1)])[order],
                      np.concatenate([uv_true[keep], np.full((sc.size, 2), np.nan)])[order]))
        if frame < cfg.render_frames:
            frame_rows.append((frame, stamped[frame]))
            _render_frame_images(scene, images, frame, c, l, u, poses_start[frame], poses_end[frame],
                                 brightness, render, rng, occluded)

    counts = np.array([p[0].size for p in parts], int)
    frame_of = np.repeat(np.arange(len(poses)), counts)
    cam_all, uv_all, led_all, true_uv = (np.concatenate([p[i] for p in parts]) for i in range(4))
    uv_all, true_uv = uv_all.reshape(-1, 2), true_uv.reshape(-1, 2)
    true_led = np.where(led_all >= 0, scene.control_field.ids[np.maximum(led_all, 0)], "").astype(object)
    det = pd.DataFrame({"frame": frame_of, "time_s": stamped[frame_of], "camera": names[cam_all].astype(object),
                        "u_px": uv_all[:, 0], "v_px": uv_all[:, 1]})
    gt_det = det.copy()
    if cfg.labelled:
        det["led_id"] = np.where(led_all >= 0, true_led, np.nan).astype(object)
    gt_det["true_led_id"] = true_led
    gt_det["true_u_px"], gt_det["true_v_px"] = true_uv[:, 0], true_uv[:, 1]
    gt_poses = poses_to_frame(np.arange(len(times)), times, poses)
    meta = {
        "session_id": f"SIM-{cfg.seed}",
        "rig_serial": scene.rig.serial,
        "site": "synthetic room",
        "operator": "simulator",
        "description": "synthetic capture",
        "instruments": [],
        "environment": {"temperature_C": 20.0, "humidity_percent": 45.0, "pressure_hPa": 1013.25},
        "synthetic": {"scene": scene.config.to_dict(), "capture": cfg.to_dict(), "render": render.to_dict()},
    }
    meta.update(metadata or {})
    frames = pd.DataFrame(frame_rows, columns=["frame", "time_s"]) if frame_rows else None
    return Session(meta, rig_nominal, field_nominal, det, frames, images,
                   GroundTruth(gt_poses, gt_det, scene.rig, scene.control_field))


def _render_frame_images(scene, images, frame, cam, led, uv, T_start, T_end, brightness, render, rng, occluded):
    """Images of one frame: each spot centred on its detection, smeared along its exposure path; an occluded
    camera (``occluded`` (C,) bool) shows the hand in front of it."""
    path = None
    if not np.allclose(T_start, T_end):
        c0, l0, u0 = visible_leds(scene, T_start, margin_px=-50.0)
        c1, l1, u1 = visible_leds(scene, T_end, margin_px=-50.0)
        start = {(a, b): p for a, b, p in zip(c0, l0, u0)}
        end = {(a, b): p for a, b, p in zip(c1, l1, u1)}
        path = np.array([end.get((a, b), np.zeros(2)) - start.get((a, b), np.zeros(2)) if (a, b) in start
                         and (a, b) in end else np.zeros(2) for a, b in zip(cam, led)]).reshape(-1, 2)
    for k, camera in enumerate(scene.rig.cameras):
        sel = cam == k
        images[(frame, camera.name)] = render_frame(
            (camera.height, camera.width), uv[sel], brightness[led[sel]], render, rng,
            None if path is None else path[sel], camera=k, hand=bool(occluded[k]))
