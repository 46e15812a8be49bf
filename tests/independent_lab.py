"""A "captured lab" written for the tests, independently of ``rigval.simulate``.

Its own rig (three cameras looking out of a rig at odd angles, each with its own intrinsics and
distortion), its own LED field (a hall with LEDs on columns and walls at irregular heights, each
LED facing into the hall), visibility from the LEDs' emission cone and the camera's range, and
projection by ``cv2.projectPoints`` alone. Nothing here imports ``rigval.simulate``; the suite's
readers see only the files it writes.
"""

from __future__ import annotations

import dataclasses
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


# -- sessions as a lab delivers them: images only, written here from the documented formats ------------------

SENSOR = {"gain_e_per_dn": 12.0, "read_noise_dn": 2.5, "bit_depth": 12, "black_level_dn": 0.0}
BACKGROUND_DN = 40.0


def _pixel_gaussian(lo, n, centre, sigma):
    from scipy.special import erf
    x = np.arange(lo, lo + n)
    s = np.sqrt(2.0) * sigma
    return 0.5 * (erf((x + 0.5 - centre) / s) - erf((x - 0.5 - centre) / s))


@dataclass
class Optics:
    """What a real hall and real lenses add to the images (none of it by default: the clean lab).

    ``gradient_dn``: ambient light rising from 0 to this many DN across each image (a hall with windows or lamps),
    along a direction of its own per camera; ``patch_dn``: a bright patch of sun this high (a broad Gaussian,
    sigma 12 % of the width) in the first camera's images. ``hot_pixels``: per camera, pixels stuck between a
    quarter and full scale, at the same places in every frame. ``ghost_share``: the share of the LEDs whose
    spot has a lens ghost (a reflection ``ghost_offset_px`` away along the image's radius, ``ghost_ratio`` as
    bright), the same LEDs in every camera. ``dead``: indices of LEDs of the field that never light.
    ``near_share``: the share of the LEDs that stand so near or shine so bright that their spots reach full scale
    (``near_gain`` times their brightness). The PSF is ``sigma_px`` at the image centre and widens toward the
    corners to ``corner_sigma_px`` (radial, tangential), turned with the radius, with a halo of ``halo_share``
    of the light (sigma ``halo_sigma_px``) at the corners, growing with the radius squared. ``hand``:
    ``(camera index, first frame, frames)``: a hand passes in front of that camera, hiding a third of its image
    and lit by the hall (``hand_dn`` above the background, soft edges). ``dead_seen``: as many more dead LEDs,
    picked by :func:`write_lab` among those its still pose's cameras see."""
    gradient_dn: float = 0.0
    patch_dn: float = 0.0
    hot_pixels: int = 0
    ghost_share: float = 0.0
    ghost_offset_px: tuple = (3.0, 20.0)
    ghost_ratio: tuple = (0.25, 0.4)
    dead: tuple = ()
    near_share: float = 0.0
    near_gain: tuple = (12.0, 40.0)
    sigma_px: float = 1.2
    corner_sigma_px: tuple = (1.2, 1.2)
    halo_share: float = 0.0
    halo_sigma_px: float = 4.0
    hand: tuple | None = None
    hand_dn: float = 150.0
    dead_seen: int = 0

    @staticmethod
    def hall(**changes) -> "Optics":
        """The conditions of a real hall at once: a gradient of 200 DN, a patch of sun, 40 hot pixels per
        camera, ghosts beside 5 % of the LEDs, 4 % of them near enough to saturate, a PSF of 1.3 px widening to
        2.0 x 1.6 px with a 5 % halo in the corners, two LEDs the still pose sees dead, a hand in front of the
        first camera for five frames of the dynamic session."""
        return Optics(**{**dict(gradient_dn=200.0, patch_dn=300.0, hot_pixels=40, ghost_share=0.05,
                                near_share=0.04, sigma_px=1.3, corner_sigma_px=(2.0, 1.6), halo_share=0.05,
                                dead_seen=2, hand=(0, 15, 5)),
                         **changes})

    def psf(self, uv, size):
        """Per spot: radial sigma (n,), tangential sigma (n,), radial direction (n, 2), halo share (n,)."""
        c = np.array(size, float) / 2.0
        d = np.asarray(uv, float) - c
        rho2 = np.sum((d / c) ** 2, axis=1) / 2.0                       # 0 at the centre, 1 in a corner
        radial = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        s_r = self.sigma_px + (self.corner_sigma_px[0] - self.sigma_px) * rho2
        s_t = self.sigma_px + (self.corner_sigma_px[1] - self.sigma_px) * rho2
        return s_r, s_t, radial, self.halo_share * rho2

    def per_led(self, n_leds: int):
        """The LEDs' fixed conditions, the same in every session of the lab: brightness factor (n,) (0: dead),
        ghost offset px (n,) and ratio (n,) (NaN: no ghost)."""
        rng = np.random.default_rng(97)
        gain = np.where(rng.random(n_leds) < self.near_share, rng.uniform(*self.near_gain, n_leds), 1.0)
        gain[list(self.dead)] = 0.0
        ghosted = rng.random(n_leds) < self.ghost_share
        offset = np.where(ghosted, rng.uniform(*self.ghost_offset_px, n_leds), np.nan)
        return gain, offset, np.where(ghosted, rng.uniform(*self.ghost_ratio, n_leds), np.nan)

    def hot(self, size, camera: int):
        """A camera's hot pixels: flat indices (m,) and their DN (m,), the same in every frame."""
        rng = np.random.default_rng(1000 + camera)
        w, h = size
        return rng.choice(w * h, self.hot_pixels, replace=False), rng.uniform(0.25, 1.0, self.hot_pixels) * (
            2 ** SENSOR["bit_depth"] - 1)


#: the sub-pixel samples per pixel side of an elliptical spot (the midpoint rule: no shift of a symmetric spot)
SUBSAMPLES = 5


def _elliptical_spot(mean, u, v, flux, s_r, s_t, radial):
    """Add a rotated elliptical Gaussian spot of ``flux`` DN at (u, v), integrated over each pixel by sub-sampling."""
    h, w = mean.shape
    r = int(np.ceil(6 * max(s_r, s_t)))
    x0, y0 = max(int(np.floor(u)) - r, 0), max(int(np.floor(v)) - r, 0)
    x1, y1 = min(int(np.floor(u)) + r + 1, w), min(int(np.floor(v)) + r + 1, h)
    sub = (np.arange(SUBSAMPLES) + 0.5) / SUBSAMPLES - 0.5
    xs = (np.arange(x0, x1)[:, None] + sub).ravel() - u
    ys = (np.arange(y0, y1)[:, None] + sub).ravel() - v
    a = xs[None, :] * radial[0] + ys[:, None] * radial[1]                 # along the radius
    b = -xs[None, :] * radial[1] + ys[:, None] * radial[0]                # across it
    g = np.exp(-0.5 * ((a / s_r) ** 2 + (b / s_t) ** 2)) / (2 * np.pi * s_r * s_t * SUBSAMPLES ** 2)
    mean[y0:y1, x0:x1] += flux * g.reshape(y1 - y0, SUBSAMPLES, x1 - x0, SUBSAMPLES).sum(axis=(1, 3))


def _round_spot(mean, u, v, flux, sigma):
    h, w = mean.shape
    r = int(np.ceil(6 * sigma))
    x0, y0 = max(int(np.floor(u)) - r, 0), max(int(np.floor(v)) - r, 0)
    x1, y1 = min(int(np.floor(u)) + r + 1, w), min(int(np.floor(v)) + r + 1, h)
    mean[y0:y1, x0:x1] += flux * np.outer(_pixel_gaussian(y0, y1 - y0, v, sigma), _pixel_gaussian(x0, x1 - x0, u, sigma))


def _hall_light(size, optics, camera, frame):
    """The background (H, W) DN of ``camera`` in ``frame`` under ``optics``, and the mask of the pixels a hand hides."""
    w, h = size
    a = np.radians(35.0 + 70.0 * camera)
    x, y = np.arange(w)[None, :] / w, np.arange(h)[:, None] / h
    ramp = np.cos(a) * x + np.sin(a) * y
    ramp = (ramp - ramp.min()) / (ramp.max() - ramp.min())
    mean = BACKGROUND_DN + optics.gradient_dn * ramp
    if optics.patch_dn and camera == 0:
        mean = mean + optics.patch_dn * np.exp(-0.5 * (((x - 0.7) * w) ** 2 + ((y - 0.35) * h) ** 2) / (0.12 * w) ** 2)
    hidden = np.zeros((h, w), bool)
    if optics.hand is not None and optics.hand[0] == camera and optics.hand[1] <= frame < sum(optics.hand[1:]):
        edge = (x - 0.3 - 0.1 * (frame - optics.hand[1])) * w        # the hand's edge moves across the image
        hidden = np.broadcast_to(edge < 0, (h, w))
        mean = mean + optics.hand_dn / (1.0 + np.exp(edge / 15.0))        # soft edge, 15 px
    return np.asarray(mean, float), hidden


def render(size, uv, flux_dn, rng, sigma_px=1.2, *, optics=None, camera=0, frame=0, ghosts=None, hot=None):
    """A 12-bit image in a uint16 array (H, W): erf-integrated Gaussian spots of ``flux_dn`` at ``uv`` (n, 2)
    on a background with a gradient; shot noise at SENSOR's gain (normal with the Poisson variance: at the
    background's 480 electrons and above the two agree to well below the read noise), Gaussian read noise,
    quantised and clipped at 12 bits. With ``optics`` (:class:`Optics`), what a real hall adds: its light,
    the PSF over the field, ``ghosts`` ({index into ``uv``: (offset px, brightness ratio)}), a hand in ``frame``
    of ``camera``, and the ``hot`` pixels ((m,) flat indices, (m,) DN) set last."""
    w, h = size
    if optics is None:
        mean = (BACKGROUND_DN + 0.004 * (np.arange(w) - w / 2))[None, :] - 0.003 * (np.arange(h) - h / 2)[:, None]
        for (u, v), f in zip(uv, flux_dn):
            _round_spot(mean, u, v, f, sigma_px)
    else:
        mean, hidden = _hall_light(size, optics, camera, frame)
        uv, flux_dn = np.asarray(uv, float).reshape(-1, 2), np.asarray(flux_dn, float)
        seen = ~hidden[np.clip(uv[:, 1].astype(int), 0, h - 1), np.clip(uv[:, 0].astype(int), 0, w - 1)]
        s_r, s_t, radial, halo = optics.psf(uv, size)
        for i in np.flatnonzero(seen):
            _elliptical_spot(mean, uv[i, 0], uv[i, 1], flux_dn[i] * (1 - halo[i]), s_r[i], s_t[i], radial[i])
            if halo[i] > 0:
                _round_spot(mean, uv[i, 0], uv[i, 1], flux_dn[i] * halo[i], optics.halo_sigma_px)
        for i, (offset, ratio) in (ghosts or {}).items():
            if seen[i]:
                g = uv[i] + offset * radial[i]
                if 8 < g[0] < w - 9 and 8 < g[1] < h - 9 and not hidden[int(g[1]), int(g[0])]:
                    _elliptical_spot(mean, g[0], g[1], flux_dn[i] * ratio, s_r[i], s_t[i], radial[i])
    sd = np.maximum(mean, 0)                    # in place, the same operations in the same order: the same image
    sd /= SENSOR["gain_e_per_dn"]
    sd += SENSOR["read_noise_dn"] ** 2
    np.sqrt(sd, out=sd)
    dn = rng.standard_normal(mean.shape)
    dn *= sd
    dn += mean
    np.round(dn, out=dn)
    np.clip(dn, 0, 2 ** SENSOR["bit_depth"] - 1, out=dn)
    if hot is not None:
        dn.ravel()[hot[0]] = hot[1]
    return dn.astype(np.uint16)


def _yaml(path, data):
    import yaml
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def write_rig_file(path, cams, serial="LAB-RIG-0007"):
    _yaml(path, {"format": "rigval-rig", "format_version": 1, "serial": serial, "calibration_id": "LAB7-CAL-2026-11",
                 "maker": "Lab Seven", "model": "3-camera tracker",
                 "cameras": [{"name": c.name, "serial": f"SN{100 + k}", "image_size": list(c.size),
                              "intrinsics": {"fx": float(c.K[0, 0]), "fy": float(c.K[1, 1]),
                                             "cx": float(c.K[0, 2]), "cy": float(c.K[1, 2])},
                              "distortion": [float(x) for x in c.dist], "T_rig_cam": c.T_rig_cam.tolist(),
                              "sensor": dict(SENSOR)} for k, c in enumerate(cams)]})


#: cv2.imwrite's parameters per format: OpenCV's default PNG compression; TIFF uncompressed (compression tag 1)
WRITE_PARAMETERS = {".png": [], ".tif": [cv2.IMWRITE_TIFF_COMPRESSION, 1]}


def write_session(folder, poses, *, cams_nominal, ids, xyz_nominal, normals, cams_true=None, xyz_true=None,
                  rate_hz=10.0, seed=0, extra_yaml=None, references=None, session_id="LAB7", image_format=".png",
                  optics=None, field_normals=False):
    """A session folder of images only: ``poses`` (n, 4, 4) true ``T_world_rig`` per frame, rendered from the
    true cameras and field (``cams_true``, ``xyz_true``; default the nominal ones), while ``rig.yaml`` and
    ``control_field.csv`` hold the nominal ones. ``references``: {name: DataFrame} under reference/.
    ``image_format``: ``".png"`` or ``".tif"`` (uncompressed, as a high-speed camera's software writes it);
    both lossless, so the pixels are the same either way. ``optics``: what a real hall adds (:class:`Optics`);
    then the true image position of every LED lit in each image (and whether a ghost is beside it) is written
    beside the folder, to ``<folder>.truth.csv``, where the suite does not look. ``field_normals``: the survey
    file states each LED's emission direction (``nx, ny, nz``)."""
    from pathlib import Path
    import cv2 as _cv2
    import pandas as pd
    folder = Path(folder)
    (folder / "images").mkdir(parents=True)
    cams_true = cams_true or cams_nominal
    xyz_true = xyz_nominal if xyz_true is None else xyz_true
    rng = np.random.default_rng(seed)
    flux = rng.uniform(2500.0, 5000.0, len(ids))              # each LED's brightness, DN summed over its spot
    times = np.arange(len(poses)) / rate_hz
    truth = []
    if optics is not None:
        gain, ghost_offset, ghost_ratio = optics.per_led(len(ids))
        flux = flux * gain
    for f, T in enumerate(poses):
        for k, leds, uv in observe(cams_true, xyz_true, normals, T):
            cam_dir = folder / "images" / cams_nominal[k].name
            cam_dir.mkdir(exist_ok=True)
            if optics is None:
                image = render(cams_true[k].size, uv, flux[leds], rng)
            else:
                lit = flux[leds] > 0
                leds, uv = leds[lit], uv[lit]
                ghosts = {i: (ghost_offset[j], ghost_ratio[j]) for i, j in enumerate(leds) if ghost_offset[j] > 0}
                image = render(cams_true[k].size, uv, flux[leds], rng, optics=optics, camera=k, frame=f,
                               ghosts=ghosts, hot=optics.hot(cams_true[k].size, k))
                truth.append(pd.DataFrame({"frame": f, "camera": cams_nominal[k].name, "led_id": ids[leds],
                                           "u_px": uv[:, 0], "v_px": uv[:, 1], "peak_dn": image[
                                               np.clip(np.rint(uv[:, 1]).astype(int), 0, image.shape[0] - 1),
                                               np.clip(np.rint(uv[:, 0]).astype(int), 0, image.shape[1] - 1)],
                                           "ghosted": [i in ghosts for i in range(len(leds))]}))
            _cv2.imwrite(str(cam_dir / f"{f:06d}{image_format}"), image, WRITE_PARAMETERS[image_format])
    pd.DataFrame({"frame": np.arange(len(poses)), "time_s": times}).to_csv(folder / "frames.csv", index=False)
    if truth:
        pd.concat(truth).to_csv(folder.with_name(folder.name + ".truth.csv"), index=False)
    write_rig_file(folder / "rig.yaml", cams_nominal)
    survey = pd.DataFrame({"led_id": ids, "x_mm": xyz_nominal[:, 0], "y_mm": xyz_nominal[:, 1],
                           "z_mm": xyz_nominal[:, 2], "sigma_mm": 0.02})
    if field_normals:
        survey[["nx", "ny", "nz"]] = normals
    survey.to_csv(folder / "control_field.csv", index=False, float_format="%.4f")
    meta = {"format": "rigval-session", "format_version": 1, "session_id": session_id,
            "rig_serial": "LAB-RIG-0007", "site": "Lab Seven, hall B", "operator": "A. Tester", "date": "2026-12-10",
            "description": "captured by the lab", "instruments": [],
            "environment": {"temperature_C": 20.3, "humidity_percent": 44}}
    meta.update(extra_yaml or {})
    _yaml(folder / "session.yaml", meta)
    for name, df in (references or {}).items():
        (folder / "reference").mkdir(exist_ok=True)
        df.to_csv(folder / "reference" / f"{name}.csv", index=False, float_format="%.5f")
    return folder


def station_pairs(rng, n_pairs=5, length_mm=900.0):
    """Still stations in pairs (A_i, B_i) about ``length_mm`` apart, spread over the hall."""
    out = []
    for _ in range(n_pairs):
        A = random_rig_pose(rng)
        d = rng.normal(0, 1, 3) * [1, 1, 0.3]
        B = A.copy()
        B[:3, 3] = A[:3, 3] + length_mm * d / np.linalg.norm(d)
        B[:3, :3] = Rotation.from_euler("z", rng.uniform(-10, 10), degrees=True).as_matrix() @ A[:3, :3]
        out += [A, B]
    return out


def laser_tracker_rows(names, smr_world, rng, ranging_um=(10.0, 0.3), transverse_um=(15.0, 6.0)):
    """The tracker's export: each SMR position in the tracker's own frame, off by errors inside its MPE."""
    import pandas as pd
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", 33.0, degrees=True).as_matrix()
    T[:3, 3] = [4200.0, -3100.0, 150.0]                        # tracker <- world
    p = smr_world @ T[:3, :3].T + T[:3, 3]
    r = np.linalg.norm(p, axis=1, keepdims=True)
    radial = p / r
    a, b = np.array(ranging_um) / 1000.0, np.array(transverse_um) / 1000.0
    mpe_r = a[0] + a[1] * r / 1000.0
    mpe_t = b[0] + b[1] * r / 1000.0
    noise = rng.uniform(-1, 1, p.shape) * mpe_t
    noise -= np.sum(noise * radial, axis=1, keepdims=True) * radial
    noise += radial * rng.uniform(-1, 1, (len(p), 1)) * mpe_r
    q = p + noise
    return pd.DataFrame({"station": names, "x_mm": q[:, 0], "y_mm": q[:, 1], "z_mm": q[:, 2]})


TRACKER = {"role": "laser tracker", "maker": "Lab Seven Metrology", "model": "LT-9", "serial": "LT-77",
           "certificate": "CAL-LT-77-2026", "due_date": "2027-09-30", "calibration_date": "2026-09-30",
           "ranging_mpe_um": [10.0, 0.3], "transverse_mpe_um": [15.0, 6.0],
           "uncertainty": "MPE per the maker's data sheet"}
LEVER_ARM_RIG_MM = np.array([55.0, -40.0, 130.0])


def _quaternion_rows(T):
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
    return {"x_mm": T[:, 0, 3], "y_mm": T[:, 1, 3], "z_mm": T[:, 2, 3],
            "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3]}


def rotary_table_poses(T0, times_s, omega_deg_s, acceleration_deg_s2=100.0, axis_offset_mm=300.0):
    """The rig on a table turning about a vertical axis ``axis_offset_mm`` from the rig's origin, from rest:
    ``T_world_rig`` (n, 4, 4) and the table angle (n,) deg."""
    t_up = omega_deg_s / acceleration_deg_s2
    t = np.asarray(times_s, float)
    theta = np.where(t < t_up, 0.5 * acceleration_deg_s2 * t ** 2, omega_deg_s * (t - 0.5 * t_up))
    axis = T0[:3, 3] + [axis_offset_mm, 0.0, 0.0]
    Rz = Rotation.from_euler("z", theta[:, None], degrees=True).as_matrix()
    T = np.repeat(T0[None], len(t), 0)
    T[:, :3, :3] = Rz @ T0[:3, :3]
    T[:, :3, 3] = axis + np.einsum("nij,j->ni", Rz, T0[:3, 3] - axis)
    return T, theta


def free_hand_poses(T0, times_s, amplitude_deg=8.0, amplitude_mm=250.0, seed=0):
    """A rig carried by hand: sums of slow sinusoids (periods 3-9 s) about ``T0`` in every DOF."""
    rng = np.random.default_rng(seed)
    t = np.asarray(times_s, float)[:, None]
    period, phase = rng.uniform(3.0, 9.0, (2, 6)), rng.uniform(0, 2 * np.pi, (2, 6))
    wave = 0.5 * np.sum(np.sin(2 * np.pi * t[None] / period[:, None] + phase[:, None]), axis=0)    # (n, 6)
    T = np.repeat(T0[None], len(t), 0)
    T[:, :3, :3] = T0[:3, :3] @ Rotation.from_rotvec(np.radians(amplitude_deg) * wave[:, :3]).as_matrix()
    T[:, :3, 3] = T0[:3, 3] + amplitude_mm * wave[:, 3:]
    return T


def probe_stream(T, times_s, rng, *, rate_hz=100.0, clock_offset_s=0.02, sigma_mm=0.01, sigma_deg=0.001):
    """The 6-DOF probe's export: the rig's pose at ``rate_hz`` on the probe's clock (ahead of the rig's by
    ``clock_offset_s``), interpolated from the motion ``T`` at ``times_s`` with the probe's noise."""
    import pandas as pd
    from scipy.spatial.transform import Slerp
    t = np.arange(times_s[0], times_s[-1], 1.0 / rate_hz)
    R = Slerp(times_s, Rotation.from_matrix(T[:, :3, :3]))(t) * \
        Rotation.from_rotvec(rng.normal(0, np.radians(sigma_deg), (len(t), 3)))
    out = np.repeat(np.eye(4)[None], len(t), 0)
    out[:, :3, :3] = R.as_matrix()
    out[:, :3, 3] = np.stack([np.interp(t, times_s, T[:, k, 3]) for k in range(3)], 1) + \
        rng.normal(0, sigma_mm, (len(t), 3))
    return pd.DataFrame({"frame": np.arange(len(t)), "time_s": t + clock_offset_s, **_quaternion_rows(out)})


PROBE = {"role": "6-DOF probe", "maker": "Lab Seven Metrology", "model": "6P-2", "serial": "6P-21",
         "certificate": "CAL-6P-21-2026", "due_date": "2027-08-31", "calibration_date": "2026-08-31",
         "uncertainty": "0.01 mm, 0.001 deg (k = 1), the maker's data sheet"}
ALL_PROTOCOLS = ("static_repeatability", "distance", "operating_speed", "dynamic")
# the 6-DOF probe as the static relative pose protocol states it, and its calibrated mounting on the rig
PROBE_STATIC = {**PROBE, "u_position_mm": 0.01, "u_rotation_deg": 0.001}
T_RIG_PROBE = np.array([[0.8660254, -0.5, 0.0, 20.0], [0.5, 0.8660254, 0.0, -15.0], [0.0, 0.0, 1.0, 175.0],
                        [0.0, 0.0, 0.0, 1.0]])
T_TRACKER_WORLD = np.array([[0.7660444, 0.6427876, 0.0, 2500.0], [-0.6427876, 0.7660444, 0.0, -1800.0],
                            [0.0, 0.0, 1.0, -900.0], [0.0, 0.0, 0.0, 1.0]])


ENCODER = {"role": "rotary table encoder", "maker": "Lab Seven Metrology", "model": "RT-300", "serial": "RT-3",
           "certificate": "CAL-RT-3-2026", "due_date": "2027-06-30", "calibration_date": "2026-06-30",
           "uncertainty": "0.001 deg (k = 1)"}


def write_lab(root, *, field_scale_ppm=0.0, turned_camera=None, turn_deg=0.0, seed=11,
              static_frames=12, frames_per_station=3, n_pairs=5, protocols=ALL_PROTOCOLS,
              speeds_deg_s=(10.0, 20.0), sweep_s=2.4, dynamic_s=4.0, rate_hz=10.0, relative_pose_stations=5,
              image_format=".png", optics=None, field_normals=False):
    """A lab's sessions, images only, one per protocol of ``protocols``: ``{protocol: folder}``. Static
    repeatability (``static_frames`` of one still pose), distance (``n_pairs`` station pairs with the laser
    tracker's export), operating speed (a folder of one session per table speed in ``speeds_deg_s``, each
    ``sweep_s`` long from rest, with the table's encoder export), dynamic (``dynamic_s`` carried by hand,
    with the 6-DOF probe's stream), all at ``rate_hz``; on request, static relative pose
    (``relative_pose_stations`` still stations with the probe's pose at each, its mounting in session.yaml).
    ``field_scale_ppm``: the LEDs really stand scaled about their centroid (the survey file is nominal);
    ``turned_camera``: that camera really turned by ``turn_deg`` about its optical axis' normal (the rig file
    is nominal). The still sessions' images are ``image_format`` files (``".png"`` or ``".tif"``); the moving
    sessions' (operating speed, dynamic) are uncompressed TIFF, as a high-speed camera writes them.
    ``optics``: what a real hall adds to every image (:class:`Optics`); its ``dead_seen`` LEDs, picked among those
    the still pose's cameras see, never light, and its hand passes in the dynamic session only.
    ``field_normals``: the survey file states each LED's emission direction."""
    from pathlib import Path
    import pandas as pd
    root = Path(root)
    rng = np.random.default_rng(seed)
    cams = lab_rig()
    ids, xyz, normals = lab_field()
    c = xyz.mean(axis=0)
    xyz_true = c + (xyz - c) * (1.0 + field_scale_ppm * 1e-6)
    cams_true = [LabCamera(cam.name, cam.K, cam.dist, cam.size, cam.T_rig_cam.copy()) for cam in cams]
    if turned_camera is not None:
        k = [cam.name for cam in cams].index(turned_camera)
        dR = Rotation.from_rotvec(np.radians(turn_deg) * np.array([1.0, 0.0, 0.0])).as_matrix()
        cams_true[k].T_rig_cam[:3, :3] = cams_true[k].T_rig_cam[:3, :3] @ dR
    T_static = random_rig_pose(rng)
    still_optics = moving_optics = optics
    if optics is not None:
        seen = np.unique(np.concatenate([leds for _, leds, _ in observe(cams_true, xyz_true, normals, T_static)]))
        dead = tuple(optics.dead) + tuple(int(i) for i in np.random.default_rng(5).choice(seen, optics.dead_seen, False))
        moving_optics = dataclasses.replace(optics, dead=dead)
        still_optics = dataclasses.replace(moving_optics, hand=None)
    common = dict(cams_nominal=cams, ids=ids, xyz_nominal=xyz, normals=normals, cams_true=cams_true, xyz_true=xyz_true,
                  image_format=image_format, optics=still_optics, field_normals=field_normals)
    moving = {**common, "image_format": ".tif"}
    out = {}
    if "static_repeatability" in protocols:
        out["static_repeatability"] = write_session(root / "static", np.repeat(T_static[None], static_frames, 0),
                                                    seed=seed + 1, session_id="LAB7-STATIC", **common)
    stations = station_pairs(rng, n_pairs)
    names = [f"{'AB'[i % 2]}{i // 2 + 1}" for i in range(len(stations))]
    poses = np.repeat(np.stack(stations), frames_per_station, 0)
    smr = np.stack([T[:3, :3] @ LEVER_ARM_RIG_MM + T[:3, 3] for T in stations])
    meta = {"instruments": [TRACKER],
            "stations": [{"station": n, "first_frame": i * frames_per_station,
                          "last_frame": (i + 1) * frames_per_station - 1} for i, n in enumerate(names)],
            "smr_nest": {"lever_arm_rig_mm": LEVER_ARM_RIG_MM.tolist(), "u_mm": 0.01,
                         "method": "rotation of the rig about the SMR, 2026-12-01"}}
    if "distance" in protocols:
        out["distance"] = write_session(root / "distance", poses, seed=seed + 2, extra_yaml=meta,
                                        session_id="LAB7-DIST",
                                        references={"laser_tracker": laser_tracker_rows(names, smr, rng)}, **common)
    if "operating_speed" in protocols:
        T0 = random_rig_pose(rng)
        times = np.arange(int(round(sweep_s * rate_hz))) / rate_hz
        encoder_t = np.arange(0.0, times[-1] + 1e-9, 0.01)
        for k, omega in enumerate(speeds_deg_s):
            T, _ = rotary_table_poses(T0, times, omega)
            _, angle = rotary_table_poses(T0, encoder_t, omega)
            encoder = pd.DataFrame({"time_s": encoder_t, "angle_deg": angle + rng.normal(0, 0.001, angle.size)})
            write_session(root / "speed" / f"w{omega:g}", T, seed=seed + 10 + k, rate_hz=rate_hz,
                          extra_yaml={"angular_velocity_deg_s": float(omega), "instruments": [ENCODER]},
                          session_id=f"LAB7-SPEED-{omega:g}", references={"rotary_encoder": encoder}, **moving)
        out["operating_speed"] = root / "speed"
    if "static_relative_pose" in protocols:
        import pandas as pd
        centre = random_rig_pose(rng)      # stations within 1.5 m and 25 deg of each other, as a fixture holds them
        poses_srp = []
        for _ in range(relative_pose_stations):
            T = centre.copy()
            T[:3, :3] = Rotation.from_euler("z", rng.uniform(-12.5, 12.5), degrees=True).as_matrix() @ T[:3, :3]
            T[:3, 3] += rng.uniform(-750, 750, 3) * [1.0, 1.0, 0.3]
            poses_srp.append(T)
        probe = np.stack([T_TRACKER_WORLD @ T @ T_RIG_PROBE for T in poses_srp])
        noise = Rotation.from_rotvec(rng.normal(0, np.radians(PROBE_STATIC["u_rotation_deg"]), (len(probe), 3)))
        probe[:, :3, :3] = noise.as_matrix() @ probe[:, :3, :3]
        probe[:, :3, 3] += rng.normal(0, PROBE_STATIC["u_position_mm"], (len(probe), 3))
        k = frames_per_station
        meta_srp = {"instruments": [PROBE_STATIC],
                    "stations": [{"station": f"S{i + 1}", "first_frame": i * k, "last_frame": (i + 1) * k - 1}
                                 for i in range(len(poses_srp))],
                    "probe_mount": {"T_rig_probe": T_RIG_PROBE.tolist(), "u_rotation_deg": 0.0002,
                                    "u_position_mm": 0.005, "method": "calibrated on the rig's fixture, 2026-12-01"}}
        out["static_relative_pose"] = write_session(
            root / "relative", np.repeat(np.stack(poses_srp), k, 0), seed=seed + 30, extra_yaml=meta_srp,
            session_id="LAB7-REL", references={"probe_station_poses": pd.DataFrame(
                {"frame": np.arange(len(probe)), "time_s": np.arange(len(probe)) * k / rate_hz,
                 **_quaternion_rows(probe)})}, **common)
    if "dynamic" in protocols:
        times = np.arange(int(round(dynamic_s * rate_hz))) / rate_hz
        T = free_hand_poses(random_rig_pose(rng), times, seed=seed + 20)
        out["dynamic"] = write_session(root / "dynamic", T, seed=seed + 21, rate_hz=rate_hz,
                                       extra_yaml={"instruments": [PROBE]}, session_id="LAB7-DYN",
                                       references={"probe_poses": probe_stream(T, times, rng)},
                                       **{**moving, "optics": moving_optics})
    return {name: out[name] for name in protocols}
