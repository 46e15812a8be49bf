"""Synthetic scenes: a rig of non-overlapping cameras in a room with LEDs on walls and ceiling.

Every number of the default scenario lives in :class:`SceneConfig`; ``docs/simulation.md``
explains how they were chosen (the static repeatability of the default scenario is of
the order of the paper's Table 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config import POSITIVE, ConfigMixin
from ..io.schema import Field
from ..geometry.camera import LENS_MODELS, Camera
from ..geometry.rig import ControlField, Rig
from ..geometry.visibility import visible_points
from ..geometry.transforms import look_at_rotation, make_transform, rotvec_to_matrix


@dataclass
class SceneConfig(ConfigMixin):
    """Geometry of a synthetic site and rig. Lengths in mm, angles in degrees."""

    BOUNDS = {"room_mm": (1.0, 1e6), "led_spacing_mm": POSITIVE, "led_jitter_mm": (0.0, None),
              "led_wall_heights_mm": (0.0, None), "led_max_view_angle_deg": (1.0, 90.0), "led_sigma_mm": (0.0, None),
              "n_cameras": (1, 64), "image_size": (16, 100000), "focal_px": POSITIVE, "camera_tilt_deg": (-90.0, 90.0),
              "rig_radius_mm": (0.0, None), "max_range_mm": POSITIVE, "seed": (0, None),
              "distortion": Field("list_of_float", (-0.08, 0.05, 0.0002, -0.0001, 0.0),
                                  doc="the lens's coefficients in the order of its model (radtan: OpenCV's 4, 5 or "
                                      "8; equidistant: k1..k4)"),
              "lens_model": Field("str", "radtan", choices=tuple(LENS_MODELS),
                                  doc="radtan (OpenCV's pinhole model) or equidistant (OpenCV's fisheye)")}

    room_mm: tuple = (10000.0, 8000.0, 4000.0)      # x, y, z extent; floor at z = 0, centred in x, y
    led_spacing_mm: float = 1300.0                  # grid pitch on walls and ceiling
    led_jitter_mm: float = 150.0                    # random offset of each LED from its grid node
    led_wall_heights_mm: tuple = (600.0, 3600.0)    # band of the walls that carries LEDs
    led_max_view_angle_deg: float = 75.0            # LEDs emit into a cone about the surface normal
    led_sigma_mm: float = 0.02                      # stated survey uncertainty per coordinate
    n_cameras: int = 4
    image_size: tuple = (2448, 2048)                # width, height, px
    focal_px: float = 2000.0                        # 6.9 mm lens on 3.45 um pixels
    distortion: tuple = (-0.08, 0.05, 0.0002, -0.0001, 0.0)
    lens_model: str = "radtan"                      # or "equidistant" (fisheye; distortion k1..k4)
    camera_tilt_deg: float = 25.0                   # elevation of each optical axis above horizontal
    rig_radius_mm: float = 120.0                    # camera centres on a circle about the rig origin
    max_range_mm: float = 9000.0
    seed: int = 7



@dataclass
class Scene:
    """A synthetic rig and site: the true geometry plus the LEDs' emission normals."""

    rig: Rig
    control_field: ControlField
    led_normals: np.ndarray                         # (N, 3), unit, world frame
    config: SceneConfig = field(default_factory=SceneConfig)


def default_rig(cfg: SceneConfig) -> Rig:
    """``n_cameras`` cameras looking outwards at equal azimuths, tilted up, views disjoint.

    Parameters
    ----------
    cfg : SceneConfig

    Returns
    -------
    Rig
    """
    w, h = cfg.image_size
    cams, T = [], []
    for i in range(cfg.n_cameras):
        az = 2.0 * np.pi * i / cfg.n_cameras
        el = np.radians(cfg.camera_tilt_deg)
        forward = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        R_rig_cam = look_at_rotation(forward, np.array([0.0, 0.0, 1.0]))
        centre = cfg.rig_radius_mm * np.array([np.cos(az), np.sin(az), 0.0])
        T.append(make_transform(R_rig_cam, centre))
        cams.append(Camera(f"cam{i}", w, h, cfg.focal_px, cfg.focal_px, (w - 1) / 2.0 + 3.1,
                           (h - 1) / 2.0 - 2.3, np.array(cfg.distortion), serial=f"SIM-CAM-{i}",
                           lens_model=cfg.lens_model))
    return Rig(cams, np.stack(T), serial="SIM-RIG-0001", calibration_id="synthetic",
               metadata={"maker": "rigval simulator", "model": f"synthetic {cfg.n_cameras}-camera rig"})


def led_field(cfg: SceneConfig, rng: np.random.Generator):
    """LEDs on the four walls and the ceiling.

    Parameters
    ----------
    cfg : SceneConfig
    rng : numpy Generator, seeded.

    Returns
    -------
    xyz : (N, 3) array, world frame, mm.
    normals : (N, 3) array, unit, pointing into the room.
    """
    lx, ly, lz = cfg.room_mm
    s = cfg.led_spacing_mm
    pts, normals = [], []

    def grid(a_len, b_lo, b_hi):
        a = np.arange(-a_len / 2 + s / 2, a_len / 2, s)
        b = np.arange(b_lo, b_hi + 1e-9, s)
        A, B = np.meshgrid(a, b, indexing="ij")
        return A.ravel(), B.ravel()

    z_lo, z_hi = cfg.led_wall_heights_mm
    for sign in (-1.0, 1.0):
        a, b = grid(ly, z_lo, z_hi)                            # walls x = +-lx/2
        pts.append(np.stack([np.full_like(a, sign * lx / 2), a, b], 1))
        normals.append(np.tile([-sign, 0.0, 0.0], (a.size, 1)))
        a, b = grid(lx, z_lo, z_hi)                            # walls y = +-ly/2
        pts.append(np.stack([a, np.full_like(a, sign * ly / 2), b], 1))
        normals.append(np.tile([0.0, -sign, 0.0], (a.size, 1)))
    a, b = grid(lx, -ly / 2 + s / 2, ly / 2 - s / 2)           # ceiling
    pts.append(np.stack([a, b, np.full_like(a, lz)], 1))
    normals.append(np.tile([0.0, 0.0, -1.0], (a.size, 1)))
    X = np.concatenate(pts)
    n = np.concatenate(normals)
    jitter = rng.uniform(-cfg.led_jitter_mm, cfg.led_jitter_mm, X.shape) * (1.0 - np.abs(n))
    return X + jitter, n


def make_scene(cfg: SceneConfig | None = None) -> Scene:
    """Build the scene of ``cfg`` (deterministic for its seed).

    Parameters
    ----------
    cfg : SceneConfig, optional (default: its defaults).

    Returns
    -------
    Scene
    """
    cfg = cfg or SceneConfig()
    rng = np.random.default_rng(cfg.seed)
    rig = default_rig(cfg)
    X, n = led_field(cfg, rng)
    ids = np.array([f"L{i:03d}" for i in range(X.shape[0])])
    field_ = ControlField(ids, X, np.full(X.shape, cfg.led_sigma_mm))
    return Scene(rig, field_, n, cfg)


def default_pose(cfg: SceneConfig | None = None) -> np.ndarray:
    """The rig standing near the middle of the room, 1.5 m up, slightly turned.

    Parameters
    ----------
    cfg : SceneConfig, optional (default: its defaults).

    Returns
    -------
    (4, 4) array, ``T_world_rig``, mm.
    """
    R = rotvec_to_matrix(np.radians([1.0, -2.0, 17.0]))
    return make_transform(R, np.array([230.0, -410.0, 1500.0]))


def visible_leds(scene: Scene, T_world_rig: np.ndarray, margin_px: float = 4.0):
    """Which LEDs each camera sees at one pose.

    Parameters
    ----------
    scene : Scene
    T_world_rig : (4, 4) array, the true rig pose, mm.
    margin_px : float, an LED is seen at least this far inside the image, px.

    Returns
    -------
    camera_index : (k,) int, led_index : (k,) int, uv : (k, 2) px (noise-free, true geometry), ordered by
    camera then LED.
    """
    _, cam, led, uv = visible_leds_many(scene, np.asarray(T_world_rig, float)[None], margin_px)
    return cam, led, uv


def visible_leds_many(scene: Scene, T_world_rig: np.ndarray, margin_px: float = 4.0, chunk: int = 256):
    """Which LEDs each camera sees at each of many poses (:func:`rigval.geometry.visibility.visible_points`
    with the scene's emission cones and range).

    Parameters
    ----------
    T_world_rig : (F, 4, 4) true rig poses, mm.
    margin_px : an LED is seen at least this far inside the image.
    chunk : frames per pass (bounds the memory: ``chunk`` x LEDs x 3 floats per camera).

    Returns
    -------
    frame : (k,) int, index into ``T_world_rig``; camera_index : (k,) int; led_index : (k,) int;
    uv : (k, 2) px (noise-free, true geometry). Ordered by frame, then camera, then LED.
    """
    return visible_points(scene.rig, scene.control_field.xyz, T_world_rig, normals=scene.led_normals,
                          max_view_angle_deg=scene.config.led_max_view_angle_deg,
                          max_range_mm=scene.config.max_range_mm, margin_px=margin_px, chunk=chunk)
