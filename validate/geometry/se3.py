"""The Lie group SE(3) of rigid transforms: the logarithm of a transform (its twist), the exponential of a
twist (a screw motion) and the screw extrapolation of a motion, compiled, with their Python entry points.

Conventions as in :mod:`.transforms`: ``T_a_b`` maps frame ``b`` into frame ``a``, lengths in mm; a twist is
``(rotation vector rad, rho mm)``.
"""

from __future__ import annotations

import numpy as np

from ..compiled import kernel
from .transforms import _quaternion, rodrigues


@kernel
def _so3_jacobian_coefficients(theta):
    """``(a, b, d)`` of V = I + a K + b K^2 (the left Jacobian of SO(3) in the SE(3) exponential, K = [phi]x,
    theta = |phi|) and of V^-1 = I - K / 2 + d K^2; series below 0.05 rad, where the closed forms cancel."""
    t2 = theta * theta
    if theta < 0.05:
        return (0.5 - t2 / 24.0 + t2 * t2 / 720.0, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0,
                1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0)
    half = 0.5 * theta
    return ((1.0 - np.cos(theta)) / t2, (theta - np.sin(theta)) / (t2 * theta), (1.0 - half / np.tan(half)) / t2)


@kernel
def _apply_so3_jacobian(p0, p1, p2, a, b, x0, x1, x2, out):
    """``out[:3] = (I + a K + b K^2) x`` with K = [phi]x, phi = (p0, p1, p2)."""
    k0, k1, k2 = p1 * x2 - p2 * x1, p2 * x0 - p0 * x2, p0 * x1 - p1 * x0
    out[0] = x0 + a * k0 + b * (p1 * k2 - p2 * k1)
    out[1] = x1 + a * k1 + b * (p2 * k0 - p0 * k2)
    out[2] = x2 + a * k2 + b * (p0 * k1 - p1 * k0)


@kernel
def _se3_log(T, twist):
    """The twist (6,) of a rigid transform ``T`` (4, 4), written into ``twist``; the rotation vector through
    the quaternion, as :func:`.transforms.matrix_to_rotvec`."""
    R = np.empty((3, 3))                        # a C-ordered copy: a view of T would compile _quaternion again
    for i in range(3):
        for j in range(3):
            R[i, j] = T[i, j]
    q = np.empty(4)
    _quaternion(R, q)
    x, y, z, w = q[0], q[1], q[2], q[3]
    s = np.sqrt(x * x + y * y + z * z)
    scale = 2.0 / (w if w != 0.0 else 1.0) if s < 1e-12 else 2.0 * np.arctan2(s, w) / s
    p0, p1, p2 = x * scale, y * scale, z * scale
    _, _, d = _so3_jacobian_coefficients(np.sqrt(p0 * p0 + p1 * p1 + p2 * p2))
    twist[0], twist[1], twist[2] = p0, p1, p2
    _apply_so3_jacobian(p0, p1, p2, -0.5, d, T[0, 3], T[1, 3], T[2, 3], twist[3:])


@kernel
def _se3_exp(twist, T):
    """The rigid transform of a twist (6,), written into ``T`` (4, 4)."""
    p0, p1, p2 = twist[0], twist[1], twist[2]
    a, b, _ = _so3_jacobian_coefficients(np.sqrt(p0 * p0 + p1 * p1 + p2 * p2))
    R, p = np.empty((3, 3)), np.empty(3)        # C-ordered, as the other callers' (a view compiles them again)
    rodrigues(twist[:3], R)
    _apply_so3_jacobian(p0, p1, p2, a, b, twist[3], twist[4], twist[5], p)
    for i in range(3):
        for j in range(3):
            T[i, j] = R[i, j]
        T[i, 3] = p[i]
        T[3, i] = 0.0
    T[3, 3] = 1.0


@kernel
def times_inverse(A, B, out):
    """``out[:3] = (A B^-1)[:3]`` for rigid transforms, the rigid inverse written out (compiled).

    Parameters
    ----------
    A : (4, 4) array, ``T_a_b``.
    B : (4, 4) array, ``T_c_b``.
    out : (3, 4) or (4, 4) array, written: the top rows of ``T_a_c``; a last row is left as it is.
    """
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[j, 0] + A[i, 1] * B[j, 1] + A[i, 2] * B[j, 2]
    for i in range(3):
        out[i, 3] = A[i, 3] - (out[i, 0] * B[0, 3] + out[i, 1] * B[1, 3] + out[i, 2] * B[2, 3])


@kernel
def _screw_extrapolation(T_prev, T_last, s, out):
    D = np.empty((4, 4))                        # T_last T_prev^-1, the world-frame increment
    times_inverse(T_last, T_prev, D)
    twist = np.empty(6)
    _se3_log(D, twist)
    for i in range(6):
        twist[i] *= s
    E = np.empty((4, 4))
    _se3_exp(twist, E)
    for i in range(3):
        for j in range(4):
            out[i, j] = E[i, 0] * T_last[0, j] + E[i, 1] * T_last[1, j] + E[i, 2] * T_last[2, j]
        out[i, 3] += E[i, 3]
        out[3, i] = 0.0
    out[3, 3] = 1.0


def se3_log(T: np.ndarray) -> np.ndarray:
    """The twist of a rigid transform: the inverse of :func:`se3_exp`.

    Parameters
    ----------
    T : (4, 4) array, mm.

    Returns
    -------
    (6,) array: rotation vector, rad, then rho, mm, with ``se3_exp(twist) == T``.
    """
    twist = np.empty(6)
    _se3_log(np.ascontiguousarray(T, dtype=float), twist)
    return twist


def se3_exp(twist: np.ndarray) -> np.ndarray:
    """The rigid transform of a twist: a screw motion.

    Parameters
    ----------
    twist : (6,) array: rotation vector, rad, then rho, mm.

    Returns
    -------
    (4, 4) array, mm.
    """
    T = np.empty((4, 4))
    _se3_exp(np.ascontiguousarray(twist, dtype=float), T)
    return T


def screw_extrapolation(T_prev: np.ndarray, T_last: np.ndarray, s: float) -> np.ndarray:
    """The screw motion from ``T_prev`` to ``T_last`` continued ``s`` times its length from ``T_last``.

    ``se3_exp(s * se3_log(T_last @ invert_transform(T_prev))) @ T_last`` (a world-frame increment), in one
    compiled call.

    Parameters
    ----------
    T_prev, T_last : (4, 4) arrays, mm, ``T_world_rig`` of two frames.
    s : float, how far on: 1 the same motion again, negative back.

    Returns
    -------
    (4, 4) array, mm, the extrapolated ``T_world_rig``.
    """
    out = np.empty((4, 4))
    _screw_extrapolation(np.ascontiguousarray(T_prev, dtype=float), np.ascontiguousarray(T_last, dtype=float),
                         float(s), out)
    return out
