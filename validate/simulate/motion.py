"""Rig motions for synthetic dynamic captures: true ``T_world_rig`` as a function of time.

Each motion is a callable ``motion(t) -> (n, 4, 4)`` over an array of times in s, so
that exposure blur can sample it inside each exposure. Angles in degrees, lengths in mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.transforms import make_transform, rotvec_to_matrix


def _displaced(start_pose, rot_deg, pos_mm):
    """Poses (n, 4, 4): ``start_pose`` turned by world rotation vectors (deg) and moved (mm)."""
    R = rotvec_to_matrix(np.radians(rot_deg)) @ start_pose[:3, :3]
    return make_transform(R, start_pose[:3, 3] + pos_mm)


@dataclass
class RotaryTable:
    """The rig on a table turning about a fixed world axis (the paper's operating-speed test).

    The table speeds up at ``acceleration_deg_s2`` from rest to ``omega_deg_s`` and keeps it.
    ``start_pose`` is ``T_world_rig`` at t = 0; the axis passes through ``axis_point_mm``.
    """

    start_pose: np.ndarray
    omega_deg_s: float = 30.0
    axis: tuple = (0.0, 0.0, 1.0)
    axis_point_mm: tuple | None = None      # default: the rig origin at t = 0 (zero radius)
    acceleration_deg_s2: float = 200.0

    def angle_deg(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if self.acceleration_deg_s2 <= 0:
            return self.omega_deg_s * t
        t_acc = abs(self.omega_deg_s) / self.acceleration_deg_s2
        a = np.sign(self.omega_deg_s) * self.acceleration_deg_s2
        return np.where(t < t_acc, 0.5 * a * t**2, 0.5 * a * t_acc**2 + self.omega_deg_s * (t - t_acc))

    def __call__(self, t) -> np.ndarray:
        axis = np.asarray(self.axis, float) / np.linalg.norm(self.axis)
        p = np.asarray(self.start_pose[:3, 3] if self.axis_point_mm is None else self.axis_point_mm, float)
        R = rotvec_to_matrix(np.radians(self.angle_deg(t))[:, None] * axis)
        R0, t0 = self.start_pose[:3, :3], self.start_pose[:3, 3]
        return make_transform(R @ R0, p + np.einsum("nij,j->ni", R, t0 - p))


@dataclass
class LinearRail:
    """The rig carried along a straight line at constant speed (orientation fixed)."""

    start_pose: np.ndarray
    direction: tuple = (1.0, 0.0, 0.0)
    speed_mm_s: float = 200.0

    def __call__(self, t) -> np.ndarray:
        d = np.asarray(self.direction, float) / np.linalg.norm(self.direction)
        t = np.asarray(t, float)
        n = t.size
        return make_transform(np.broadcast_to(self.start_pose[:3, :3], (n, 3, 3)),
                              self.start_pose[:3, 3] + self.speed_mm_s * t[:, None] * d)


@dataclass
class FreeHand:
    """Smooth hand-held motion: a seeded sum of sinusoids on every DOF."""

    start_pose: np.ndarray
    amplitude_deg: float = 10.0
    amplitude_mm: float = 300.0
    max_frequency_hz: float = 0.7
    seed: int = 0

    def __call__(self, t) -> np.ndarray:
        rng = np.random.default_rng(self.seed)
        t = np.asarray(t, float)
        f = rng.uniform(0.1, self.max_frequency_hz, (6, 3))
        ph = rng.uniform(0, 2 * np.pi, (6, 3))
        w = np.sin(2 * np.pi * f[None] * t[:, None, None] + ph[None]).sum(axis=2) / 3.0
        w -= np.sin(ph).sum(axis=1)[None] / 3.0           # starts at the start pose
        return _displaced(self.start_pose, self.amplitude_deg * w[:, :3], self.amplitude_mm * w[:, 3:])


@dataclass
class Vibration:
    """A still rig shaking: sinusoidal vibration of small amplitude on every DOF."""

    start_pose: np.ndarray
    amplitude_deg: float = 0.01
    amplitude_mm: float = 0.2
    frequency_hz: float = 12.0
    seed: int = 0

    def __call__(self, t) -> np.ndarray:
        rng = np.random.default_rng(self.seed)
        t = np.asarray(t, float)
        ph = rng.uniform(0, 2 * np.pi, 6)
        w = np.sin(2 * np.pi * self.frequency_hz * t[:, None] + ph[None])
        return _displaced(self.start_pose, self.amplitude_deg * w[:, :3], self.amplitude_mm * w[:, 3:])


@dataclass
class Static:
    """A rig standing still."""

    start_pose: np.ndarray

    def __call__(self, t) -> np.ndarray:
        return np.broadcast_to(self.start_pose, (np.asarray(t).size, 4, 4)).copy()


MOTIONS = {"static": Static, "rotary_table": RotaryTable, "linear_rail": LinearRail, "free_hand": FreeHand,
           "vibration": Vibration}


def make_motion(kind: str, start_pose: np.ndarray, **params):
    """A motion by name with its parameters.

    Parameters
    ----------
    kind : str, a key of :data:`MOTIONS`.
    start_pose : (4, 4) array, ``T_world_rig`` at time 0, mm.
    **params : the motion's own parameters.

    Returns
    -------
    callable, ``times (n,) s -> (n, 4, 4)`` true ``T_world_rig``.

    Raises
    ------
    ValueError
        For an unknown ``kind``.
    """
    if kind not in MOTIONS:
        raise ValueError(f"unknown motion {kind!r}; known: {sorted(MOTIONS)}")
    return MOTIONS[kind](start_pose, **params)
