"""Image sessions recorded as ROS bags: ROS 1 ``.bag`` files and ROS 2 bag folders (sqlite3 or mcap storage).

``session.yaml`` names the bag and one image topic per camera::

    images: {bag: capture.bag, topics: {cam0: /cam0/image_raw, cam1: /cam1/image_raw}, tolerance_s: 0.002}

Messages are ``sensor_msgs/Image`` (``mono8``, ``mono16``, or their OpenCV names ``8UC1``, ``16UC1``; any
other encoding is refused by name) or ``sensor_msgs/CompressedImage`` (PNG; JPEG is read and marked lossy).
Frames come from the header stamps: the stamps of all cameras, in time order, are grouped into one frame
while they lie within ``tolerance_s`` of the frame's first stamp (a camera's second image within it starts
a new frame); a frame missing for one camera is a frame that camera did not record. A frame's time is its
first stamp, in seconds from the bag's first frame (the absolute stamp of frame 0 is in the provenance).

The bag is read by ``rosbags`` (pure Python, no ROS installation), one message at a time: a first pass
reads the stamps, and :meth:`BagSequence.tasks` streams the images in frame order, holding only the frames
whose cameras' messages are still to come, so memory stays flat in the bag's size.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from .errors import InputError

RAW_ENCODINGS = {"mono8": np.uint8, "8UC1": np.uint8, "mono16": np.uint16, "16UC1": np.uint16}
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
DEFAULT_TOLERANCE_S = 0.002


@dataclass
class BagImage:
    """One image message, as a worker needs it to decode: the bag, its topic, the stamp (ns) and the payload."""

    bag: str
    topic: str
    stamp_ns: int
    compressed: bool
    encoding: str           # the raw image's encoding, or the compressed image's format
    width: int
    height: int
    step: int
    bigendian: bool
    data: bytes


def decode_bag_image(img: BagImage) -> np.ndarray:
    """(H, W) uint8 or uint16 of one image message; an encoding the suite does not measure is refused by name.

    Parameters
    ----------
    img : BagImage, the message (its bag, topic, stamp and payload).

    Returns
    -------
    (H, W) array, uint8 or uint16, the grey image (colour and Bayer encodings are refused).
    """
    where = f"{img.bag}, topic {img.topic}, stamp {img.stamp_ns} ns"
    if img.compressed:
        out = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_UNCHANGED)
        if out is None or out.ndim != 2:
            raise InputError(where, f"compressed image ({img.encoding!r}) is not a single-channel PNG or JPEG",
                             expected="sensor_msgs/CompressedImage of a grey PNG (or JPEG)")
        return out
    dtype = RAW_ENCODINGS.get(img.encoding)
    if dtype is None:
        raise InputError(where, f"image encoding {img.encoding!r} is not read", field="encoding",
                         expected=f"one of {sorted(RAW_ENCODINGS)} (grey images; a colour or Bayer camera's "
                                  "images must be converted to mono first)")
    itemsize = np.dtype(dtype).itemsize
    if img.step < img.width * itemsize or len(img.data) < img.step * img.height:
        raise InputError(where, f"holds {len(img.data)} bytes for {img.height} rows of step {img.step}",
                         expected=f"{img.width} x {img.height} px of {img.encoding}")
    rows = np.frombuffer(img.data, np.uint8, img.step * img.height).reshape(img.height, img.step)
    out = rows[:, :img.width * itemsize].copy().view(np.dtype(dtype).newbyteorder(">" if img.bigendian else "<"))
    return out.astype(dtype, copy=False)


def _open(path: Path):
    from rosbags.highlevel import AnyReader
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as exc:                        # rosbags raises its own errors for a file that is no bag
        raise InputError(path, f"is not a readable ROS bag ({type(exc).__name__}: {str(exc)[:120]})",
                         expected="a ROS 1 .bag file or a ROS 2 bag folder (sqlite3 or mcap)") from None
    return reader


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


class BagSequence:
    """The image frames of a session recorded in a ROS bag (lazy); the interface of
    :class:`rigval.io.images.ImageSequence`.

    Parameters
    ----------
    bag : the ``.bag`` file or ROS 2 bag folder; topics : camera name -> image topic; cameras : camera names,
    rig order; sizes : ``(width, height)`` px of each camera, checked on every image; tolerance_s : see module.
    """

    #: frames whose images may wait at once for spot extraction: each task carries its messages' pixels
    frames_in_flight = 4

    def __init__(self, bag, topics: dict, cameras: list, sizes=None, tolerance_s: float = DEFAULT_TOLERANCE_S,
                 where: str = "images"):
        self.bag = Path(bag)
        self.root = self.bag.parent
        self.cameras = list(cameras)
        self.sizes = sizes
        self.topics = {str(k): str(v) for k, v in topics.items()}
        unknown = sorted(set(self.topics) - set(self.cameras))
        if unknown:
            raise InputError(where, f"camera {unknown[0]!r} is not a camera of the rig", field=f"{where}.topics",
                             expected=f"topics for the rig's cameras {self.cameras}")
        if not self.bag.exists():
            raise InputError(self.bag, "ROS bag not found", field=f"{where}.bag")
        reader = _open(self.bag)
        try:
            by_topic = {c.topic: c for c in reader.connections}
            for cam, topic in self.topics.items():
                if topic not in by_topic:
                    raise InputError(self.bag, f"has no topic {topic!r} (camera {cam})", field=f"{where}.topics.{cam}",
                                     expected=f"one of its image topics {sorted(t for t, c in by_topic.items() if c.msgtype in IMAGE_TYPES)}")
                if by_topic[topic].msgtype not in IMAGE_TYPES:
                    raise InputError(self.bag, f"topic {topic!r} carries {by_topic[topic].msgtype}",
                                     field=f"{where}.topics.{cam}", expected=" or ".join(IMAGE_TYPES))
            cam_of = {t: self.cameras.index(c) for c, t in self.topics.items()}
            stamps, formats = [], {}
            for conn, _, raw in reader.messages(self._connections(reader)):
                msg = reader.deserialize(raw, conn.msgtype)
                stamps.append((_stamp(msg), cam_of[conn.topic]))
                if conn.msgtype.endswith("CompressedImage"):
                    formats.setdefault(conn.topic, set()).add(str(msg.format).lower())
            self.counts = {t: sum(1 for _, k in stamps if k == cam_of[t]) for t in self.topics.values()}
            self.kinds = {t: by_topic[t].msgtype for t in self.topics.values()}
        finally:
            reader.close()
        if not stamps:
            raise InputError(self.bag, "holds no image message on the topics named", field=f"{where}.topics")
        stamps.sort()
        for k in range(len(self.cameras)):
            own = [s for s, c in stamps if c == k]
            twice = [a for a, b in zip(own, own[1:]) if a == b]
            if twice:
                raise InputError(self.bag, f"camera {self.cameras[k]}'s topic has two images stamped {twice[0]} ns",
                                 expected="one image per stamp and camera")
        tol = int(round(tolerance_s * 1e9))
        self._frame_of, first, members = {}, [], set()
        for s, k in stamps:
            if not first or s - first[-1] > tol or k in members:
                first.append(s)
                members = set()
            members.add(k)
            self._frame_of[(k, s)] = len(first) - 1
        self._expected = np.bincount(np.array(list(self._frame_of.values())), minlength=len(first))
        self.t0_ns = first[0]
        self.frames = pd.DataFrame({"frame": np.arange(len(first)),
                                    "time_s": (np.array(first, np.int64) - first[0]) / 1e9})
        self.lossy = sorted(t for t, f in formats.items() if any("jpeg" in x or "jpg" in x for x in f))

    def _connections(self, reader) -> list:
        """The image topics' connections of an open ``reader`` (a reader's connections serve it alone)."""
        wanted = set(self.topics.values())
        return [c for c in reader.connections if c.topic in wanted]

    def __len__(self) -> int:
        return len(self.frames)

    def paths(self) -> list:
        """The bag's files (for provenance hashes)."""
        return sorted(p for p in self.bag.rglob("*") if p.is_file()) if self.bag.is_dir() else [self.bag]

    def describe(self) -> dict:
        """The bag, its topics and message counts, for the provenance (its files' SHA-256 are hashed with the
        images: :func:`rigval.estimator.image.detection.session_detections`)."""
        return {"bag": self.bag.name, "topics": dict(self.topics), "messages": dict(self.counts),
                "message_types": dict(self.kinds), "frames": len(self), "first_stamp_ns": self.t0_ns,
                "lossy_topics": self.lossy}

    def tasks(self):
        """``(frame, time_s, {camera index: (bag, BagImage, (height, width) or None)})`` per frame, in frame order."""
        reader = _open(self.bag)
        cam_of = {t: self.cameras.index(c) for c, t in self.topics.items()}
        pending, next_frame = {}, 0
        times = self.frames["time_s"].to_numpy()
        try:
            for conn, _, raw in reader.messages(self._connections(reader)):
                msg = reader.deserialize(raw, conn.msgtype)
                k, s = cam_of[conn.topic], _stamp(msg)
                frame = self._frame_of[(k, s)]
                shape = None if self.sizes is None else (int(self.sizes[k][1]), int(self.sizes[k][0]))
                compressed = conn.msgtype.endswith("CompressedImage")
                img = BagImage(str(self.bag), conn.topic, s, compressed,
                               str(msg.format if compressed else msg.encoding),
                               0 if compressed else int(msg.width), 0 if compressed else int(msg.height),
                               0 if compressed else int(msg.step), bool(getattr(msg, "is_bigendian", 0)),
                               bytes(msg.data))
                pending.setdefault(frame, {})[k] = (str(self.bag), img, shape)
                while next_frame in pending and len(pending[next_frame]) == self._expected[next_frame]:
                    yield next_frame, float(times[next_frame]), pending.pop(next_frame)
                    next_frame += 1
        finally:
            reader.close()
