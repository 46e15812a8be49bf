"""Image files to poses: throughput beside the decode-only rate, scaling with workers, memory in the length.

    python benchmarks/bench_images.py [--frames N] [--json]

A rotary-table session of ``--frames`` frames (4 cameras, 2448 x 2048 px PNG files) is rendered
once into a temporary folder. Measured in the same run:

* decode only: every file read (``cv2.imread``) in this process, frames/s;
* images to poses: each frame's files read, hashed (SHA-256, for the provenance) and decoded, and
  their spots extracted, through :func:`rigval.parallel.executor` with 1 and 2 workers, feeding the
  tracker in order, frames/s (goal: >= 0.9 x the decode-only rate per worker). Opening the session
  (rig, field, frame list, the first frame's labels) is done once, timed apart; beside each, decoding
  alone through the same executor (what the machine's cores give with that many workers);
* peak traced memory (``tracemalloc``) of the streamed extraction and tracking at 10 x and 100 x a
  base length, the frames pointing at the same files (goal: flat within 10 %).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
import tracemalloc
from pathlib import Path

import cv2
import pandas as pd

from rigval.estimator.image.detection import detect_sequence
from rigval.estimator.image.spots import SpotConfig
from rigval.estimator.tracking.tracker import FrameInput, TrackerConfig, track
from rigval.io.session import read_session, write_session
from rigval.io.images import read_frame_images
from rigval.parallel import executor, ordered_map
from rigval.simulate.capture import CaptureConfig, simulate_motion
from rigval.simulate.motion import RotaryTable
from rigval.simulate.scene import default_pose


def make_session(folder: Path, n_frames: int) -> Path:
    rate = 10.0
    motion = RotaryTable(default_pose(), omega_deg_s=20.0)
    s = simulate_motion(motion, n_frames / rate, cfg=CaptureConfig(frame_rate_hz=rate, render_frames=n_frames,
                                                                   pixel_sigma_px=0.3))
    write_session(folder, s)
    return folder


def open_session(folder: Path):
    """The session (image sequence, rig, field) and the starting pose from the first frame's labels:
    done once per run, outside the per-frame rate."""
    from rigval.estimator.pose.resection import resect
    session = read_session(folder, load_images=False, load_detections=False)
    labelled = read_session(folder, load_images=False).detections   # labels start the track (first frame)
    first = labelled[labelled["frame"] == labelled["frame"].min()]
    res = resect(session.rig, first["camera"].map({n: i for i, n in enumerate(session.rig.names)}).to_numpy(),
                 first[["u_px", "v_px"]].to_numpy(),
                 session.control_field.xyz[session.control_field.indices(first["led_id"].to_numpy())])
    return session, res.T_world_rig


def _decode_frame(where) -> int:
    return len(read_frame_images(where))


def decode_only_fps(session, workers: int) -> float:
    """Frames/s of decoding alone (no hashing, no spots), through the same executor and window."""
    tasks = [where for _, _, where in session.image_sequence.tasks()]
    with executor(workers) as (ex, _):
        t0 = time.perf_counter()
        for _ in ordered_map(ex, _decode_frame, tasks, 16):
            pass
        return len(tasks) / (time.perf_counter() - t0)


def images_to_poses(session, T_world_rig, workers: int, frames=None):
    """Every frame's images decoded and their spots extracted through the executor, tracked in order."""
    seq = session.image_sequence
    if frames is not None:
        seq.frames = frames
    with executor(workers) as (ex, _):
        stream = (FrameInput(r.frame, r.time_s, r.camera_index, r.uv) for r in detect_sequence(seq, SpotConfig(), ex))
        return track(session.rig, session.control_field, stream, TrackerConfig(), prior_pose=T_world_rig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = make_session(Path(tmp) / "session", args.frames)
        files = sorted((folder / "images").rglob("*.png"))
        t0 = time.perf_counter()
        session, start = open_session(folder)
        out["open_session_s"] = time.perf_counter() - t0
        images_to_poses(session, start, 1)                           # warm the compiled kernels
        t0 = time.perf_counter()
        for f in files:
            cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        decode_fps = args.frames / (time.perf_counter() - t0)
        out["decode_only_fps"] = decode_fps
        for workers in (1, 2):
            t0 = time.perf_counter()
            res = images_to_poses(session, start, workers)
            fps = args.frames / (time.perf_counter() - t0)
            out[f"poses_fps_{workers}_workers"] = fps
            out[f"over_decode_per_worker_{workers}"] = fps / (decode_fps * workers)
            out[f"lost_{workers}"] = int(res.lost_frames)
            out[f"decode_only_fps_{workers}_workers"] = parallel = decode_only_fps(session, workers)
            out[f"over_decode_same_workers_{workers}"] = fps / parallel
        # memory: the frames of a long sequence pointing at the same few files
        base = pd.read_csv(folder / "frames.csv")
        peaks = {}
        cameras = read_session(folder, load_images=False).rig.names   # before the links frames.csv does not list
        for scale in (10, 100):
            n = 4 * scale
            frames = pd.DataFrame({"frame": range(n), "time_s": [i / 10.0 for i in range(n)]})
            for cam in cameras:
                for i in range(len(base), n):
                    link = folder / "images" / cam / f"{i:06d}.png"
                    if not link.exists():
                        os.symlink(folder / "images" / cam / f"{i % 4:06d}.png", link)
            tracemalloc.start()
            images_to_poses(session, start, 1, frames)
            peaks[scale] = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        out["peak_mb_10x"] = peaks[10] / 1e6
        out["peak_mb_100x"] = peaks[100] / 1e6
        out["peak_100x_over_10x"] = peaks[100] / peaks[10]
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"images to poses, {args.frames} frames of 4 x 2448 x 2048 px PNG (this machine: {os.cpu_count()} cores)")
    print(f"  opening the session (once)    {out['open_session_s']:7.2f} s")
    print(f"  decode only (cv2.imread)      {out['decode_only_fps']:7.2f} frames/s   (baseline)")
    for w in (1, 2):
        print(f"  images to poses, {w} worker{'s' if w > 1 else ' '}   {out[f'poses_fps_{w}_workers']:7.2f} frames/s"
              f"   {out[f'over_decode_per_worker_{w}']:5.2f} x decode per worker   (goal >= 0.9)")
        print(f"    decode only, {w} worker{'s' if w > 1 else ' '}      {out[f'decode_only_fps_{w}_workers']:7.2f} frames/s"
              f"   images to poses {out[f'over_decode_same_workers_{w}']:5.2f} x it")
    print(f"  peak traced memory: {out['peak_mb_10x']:.1f} MB at 40 frames, {out['peak_mb_100x']:.1f} MB at 400 "
          f"({out['peak_100x_over_10x']:.2f} x; goal flat within 10 %)")


if __name__ == "__main__":
    main()
