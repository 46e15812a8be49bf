"""The camera rig and the LED control field."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .camera import any_equidistant
from .transforms import are_rotations, invert_transform


@dataclass(frozen=True)
class Rig:
    """Cameras fixed on one rigid body.

    Attributes
    ----------
    cameras : tuple of Camera
    T_rig_cam : (C, 4, 4) array
        Extrinsics: maps camera-``i`` coordinates into the rig frame, mm.
    serial : str
    calibration_id : str
        Identifies the calibration these numbers come from (free text).
    """

    cameras: tuple
    T_rig_cam: np.ndarray
    serial: str = ""
    calibration_id: str = ""
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "cameras", tuple(self.cameras))
        T = np.asarray(self.T_rig_cam, dtype=float).reshape(-1, 4, 4)
        object.__setattr__(self, "T_rig_cam", T)
        if len(self.cameras) == 0:
            raise ValueError("a rig needs at least one camera")
        if T.shape[0] != len(self.cameras):
            raise ValueError(f"{len(self.cameras)} cameras but {T.shape[0]} extrinsic transforms")
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"camera names must be unique, got {names}")
        last = np.array([0.0, 0.0, 0.0, 1.0])                # all cameras at once: a rig per Monte Carlo trial
        rigid = are_rotations(T[:, :3, :3]) & (np.abs(T[:, 3] - last) <= 1e-8 + 1e-5 * last).all(axis=1)
        if not rigid.all():
            name = names[int(np.flatnonzero(~rigid)[0])]
            raise ValueError(f"camera {name!r}: T_rig_cam is not a rigid transform")

    def __getstate__(self) -> dict:
        """The rig without its cached arrays: a process that unpickles it makes them again, read-only as
        everywhere (an unpickled array is writable, and compiled code would take it for another type and
        compile again)."""
        cached = {name for name, v in vars(type(self)).items() if isinstance(v, cached_property)}
        return {k: v for k, v in self.__dict__.items() if k not in cached}

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    @cached_property
    def T_cam_rig(self) -> np.ndarray:
        """(C, 4, 4) transforms mapping rig coordinates into each camera frame (read-only)."""
        T = invert_transform(self.T_rig_cam)
        T.flags.writeable = False
        return T

    @cached_property
    def R_cam_rig(self) -> np.ndarray:
        """(C, 3, 3) rotations of :attr:`T_cam_rig`, C-contiguous (read-only)."""
        R = np.ascontiguousarray(self.T_cam_rig[:, :3, :3])
        R.flags.writeable = False
        return R

    @cached_property
    def t_cam_rig(self) -> np.ndarray:
        """(C, 3) translations of :attr:`T_cam_rig`, mm, C-contiguous (read-only)."""
        t = np.ascontiguousarray(self.T_cam_rig[:, :3, 3])
        t.flags.writeable = False
        return t

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no camera named {name!r}; the rig has {self.names}") from None

    @cached_property
    def image_sizes(self) -> np.ndarray:
        """(C, 2) image width and height of each camera, px (read-only)."""
        size = np.array([[c.width, c.height] for c in self.cameras], float)
        size.flags.writeable = False
        return size

    def per_camera_arrays(self):
        """Stacked intrinsics for vectorized projection: f (C, 2), c (C, 2), lens vectors (C, 9)."""
        return self._intrinsic_arrays

    @cached_property
    def any_equidistant(self):
        """True when a camera's lens is equidistant, else None: the last argument of the compiled loops over
        points (:func:`rigval.geometry.camera.any_equidistant`)."""
        return any_equidistant(self._intrinsic_arrays[2])

    @cached_property
    def _intrinsic_arrays(self):
        f = np.array([[c.fx, c.fy] for c in self.cameras])
        c = np.array([[c.cx, c.cy] for c in self.cameras])
        d = np.array([c.lens for c in self.cameras])
        for a in (f, c, d):
            a.flags.writeable = False
        return f, c, d

    def with_extrinsics(self, T_rig_cam: np.ndarray) -> "Rig":
        return Rig(self.cameras, T_rig_cam, self.serial, self.calibration_id, dict(self.metadata))

    def subset(self, index: int) -> "Rig":
        """A one-camera rig (same rig frame) holding camera ``index`` only."""
        return Rig((self.cameras[index],), self.T_rig_cam[index:index + 1], self.serial,
                   self.calibration_id, dict(self.metadata))


@dataclass(frozen=True)
class ControlField:
    """LED control points surveyed in the world (site) frame.

    Attributes
    ----------
    ids : (N,) array of str
    xyz : (N, 3) array, mm, world frame.
    sigma : (N, 3) array, mm, standard uncertainty of each coordinate.
    normals : (N, 3) array of unit vectors, world frame, or None: each LED's emission direction where the
        field file states it (an LED facing away from a camera is not expected in its image).
    """

    ids: np.ndarray
    xyz: np.ndarray
    sigma: np.ndarray
    metadata: dict = field(default_factory=dict)
    normals: np.ndarray | None = None

    def __post_init__(self):
        ids = np.asarray(self.ids).astype(str)
        xyz = np.asarray(self.xyz, dtype=float).reshape(-1, 3)
        sigma = np.asarray(self.sigma, dtype=float)
        sigma = np.broadcast_to(sigma.reshape(-1, 1) if sigma.ndim == 1 else sigma, xyz.shape).copy()
        if ids.shape[0] != xyz.shape[0]:
            raise ValueError("ids and xyz differ in length")
        if len(set(ids.tolist())) != ids.shape[0]:
            raise ValueError("LED ids must be unique")
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "xyz", xyz)
        object.__setattr__(self, "sigma", sigma)
        if self.normals is not None:
            n = np.asarray(self.normals, dtype=float).reshape(-1, 3)
            length = np.linalg.norm(n, axis=1, keepdims=True)
            if n.shape != xyz.shape or not np.all(np.isfinite(length) & (length > 0)):
                raise ValueError("normals must be (N, 3) nonzero directions, one per LED")
            object.__setattr__(self, "normals", n / length)

    def __len__(self) -> int:
        return self.xyz.shape[0]

    def indices(self, ids) -> np.ndarray:
        """Row indices of the given LED ids (vectorized); KeyError naming the first unknown one."""
        query = np.asarray(ids).astype(str)
        order = np.argsort(self.ids)
        sorted_ids = self.ids[order]
        pos = np.clip(np.searchsorted(sorted_ids, query), 0, max(len(sorted_ids) - 1, 0))
        found = sorted_ids[pos] == query if len(sorted_ids) else np.zeros(query.shape, bool)
        if not np.all(found):
            raise KeyError(f"LED id {str(query[np.flatnonzero(~found)[0]])!r} is not in the control field")
        return order[pos]
