"""Each camera on its own: where its images put it, and what that says about the rig file's extrinsics.

A rig file whose ``T_rig_cam`` of one camera is wrong by far (the matrix written inverted, as
``T_cam_rig``; a camera mounted elsewhere than the file says) leaves the rig's tracker nothing that
verifies, or a resection that rejects that camera's spots: the run then fails or does not conform
without saying why. Each camera identified *alone* (:func:`cameras_alone`: its own spots and the
control field, no extrinsics used) gives its pose ``T_world_cam``; two cameras seen in the same
frame give camera ``k``'s extrinsics as camera ``r`` and its stated extrinsics show them,
``T_rig_cam_k = T_rig_cam_r @ inv(T_world_cam_r) @ T_world_cam_k``. :func:`extrinsic_hints` compares
them with the rig file's, and with its inverse, and names the camera in words.

This is a plausibility check for gross errors (beyond :data:`FAR_DEG` or :data:`FAR_MM`), not a test:
small changes are the camera check's (:mod:`rigval.metrology.camera_check`), with their uncertainty.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from ...geometry.rig import ControlField, Rig
from ...geometry.transforms import invert_transform, matrix_to_rotvec

FAR_DEG = 2.0          # extrinsics this far from the rig file's, in rotation or camera centre, are a gross error
FAR_MM = 100.0
MIN_SPOTS = 4          # spots a camera needs in a frame to be identified alone
MAX_FRAMES = 6         # frames a diagnosis looks at (each costs one acquisition per camera)


def cameras_alone(rig: Rig, field: ControlField, detections: pd.DataFrame, frames) -> np.ndarray:
    """Each camera's pose identified from its own spots alone, frame by frame.

    Parameters
    ----------
    rig, field : the session's geometry; only the cameras' intrinsics are used.
    detections : spot table (``frame, time_s, camera, u_px, v_px``, optional ``led_id``: where a
        camera's spots carry labels they are used, else the camera is acquired from the field's geometry).
    frames : the frame numbers to look at.

    Returns
    -------
    T_world_cam : (F, C, 4, 4) mm, NaN where a camera had fewer than :data:`MIN_SPOTS` spots or was not
        identified.
    """
    from .tracker import Tracker, TrackerConfig, frames_from_detections, group_frames
    frames = list(frames)
    out = np.full((len(frames), rig.n_cameras, 4, 4), np.nan)
    singles = [Rig((cam,), np.eye(4)[None]) for cam in rig.cameras]
    for f, frame in enumerate(frames):
        spots = detections[detections["frame"] == frame]
        for k, (name, single) in enumerate(zip(rig.names, singles)):
            own = spots[spots["camera"] == name]
            if len(own) < MIN_SPOTS:
                continue
            tracker = Tracker(single, field, TrackerConfig())
            for fi in frames_from_detections(group_frames(own), single):
                tracker.step(fi)
            if tracker.accepted_pairs[0].size:
                out[f, k] = tracker.poses[-1]
    return out


def _gap(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """Rotation (deg) and camera-centre distance (mm) between two ``T_rig_cam``."""
    angle = float(np.degrees(np.linalg.norm(matrix_to_rotvec(T_a[:3, :3] @ T_b[:3, :3].T))))
    return angle, float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))


def _far(gap) -> bool:
    return gap[0] > FAR_DEG or gap[1] > FAR_MM


@dataclass(frozen=True)
class ExtrinsicHint:
    """A camera whose stated ``T_rig_cam`` its images contradict: ``camera`` (None when no camera can be
    singled out), ``inverted`` (the inverse matrix fits), the gap between the stated extrinsics and those
    shown (``rotation_deg``, camera centre ``shift_mm``) and the hint in words (``text``)."""

    camera: str | None
    inverted: bool
    rotation_deg: float
    shift_mm: float
    text: str

    def __str__(self) -> str:
        return self.text

    def to_dict(self) -> dict:
        return asdict(self)


def extrinsic_hints(rig: Rig, T_world_cam: np.ndarray) -> list[ExtrinsicHint]:
    """The cameras whose stated ``T_rig_cam`` the images contradict by far (empty: none).

    Parameters
    ----------
    rig : the rig file's cameras and extrinsics.
    T_world_cam : (F, C, 4, 4) each camera's pose identified alone in the same frames (NaN where not):
        :func:`cameras_alone`, or the single-camera resections of a still rig.

    A camera is named when no other camera seen with it agrees with its stated extrinsics within
    :data:`FAR_DEG` and :data:`FAR_MM` while another camera does agree with a third one, or when the
    inverse of its stated matrix is what another camera shows (written as ``T_cam_rig``).

    Returns
    -------
    list of :class:`ExtrinsicHint`, each with the message a user reads.
    """
    P = np.asarray(T_world_cam, float).reshape(-1, rig.n_cameras, 4, 4)
    S, S_inv = rig.T_rig_cam, invert_transform(rig.T_rig_cam)
    seen = np.isfinite(P).all(axis=(2, 3))
    agree = np.zeros(rig.n_cameras, int)
    far = np.zeros(rig.n_cameras, int)
    inverted, shown = {}, {}
    for f in range(P.shape[0]):
        for k in np.flatnonzero(seen[f]):
            for r in np.flatnonzero(seen[f]):
                if r == k:
                    continue
                M = S[r] @ invert_transform(P[f, r]) @ P[f, k]      # camera k in the rig, as camera r shows it
                gap = _gap(M, S[k])
                if not _far(gap):
                    agree[k] += 1
                    continue
                far[k] += 1
                shown.setdefault(k, (gap, M))
                if not _far(_gap(M, S_inv[k])):
                    inverted.setdefault(k, _gap(M, S_inv[k]))
    names = rig.names
    tol = f"within {FAR_DEG:g} deg and {FAR_MM:g} mm"
    hints = [ExtrinsicHint(names[k], True, *shown[k][0],
                           f"camera {names[k]!r}: its images show the inverse of the rig file's T_rig_cam ({tol}): "
                           "the matrix was probably written as T_cam_rig (rig coordinates into the camera); invert "
                           "it (R' and -R't)")
             for k in sorted(inverted) if agree[k] == 0]
    if hints:
        return hints
    wrong = [k for k in range(rig.n_cameras) if far[k] and not agree[k]]
    if wrong and (agree > 0).any():
        for k in wrong:
            (angle, mm), M = shown[k]
            hints.append(ExtrinsicHint(
                names[k], False, angle, mm,
                f"camera {names[k]!r}: its images put it {angle:.3g} deg and {mm:.4g} mm from where the rig file's "
                f"T_rig_cam has it, while the other cameras agree with theirs: check that camera's T_rig_cam (the "
                f"images show rotation {np.round(M[:3, :3], 4).tolist()}, translation {np.round(M[:3, 3], 1).tolist()}"
                " mm)"))
    elif wrong:
        hints.append(ExtrinsicHint(
            None, False, float("nan"), float("nan"),
            f"cameras {', '.join(repr(names[k]) for k in wrong)}: their images disagree with the rig file's "
            f"T_rig_cam by more than {FAR_DEG:g} deg or {FAR_MM:g} mm, and no two cameras agree: check the rig "
            "file's extrinsics (each maps camera coordinates into the rig frame, mm)"))
    return hints


def identification_hints(rig: Rig, field: ControlField, detections: pd.DataFrame, frames) -> list[ExtrinsicHint]:
    """:func:`extrinsic_hints` from up to :data:`MAX_FRAMES` of ``frames`` (frames the rig's tracker
    could not identify, or whose spots of a camera it left unlabelled), each camera acquired alone; a
    camera too sparsely seen to be acquired alone is placed by another camera's pose and tried with its
    stated extrinsics and with their inverse (:func:`explained_by`).

    Parameters
    ----------
    rig, field : the session's rig and LED field.
    detections : DataFrame of the session's spots (``frame, camera, u_px, v_px``, px).
    frames : iterable of frame numbers.

    Returns
    -------
    list of :class:`ExtrinsicHint` (empty: the images contradict no camera's extrinsics).
    """
    frames = list(frames)
    if len(frames) > MAX_FRAMES:
        frames = [frames[i] for i in np.linspace(0, len(frames) - 1, MAX_FRAMES).round().astype(int)]
    P = cameras_alone(rig, field, detections, frames)
    seen = np.isfinite(P).all(axis=(2, 3))
    S, S_inv = rig.T_rig_cam, invert_transform(rig.T_rig_cam)
    for f, frame in enumerate(frames):
        spots = detections[detections["frame"] == frame]
        for k in np.flatnonzero(~seen[f]):
            uv = spots.loc[spots["camera"] == rig.names[k], ["u_px", "v_px"]].to_numpy(float)
            if len(uv) < MIN_SPOTS:
                continue
            for r in np.flatnonzero(seen[f]):
                T_world_rig = P[f, r] @ S_inv[r]                  # the rig where camera r and its file put it
                fits = [H for H in (S[k], S_inv[k]) if explained_by(rig.cameras[k], field, T_world_rig @ H, uv)]
                if fits:
                    P[f, k] = T_world_rig @ fits[0]
                    break
    return extrinsic_hints(rig, P)


GATE_PX = 3.0          # a spot is explained by an LED projected this close (the tracker's first acquisition gate)


def explained_by(camera, field: ControlField, T_world_cam: np.ndarray, uv: np.ndarray) -> bool:
    """Whether a camera at ``T_world_cam`` would see an LED within :data:`GATE_PX` of each of at least
    :data:`MIN_SPOTS` and 80 % of its spots: by chance, a wrong pose does not.

    Parameters
    ----------
    camera : Camera
    field : ControlField, world frame, mm.
    T_world_cam : (4, 4) array, the camera's pose, mm.
    uv : (n, 2) array, the camera's spots, px.

    Returns
    -------
    bool
    """
    T_cam_world = invert_transform(T_world_cam)
    Xc = field.xyz @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    front = Xc[:, 2] > 100.0
    if not front.any():
        return False
    p = camera.project(Xc[front])
    p = p[camera.in_image(p)]
    if not len(p):
        return False
    d = np.linalg.norm(uv[:, None, :] - p[None], axis=2).min(axis=1)
    n = int((d <= GATE_PX).sum())
    return n >= MIN_SPOTS and n >= 0.8 * len(uv)
