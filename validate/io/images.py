"""Image files of a session, read lazily: one frame's images at a time, never the whole sequence.

A session holds its frames either as one file per camera and frame,
``images/<camera>/<frame:06d>.png`` (or ``.tif`` / ``.tiff``), or as one multi-page TIFF stack per
camera, ``images/<camera>.tif``, whose page ``i`` is the ``i``-th row of ``frames.csv``. The pixel
data must be single-channel, 8- or 16-bit (12-bit sensors write 16-bit files).

A camera vendor's format is one reader function: ``register_reader(".raw", my_reader)`` with
``my_reader(path) -> (H, W) uint8 or uint16 array``; it raises :class:`~rigval.io.errors.InputError`
for a file it cannot read. Frames are decoded by OpenCV (PNG, TIFF files) and tifffile (TIFF
stacks), the fastest well-kept decoders measured for each (``benchmarks/bench_images.py``).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from .errors import InputError

def _check(path, img):
    if img is None:
        raise InputError(path, "not a readable image", expected="an 8- or 16-bit PNG or TIFF")
    if img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
        raise InputError(path, f"image is {img.dtype} with shape {img.shape}",
                         expected="a single-channel (grey) 8- or 16-bit image")
    return img


def read_opencv(path) -> np.ndarray:
    """A single-channel 8- or 16-bit image file, decoded by OpenCV.

    Parameters
    ----------
    path : the image file (PNG, TIFF, ...).

    Returns
    -------
    (H, W) array, uint8 or uint16.

    Raises
    ------
    InputError
        For a file OpenCV cannot decode, or an image of colour or of another depth.
    """
    return _check(path, cv2.imread(str(path), cv2.IMREAD_UNCHANGED))


READERS = {".png": read_opencv, ".tif": read_opencv, ".tiff": read_opencv}


def register_reader(suffix: str, reader) -> None:
    """Read files ending in ``suffix`` (e.g. ``".raw"``) with ``reader(path) -> 2-D uint8/uint16 array``.

    Parameters
    ----------
    suffix : str, with its dot, lower case.
    reader : callable, path -> (H, W) uint8 or uint16 array.
    """
    READERS[suffix.lower()] = reader


def read_image(path) -> np.ndarray:
    """One image file as a 2-D array, by the reader of its suffix (:func:`register_reader`; OpenCV otherwise).

    Parameters
    ----------
    path : the image file.

    Returns
    -------
    (H, W) array, uint8 or uint16.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "image file not found")
    reader = READERS.get(path.suffix.lower())
    if reader is None:
        raise InputError(path, f"no reader for {path.suffix!r} files",
                         expected=f"one of {sorted(READERS)} (or register_reader for a vendor format)")
    return _check(path, reader(path))


def frame_file(root: Path, camera: str, frame: int, suffix: str = ".png") -> Path:
    """Where a session keeps a camera's image of a frame: ``<root>/<camera>/<frame, 6 digits><suffix>``.

    Parameters
    ----------
    root : Path, the session's image folder.
    camera : str, the camera's name.
    frame : int
    suffix : str

    Returns
    -------
    Path
    """
    return Path(root) / camera / f"{frame:06d}{suffix}"


@dataclass
class ImageSequence:
    """The image frames of a session (lazy).

    Attributes
    ----------
    root : the ``images`` folder.
    frames : DataFrame ``frame, time_s`` (``frames.csv``).
    cameras : camera names, rig order.
    sizes : ``(width, height)`` px of each camera (the rig file's), or None; every image read is
        checked against its camera's size.

    Checked at the door: an image file of a frame that ``frames.csv`` does not list is refused by
    name (it would be ignored silently otherwise).
    """

    root: Path
    frames: pd.DataFrame
    cameras: list
    sizes: list | None = None

    def __post_init__(self):
        self.root = Path(self.root)
        self._stacks = {}
        self._files = {}
        for cam in self.cameras:
            stack = next((self.root / f"{cam}{s}" for s in (".tif", ".tiff") if (self.root / f"{cam}{s}").is_file()),
                         None)
            if stack is not None:
                self._stacks[cam] = stack
                continue
            folder = self.root / cam
            if folder.is_dir():
                self._files[cam] = {int(p.stem): p for p in folder.iterdir()
                                    if p.suffix.lower() in READERS and p.stem.isdigit()}
        if not self._stacks and not any(self._files.values()):
            raise InputError(self.root, "no image files for any camera",
                             expected=f"images/<camera>/<frame>.png or images/<camera>.tif for {self.cameras}")
        listed = set(self.frames["frame"].astype(int).tolist())
        for cam, files in self._files.items():
            extra = sorted(set(files) - listed)
            if extra:
                raise InputError(files[extra[0]], f"frame {extra[0]} is not listed in frames.csv "
                                 f"({len(extra)} image file{'s' if len(extra) > 1 else ''} of {cam!r} are not)",
                                 expected="a row in frames.csv (frame, time_s) for every image file, or the file "
                                          "moved out of images/")

    def __len__(self) -> int:
        return len(self.frames)

    def paths(self) -> list:
        """Every image file of the sequence (for provenance hashes)."""
        return sorted(list(self._stacks.values()) + [p for d in self._files.values() for p in d.values()])

    def tasks(self):
        """``(frame, time_s, {camera index: (path, page, (height, width) or None)})`` per frame: what a
        worker needs to read it (page -1 for a single-frame file)."""
        for row, (frame, t) in enumerate(zip(self.frames["frame"].to_numpy(), self.frames["time_s"].to_numpy())):
            where = {}
            for k, cam in enumerate(self.cameras):
                shape = None if self.sizes is None else (int(self.sizes[k][1]), int(self.sizes[k][0]))
                if cam in self._stacks:
                    where[k] = (str(self._stacks[cam]), row, shape)
                elif int(frame) in self._files.get(cam, {}):
                    where[k] = (str(self._files[cam][int(frame)]), -1, shape)
            yield int(frame), float(t), where


def read_frame_images(where: dict, hashes: dict | None = None) -> dict:
    """``{camera index: image}`` from a :meth:`ImageSequence.tasks` entry (run by workers); with
    ``hashes``, the SHA-256 of each single-frame file read is added to it (path -> hex digest).

    Parameters
    ----------
    where : dict, camera index -> ``(path, page[, shape])``: a file (page -1), a page of a TIFF stack,
        or a ROS bag's message (:class:`rigval.io.bags.BagImage` as the page); ``shape`` the expected one.
    hashes : dict, optional, filled.

    Returns
    -------
    dict, camera index -> (H, W) uint8 or uint16 array.
    """
    from .bags import BagImage, decode_bag_image
    out = {}
    for k, (path, page, *shape) in where.items():
        if isinstance(page, BagImage):           # a ROS bag's message (rigval.io.bags), hashed with the bag's files
            out[k] = decode_bag_image(page)
            path = f"{path}, topic {page.topic}, stamp {page.stamp_ns} ns"
        elif page < 0 and hashes is not None and READERS.get(Path(path).suffix.lower()) is read_opencv:
            try:                                 # one read of the bytes serves the hash and the decoder
                data = Path(path).read_bytes()
            except OSError:
                raise InputError(path, "image file not found") from None
            hashes[path] = hashlib.sha256(data).hexdigest()
            out[k] = _check(path, cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED))
        elif page < 0:
            out[k] = read_image(path)
            if hashes is not None:
                hashes[path] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        else:
            import tifffile
            try:
                out[k] = _check(path, tifffile.imread(path, key=page))
            except IndexError:
                raise InputError(path, f"the stack has no page {page}",
                                 expected="one page per row of frames.csv") from None
        expected = shape[0] if shape else None
        if expected is not None and out[k].shape != tuple(expected):
            where_page = f" (page {page})" if isinstance(page, int) and page >= 0 else ""
            raise InputError(path, f"image{where_page} is {out[k].shape[1]} x {out[k].shape[0]} px",
                             expected=f"{expected[1]} x {expected[0]} px, the camera's image_size in the rig file "
                                      "(width x height; swapped?)")
    return out
