"""Pinhole camera with OpenCV's lens models: radial-tangential and equidistant (fisheye).

Two lens models, each exactly as OpenCV computes it:

- ``radtan`` (the default; ``cv2.projectPoints``): coefficients in OpenCV's order
  ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``, the 4-, 5- and 8-coefficient forms; Kalibr's
  ``pinhole-radtan`` and ROS's ``plumb_bob`` are its first four or five.
- ``equidistant`` (``cv2.fisheye.projectPoints``; Kalibr's ``pinhole-equi``, Kannala-Brandt):
  ``(k1, k2, k3, k4)`` with ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``,
  ``theta = atan(r)``, the distorted normalized point ``(theta_d / r) (x, y)``; skew 0.

Pixel coordinates follow OpenCV: the centre of the top-left pixel is (0, 0), u to the
right, v down.

The projection is written once, in :func:`distort_point`, over a per-camera *lens vector*
of :data:`LENS_SIZE` numbers (the coefficients padded with zeros, then the model's code),
so that one call projects points of several cameras of different lenses at once (the
space resection needs that); :class:`Camera` is the thin per-camera face.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from ..compiled import kernel, kernel_array

#: The lens models, by name, and the code each has in slot :data:`MODEL_SLOT` of a lens vector.
LENS_MODELS = {"radtan": 0, "equidistant": 1}
#: Coefficient counts each model accepts, and what they are called (in the order of the file).
SUPPORTED_DISTORTION_LENGTHS = {"radtan": (0, 4, 5, 8), "equidistant": (0, 4)}
DISTORTION_NAMES = {"radtan": ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
                    "equidistant": ("k1", "k2", "k3", "k4")}
LENS_SIZE = 9            # the 8 coefficients of OpenCV's rational model, then the model's code
MODEL_SLOT = 8
_EXPECTED = {"radtan": "4, 5 or 8 in OpenCV order (k1, k2, p1, p2[, k3[, k4, k5, k6]])",
             "equidistant": "4 (k1, k2, k3, k4, as cv2.fisheye and Kalibr's pinhole-equi)"}


def pad_distortion(coeffs, model: str = "radtan") -> np.ndarray:
    """The (9,) lens vector of a camera: its coefficients padded with zeros to 8, then the model's code.

    Parameters
    ----------
    coeffs : (n,) array, the coefficients in the order of :data:`DISTORTION_NAMES` for ``model``.
    model : str, a name of :data:`LENS_MODELS`.

    Returns
    -------
    (9,) array, the lens vector.

    Raises
    ------
    ValueError
        For an unknown model, a number of coefficients the model does not have (OpenCV's 12- and
        14-coefficient thin-prism and tilted models are not supported) or non-finite values.
    """
    if model not in LENS_MODELS:
        raise ValueError(f"lens model {model!r} is not known; expected one of {sorted(LENS_MODELS)}")
    c = np.asarray(coeffs, dtype=float).ravel()
    if c.size not in SUPPORTED_DISTORTION_LENGTHS[model]:
        raise ValueError(f"distortion has {c.size} coefficients; expected {_EXPECTED[model]}")
    if not np.all(np.isfinite(c)):
        raise ValueError("distortion coefficients must be finite numbers")
    out = np.zeros(LENS_SIZE)
    out[: c.size] = c
    out[MODEL_SLOT] = LENS_MODELS[model]
    return out


@kernel(inline="always")
def _equidistant_point(x, y, d):
    """OpenCV's fisheye (equidistant) distortion of one normalized point and its 2x2 Jacobian."""
    k1, k2, k3, k4 = d[0], d[1], d[2], d[3]
    r2 = x * x + y * y
    if r2 < 1e-16:              # the series about the axis: theta_d / r = 1 + (k1 - 1/3) r^2 + O(r^4)
        c = k1 - 1.0 / 3.0
        s = 1.0 + c * r2
        g = 2.0 * c             # (d s / d r) / r
    else:
        r = np.sqrt(r2)
        th = np.arctan(r)
        t2 = th * th
        poly = 1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))
        thd = th * poly
        dthd = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))
        s = thd / r
        g = (dthd / (1.0 + r2) * r - thd) / (r2 * r)
    cross = x * y * g
    return x * s, y * s, s + x * x * g, cross, cross, s + y * y * g


def any_equidistant(lenses):
    """Whether any of ``lenses`` is of the equidistant model, as the compiled loops over points take it.

    Those loops run one pass over the points per lens model (:func:`distort_point`). The equidistant pass
    is compiled and run only when their ``any_equidistant`` argument is True: given None, numba leaves it
    out of the code it compiles, so a rig of radial-tangential lenses (the usual one) does not wait for
    the fisheye code on a fresh installation.

    Parameters
    ----------
    lenses : (..., 9) array, lens vectors (:func:`pad_distortion`).

    Returns
    -------
    True, or None (not False: a None-typed argument is what numba prunes at compile time).
    """
    return True if np.any(np.asarray(lenses)[..., MODEL_SLOT] == LENS_MODELS["equidistant"]) else None


@kernel(inline="always")
def is_equidistant(d) -> bool:
    """Whether a lens vector is of the equidistant model (compiled).

    Parameters
    ----------
    d : (9,) array, a lens vector (:func:`pad_distortion`).

    Returns
    -------
    bool
    """
    return d[8] == 1.0


@kernel(inline="always")
def distort_point(x, y, d, equidistant):
    """OpenCV's distortion of one normalized point and its 2x2 Jacobian (compiled, scalars in and out).

    The one definition of the lens models: every projection in the suite goes through it. The model is an
    argument so that a loop over points of several lenses runs once per model, with it constant (a pass
    that skips the points of the other model): inlined into the collinearity loop, the code of both
    models made that loop 4 x slower (136 ns per point against 36 ns), even where no lens was equidistant.

    Parameters
    ----------
    x, y : float, the point on the normalized image plane (X / Z, Y / Z, camera frame).
    d : (9,) array, a lens vector (:func:`pad_distortion`): ``(k1, k2, p1, p2, k3, k4, k5, k6, 0)`` for the
        radial-tangential model, ``(k1, k2, k3, k4, 0, 0, 0, 0, 1)`` for the equidistant one.
    equidistant : bool, :func:`is_equidistant` of ``d``.

    Returns
    -------
    xd, yd, dxd/dx, dxd/dy, dyd/dx, dyd/dy : floats, the distorted normalized point and its Jacobian.
    """
    if equidistant:
        return _equidistant_point(x, y, d)
    k1, k2, p1, p2, k3, k4, k5, k6 = d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]
    r2 = x * x + y * y
    a = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    b = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    rad = a / b
    xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    da = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    db = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
    drad = (da * b - a * db) / (b * b)            # d rad / d r2
    cross = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y
    return (xd, yd, rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x, cross, cross,
            rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x)


@kernel(inline="always")
def project_point(X, Y, Z, fx, fy, cx, cy, d, equidistant):
    """The pixel of one camera-frame point and its derivatives (compiled, scalars in and out).

    Parameters
    ----------
    X, Y, Z : float, mm, the point in the camera frame (OpenCV axes: z forward).
    fx, fy, cx, cy : float, px, the camera's focal lengths and principal point.
    d : (9,) array, the lens vector (:attr:`Camera.lens`: its model and coefficients).
    equidistant : bool, :func:`is_equidistant` of ``d`` (see :func:`distort_point`).

    Returns
    -------
    u, v, du/dX, du/dY, du/dZ, dv/dX, dv/dY, dv/dZ : floats, px and px/mm; all NaN when Z <= 0.
    """
    if not Z > 0.0:
        nan = np.nan
        return nan, nan, nan, nan, nan, nan, nan, nan
    iz = 1.0 / Z
    x = X * iz
    y = Y * iz
    xd, yd, a, b, c, e = distort_point(x, y, d, equidistant)
    # d(x, y)/d(X, Y, Z) = [[iz, 0, -x iz], [0, iz, -y iz]]
    return (fx * xd + cx, fy * yd + cy,
            fx * a * iz, fx * b * iz, -fx * (a * x + b * y) * iz,
            fy * c * iz, fy * e * iz, -fy * (c * x + e * y) * iz)


@kernel(inline="always")
def _distort_pass(equidistant, xy, d, out, J):
    for i in range(xy.shape[0]):
        if is_equidistant(d[i]) != equidistant:
            continue
        xd, yd, a, b, c, e = distort_point(xy[i, 0], xy[i, 1], d[i], equidistant)
        out[i, 0] = xd
        out[i, 1] = yd
        J[i, 0, 0] = a
        J[i, 0, 1] = b
        J[i, 1, 0] = c
        J[i, 1, 1] = e


@kernel
def _distort_many(xy, d, out, J, any_equidistant):
    _distort_pass(False, xy, d, out, J)
    if any_equidistant is not None:
        _distort_pass(True, xy, d, out, J)


@kernel(inline="always")
def _project_pass(equidistant, X, f, c, d, uv, J):
    for i in range(X.shape[0]):
        if is_equidistant(d[i]) != equidistant:
            continue
        r = project_point(X[i, 0], X[i, 1], X[i, 2], f[i, 0], f[i, 1], c[i, 0], c[i, 1], d[i], equidistant)
        uv[i, 0] = r[0]
        uv[i, 1] = r[1]
        J[i, 0, 0] = r[2]
        J[i, 0, 1] = r[3]
        J[i, 0, 2] = r[4]
        J[i, 1, 0] = r[5]
        J[i, 1, 1] = r[6]
        J[i, 1, 2] = r[7]


@kernel
def _project_many(X, f, c, d, uv, J, any_equidistant):
    _project_pass(False, X, f, c, d, uv, J)
    if any_equidistant is not None:
        _project_pass(True, X, f, c, d, uv, J)


def _rows(a, n, width):
    return kernel_array(np.broadcast_to(np.asarray(a, dtype=float), (n, width)))


def distort_normalized(xy: np.ndarray, lens: np.ndarray, jacobian: bool = False):
    """Apply a lens's distortion (either model) to normalized image coordinates.

    Parameters
    ----------
    xy : (N, 2) array
        Ideal normalized coordinates ``(X/Z, Y/Z)``.
    lens : (9,) or (N, 9) array
        Lens vectors (:func:`pad_distortion`), one row per point or shared.
    jacobian : bool
        Also return d(xd, yd)/d(x, y) as (N, 2, 2).

    Returns
    -------
    xd : (N, 2) array
    J : (N, 2, 2) array, only when ``jacobian``.
    """
    xy = np.ascontiguousarray(xy, dtype=float).reshape(-1, 2)
    n = xy.shape[0]
    out = np.empty((n, 2))
    J = np.empty((n, 2, 2))
    lens = _rows(lens, n, LENS_SIZE)
    _distort_many(xy, lens, out, J, any_equidistant(lens))
    return (out, J) if jacobian else out


def project_camera_points(X_cam: np.ndarray, f: np.ndarray, c: np.ndarray, lens: np.ndarray,
                          jacobian: bool = False):
    """Project points given in camera frames to pixels, with per-point parameters.

    Parameters
    ----------
    X_cam : (N, 3) array, mm, camera frame (z forward).
    f, c : (2,) or (N, 2) arrays, focal lengths and principal point, px.
    lens : (9,) or (N, 9) array, lens vectors, see :func:`distort_normalized`.
    jacobian : bool
        Also return d(u, v)/d(X_cam) as (N, 2, 3).

    Returns
    -------
    uv : (N, 2) array, px. Points with z <= 0 give NaN.
    J : (N, 2, 3) array, only when ``jacobian``.
    """
    X_cam = np.ascontiguousarray(X_cam, dtype=float).reshape(-1, 3)
    n = X_cam.shape[0]
    uv = np.empty((n, 2))
    J = np.empty((n, 2, 3))
    lens = _rows(lens, n, LENS_SIZE)
    _project_many(X_cam, _rows(f, n, 2), _rows(c, n, 2), lens, uv, J, any_equidistant(lens))
    return (uv, J) if jacobian else uv


@dataclass(frozen=True)
class Camera:
    """Intrinsics of one camera.

    Attributes
    ----------
    name : str
    width, height : int, image size in px.
    fx, fy, cx, cy : float, px.
    distortion : (n,) array, the coefficients of ``lens_model`` in its order (radtan: OpenCV's,
        n in (0, 4, 5, 8); equidistant: k1..k4); kept as given so that files round-trip with
        the same number of coefficients.
    sensor : dict, the camera's sensor model for spot extraction, any of ``gain_e_per_dn``,
        ``read_noise_dn``, ``bit_depth``, ``black_level_dn``, ``saturation_dn`` (names of
        :class:`rigval.estimator.image.spots.SpotConfig`); empty: estimated from the images.
    serial : str, the camera's serial number ('' when not stated), for the report's item description.
    model_sigma_px : float or None, px, the image standard deviation the camera model leaves unexplained
        (its calibration's residual beyond spot noise). Stated for every camera of a rig, it makes each
        spot's fitted uncertainty an absolute observation sigma (``sqrt(spot**2 + model**2)``), so the
        resection tests its variance factor; None: the spots' sigmas are relative weights.
    lens_model : str, ``"radtan"`` (OpenCV's pinhole model) or ``"equidistant"`` (OpenCV's fisheye).
    """

    name: str
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(5))
    sensor: dict = field(default_factory=dict, compare=False)
    serial: str = field(default="", compare=False)
    model_sigma_px: float | None = field(default=None, compare=False)
    lens_model: str = "radtan"

    def __post_init__(self):
        object.__setattr__(self, "distortion", np.asarray(self.distortion, dtype=float).ravel())
        pad_distortion(self.distortion, self.lens_model)
        for attr in ("fx", "fy"):
            if not (np.isfinite(getattr(self, attr)) and getattr(self, attr) > 0):
                raise ValueError(f"camera {self.name!r}: {attr} must be a positive number of px")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera {self.name!r}: image size must be positive")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) camera matrix as OpenCV uses it."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def lens(self) -> np.ndarray:
        """(9,) the lens vector the projection kernels take (:func:`pad_distortion`)."""
        return pad_distortion(self.distortion, self.lens_model)

    @property
    def dist8(self) -> np.ndarray:
        """(8,) OpenCV's coefficients for ``cv2.projectPoints`` and ``cv2.solvePnP`` (radtan lenses only)."""
        if self.lens_model != "radtan":
            raise ValueError(f"camera {self.name!r} has a {self.lens_model} lens: OpenCV's pinhole functions "
                             "do not model it (use cv2.fisheye with its 4 coefficients)")
        return pad_distortion(self.distortion)[:8]

    @property
    def distortion_names(self) -> tuple:
        """The names of the coefficients of :attr:`distortion`, in its order."""
        return DISTORTION_NAMES[self.lens_model][: self.distortion.size]

    @property
    def focal(self) -> np.ndarray:
        return np.array([self.fx, self.fy])

    @property
    def principal_point(self) -> np.ndarray:
        return np.array([self.cx, self.cy])

    def project(self, X_cam: np.ndarray, jacobian: bool = False):
        """Project (N, 3) points in this camera's frame (mm) to (N, 2) px.

        With ``jacobian`` also returns d(u, v)/d(X_cam), (N, 2, 3) in px/mm.
        Points behind the camera give NaN.
        """
        X_cam = np.atleast_2d(np.asarray(X_cam, dtype=float))
        return project_camera_points(X_cam, self.focal, self.principal_point, self.lens, jacobian)

    def pixels_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixel coordinates (N, 2) to distorted normalized coordinates."""
        return (np.atleast_2d(uv) - self.principal_point) / self.focal

    def undistort_points(self, uv: np.ndarray, iterations: int = 20) -> np.ndarray:
        """Remove lens distortion: pixels (N, 2) to ideal normalized coordinates (N, 2).

        Newton's method on :func:`distort_normalized` with its analytic
        Jacobian, vectorized; converges to machine precision inside the
        image for any calibration a lens can have. A fisheye's radius is
        solved for the ray's angle (one dimension, as OpenCV does); a point
        beyond :attr:`monotonic_angle` has no ray and gives NaN.
        """
        target = self.pixels_to_normalized(np.asarray(uv, dtype=float))
        if self.lens_model == "equidistant":
            return self._undistort_equidistant(target, iterations)
        xy = target.copy()
        d = self.lens
        for _ in range(iterations):
            xd, J = distort_normalized(xy, d, jacobian=True)
            r = xd - target
            step = np.linalg.solve(J, r[..., None])[..., 0]
            xy = xy - step
            if np.max(np.abs(step), initial=0.0) < 1e-15:
                break
        return xy

    def _undistort_equidistant(self, target: np.ndarray, iterations: int) -> np.ndarray:
        k1, k2, k3, k4 = self.lens[:4]
        rd = np.hypot(target[:, 0], target[:, 1])
        limit = self.monotonic_angle
        th = np.minimum(rd, limit)
        for _ in range(iterations + 10):
            t2 = th * th
            f = th * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - rd
            df = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))
            step = f / df
            th = np.clip(th - step, 0.0, limit)
            if np.max(np.abs(step), initial=0.0) < 1e-16:
                break
        t2 = th * th
        rd_th = th * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        scale = np.divide(np.tan(th), rd, out=np.ones_like(rd), where=rd > 1e-12)
        xy = target * scale[:, None]
        xy[~(np.abs(rd_th - rd) <= 1e-9 * np.maximum(rd, 1.0))] = np.nan     # beyond the lens's one-to-one range
        return xy

    def folded_fraction(self, samples: int = 400) -> float:
        """Where the lens model stops mapping rays one to one within the image: the fraction (0..1) of the way
        from the principal point to the farthest image corner at which the distorted radius first stops
        growing along any corner's direction, or 1.0 when it grows over the whole image (as a real lens's
        calibration does). A coefficient typed 100 times too large folds the image well inside it."""
        corners = np.array([[-0.5, -0.5], [self.width - 0.5, -0.5], [-0.5, self.height - 0.5],
                            [self.width - 0.5, self.height - 0.5]])
        target = self.pixels_to_normalized(corners)                 # distorted normalized corners
        reach = np.hypot(*target.T)
        worst = 1.0
        for direction, r_corner in zip(target / reach[:, None], reach):
            # ideal radii out to well beyond the corner's distorted radius (a fisheye compresses, a pincushion
            # stretches): along the ray, the distorted radius must grow until it passes the corner's
            if self.lens_model == "equidistant":       # rays up to 89 deg off the axis (a fisheye's corners
                r = np.tan(np.radians(np.linspace(0.0, 89.0, samples)[1:]))   # may lie beyond its image circle)
            else:
                r = np.linspace(0.0, 3.0 * r_corner, samples)[1:]
            rd = np.hypot(*distort_normalized(r[:, None] * direction[None], self.lens).T)
            falling = np.flatnonzero(np.diff(rd) < 0)
            if falling.size and rd[falling[0]] < r_corner:
                worst = min(worst, float(rd[falling[0]] / r_corner))
        return worst

    @cached_property
    def monotonic_angle(self) -> float:
        """The angle off the axis (rad) up to which this lens maps rays one to one onto image radii
        (the distorted radius grows with the ray's angle), at most 89 deg; beyond it a projection can
        fold back into the image. Computed once per camera (the simulator and undistortion ask per call)."""
        theta = np.radians(np.linspace(0.0, 89.0, 2001))[1:]
        r = np.tan(theta)
        rd = np.hypot(*distort_normalized(np.column_stack([r, np.zeros_like(r)]), self.lens).T)
        falling = np.flatnonzero(np.diff(rd) <= 0)
        return float(theta[falling[0]] if falling.size else theta[-1])

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: pixel positions inside the image, at least ``margin`` px from the edge."""
        uv = np.atleast_2d(uv)
        return ((uv[:, 0] >= -0.5 + margin) & (uv[:, 0] <= self.width - 0.5 - margin)
                & (uv[:, 1] >= -0.5 + margin) & (uv[:, 1] <= self.height - 0.5 - margin))
