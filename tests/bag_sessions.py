"""An image session's PNG files written into ROS bags by rosbags' own writers (ROS 1 with CompressedImage PNG,
ROS 2 with raw Image in sqlite3 or mcap storage), with session.yaml naming the bag: the same images a lab would
record with ROS, for the bag reader's tests."""

import shutil
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import yaml

T0_NS = 1_735_000_000_000_000_000          # the recording's first stamp (2024-12-24), as a ROS clock gives


def bag_session(png_session: Path, out: Path, kind: str, skew_ns: int = 150_000, drop=(), encoding=None) -> Path:
    """A copy of ``png_session`` whose images are in a bag of ``kind`` ('ros1', 'sqlite3' or 'mcap') instead of
    images/ and frames.csv. Camera ``k``'s stamps are ``k * skew_ns`` after the frame's; ``drop`` lists
    ``(frame, camera)`` images not recorded; ``encoding`` forces a raw image's encoding name (ROS 2)."""
    from rosbags.typesys import Stores, get_typestore
    shutil.copytree(png_session, out, ignore=shutil.ignore_patterns("images", "frames.csv", "detections.csv"))
    meta = yaml.safe_load((png_session / "session.yaml").read_text())
    frames = pd.read_csv(png_session / "frames.csv")
    cams = sorted(p.name for p in (png_session / "images").iterdir() if p.is_dir())
    ros1 = kind == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    Image = store.types["sensor_msgs/msg/Image"]
    Compressed = store.types["sensor_msgs/msg/CompressedImage"]
    msgtype = "sensor_msgs/msg/CompressedImage" if ros1 else "sensor_msgs/msg/Image"
    if ros1:
        from rosbags.rosbag1 import Writer
        path = out / "capture.bag"
        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        path = out / "capture"
        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3)
    writer.open()
    conns = {c: writer.add_connection(f"/{c}/image_raw", msgtype, typestore=store) for c in cams}
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    for row in frames.itertuples():
        for k, cam in enumerate(cams):
            if (row.frame, cam) in drop:
                continue
            f = png_session / "images" / cam / f"{row.frame:06d}.png"
            stamp = T0_NS + int(round(row.time_s * 1e9)) + k * skew_ns
            header = Header(seq=row.frame, stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id=cam) \
                if ros1 else Header(stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id=cam)
            if ros1:
                msg = Compressed(header=header, format="mono16; png compressed",
                                 data=np.frombuffer(f.read_bytes(), np.uint8))
            else:
                img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
                enc = encoding or ("mono16" if img.dtype == np.uint16 else "mono8")
                msg = Image(header=header, height=img.shape[0], width=img.shape[1], encoding=enc, is_bigendian=0,
                            step=img.shape[1] * img.itemsize, data=np.frombuffer(img.tobytes(), np.uint8))
            writer.write(conns[cam], stamp + 5_000_000, serialize(msg, msgtype))   # received 5 ms later
    writer.close()
    meta["images"] = {"bag": path.name, "topics": {c: f"/{c}/image_raw" for c in cams}}
    (out / "session.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return out
