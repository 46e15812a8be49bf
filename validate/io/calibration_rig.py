"""One rig of the calibration files other tools write (:mod:`.calibrations` reads each): the cameras in
the files' order, their extrinsics in one frame, and what was read, in words."""

from __future__ import annotations

import numpy as np

from ..geometry.camera import DISTORTION_NAMES, Camera
from ..geometry.rig import Rig
from ..geometry.transforms import invert_transform
from .calibration_read import FORMAT_TITLES
from .errors import InputError


def rig_from_calibrations(reads: list, serial: str = "") -> Rig:
    """One rig of the calibration files ``reads`` (:class:`CalibrationRead`), in their order.

    One file with its extrinsics gives its rig; several files of one reference frame (EuRoC's body)
    give one rig in the first camera's frame; files of intrinsics alone take their extrinsics from a
    file that has only those (stereo_calib's ``extrinsics.yml``). A single camera is a one-camera rig.

    Parameters
    ----------
    reads : list of CalibrationRead.
    serial : str, the rig's serial number.

    Returns
    -------
    Rig, its metadata naming the files read (``source``).

    Raises
    ------
    InputError
        When the files do not make one rig (no common frame, a camera without extrinsics).
    """
    cams = [c for r in reads for c in r.cameras]
    first = reads[0].path
    if not cams:
        raise InputError(first, "holds no camera's intrinsics", expected="a camera calibration beside the extrinsics")
    extrinsic_only = [r for r in reads if not r.cameras and r.T_ref_cam is not None]
    with_own = [r for r in reads if r.cameras and r.T_ref_cam is not None]
    if extrinsic_only:
        r = extrinsic_only[0]
        if len(extrinsic_only) > 1 or with_own or len(r.T_ref_cam) != len(cams):
            raise InputError(r.path, f"relates {len(r.T_ref_cam)} cameras; the other files give {len(cams)} "
                                     f"cameras{' with extrinsics of their own' if with_own else ''}",
                             expected="one extrinsics file for the cameras of the intrinsics files")
        T = r.T_ref_cam
    elif len(cams) == 1:                             # one camera is the rig frame, whatever it was placed in
        T = np.eye(4)[None]
    elif len(with_own) == len(reads) and len({r.reference for r in reads}) == 1:
        T = np.concatenate([r.T_ref_cam for r in reads])
        T = np.einsum("ij,njk->nik", invert_transform(T[0]), T)
    else:
        missing = [r for r in reads if r.T_ref_cam is None]
        what = "two cameras" if len(cams) == 2 else f"{len(cams)} cameras"
        raise InputError((missing or reads)[0].path, f"{what} and no extrinsics that relate them",
                         expected="a file with the cameras' extrinsics",
                         hint="Give the stereo calibration's R and T (extrinsics.yml), or a camchain of all cameras")
    names = [c.name for c in cams]
    if len(set(names)) < len(names):
        cams = [Camera(f"cam{i}", c.width, c.height, c.fx, c.fy, c.cx, c.cy, c.distortion, lens_model=c.lens_model)
                for i, c in enumerate(cams)]
    source = [{"file": r.path.name, "format": r.format, "sha256": r.sha256} for r in reads]
    ident = "+".join(f"{r.format}:{r.path.name}" for r in reads)
    return Rig(tuple(cams), T, serial=serial, calibration_id=ident, metadata={"source": source})


def describe(rig: Rig, reads: list) -> list:
    """Lines saying what was read: each camera's lens, image size and focal length, the baselines, the notes.

    Parameters
    ----------
    rig : Rig, as :func:`rig_from_calibrations` made it.
    reads : list of CalibrationRead.

    Returns
    -------
    list of str
    """
    lines = [f"{r.path.name}: {FORMAT_TITLES[r.format]}" for r in reads]
    for cam, T in zip(rig.cameras, rig.T_rig_cam):
        coeffs = ", ".join(f"{n} {v:.6g}" for n, v in zip(DISTORTION_NAMES[cam.lens_model], cam.distortion))
        lines.append(f"  {cam.name}: {cam.width} x {cam.height} px, {cam.lens_model} lens, fx {cam.fx:.6g} "
                     f"fy {cam.fy:.6g} px, cx {cam.cx:.6g} cy {cam.cy:.6g} px" + (f"; {coeffs}" if coeffs else "")
                     + (f"; {np.linalg.norm(T[:3, 3]):.3f} mm from {rig.names[0]}" if cam is not rig.cameras[0] else ""))
    lines += [f"  {n}" for r in reads for n in r.notes]
    return lines
