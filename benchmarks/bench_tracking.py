"""Frames per second of the whole tracking loop, beside PoseLib's refinement alone.

    pip install -e ".[bench]"      # PoseLib, for the baseline only
    python benchmarks/bench_tracking.py [--frames N] [--repeat 3] [--json]

Our loop per frame: motion prediction, predicted image, mutual-nearest matching with
the ratio test in every camera, robust resection with covariance. The baseline:
``poselib.refine_generalized_absolute_pose`` on the same frames with the true
correspondences given and the previous true pose as its start (what a tracker built
on PoseLib would still have to add matching to). Both run in this process, one after
the other, each once untimed (our first pass loads the compiled kernels from their
cache, which would count as tracking) and then ``--repeat`` times (the median); the
machine is shared, so read the ratio.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from rigval.estimator.tracking.tracker import TrackerConfig, Tracker, frames_from_detections, group_frames
from rigval.geometry import invert_transform
from rigval.io.point_files import frame_to_poses
from rigval.simulate.capture import CaptureConfig, simulate_motion
from rigval.simulate.motion import FreeHand
from rigval.simulate.scene import default_pose

import poselib_baseline

GOAL = 1.5        # #43: the whole loop at least 1.5 x PoseLib's refinement alone


def poselib_inputs(session):
    """Per frame: points2D, points3D per camera (true correspondences) and the previous true pose."""
    rig, field = session.rig, session.control_field
    det = session.ground_truth.detections
    det = det[det["true_led_id"].fillna("") != ""]
    idx = field.indices(det["true_led_id"].to_numpy())
    truth = frame_to_poses(session.ground_truth.poses)
    frames = []
    for frame, g in det.assign(_i=np.arange(len(det))).groupby("frame"):
        p2, p3 = [], []
        for name in rig.names:
            s = g[g["camera"] == name]
            p2.append(s[["u_px", "v_px"]].to_numpy(float))
            p3.append(field.xyz[idx[s["_i"].to_numpy()]])
        frames.append((p2, p3, truth[max(int(frame) - 1, 0)]))
    return frames


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--repeat", type=int, default=3, help="timed passes of each, after one untimed (the median)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    motion = FreeHand(default_pose(), seed=2, amplitude_deg=6.0, amplitude_mm=200.0)
    session = simulate_motion(motion, args.frames / 30.0, cfg=CaptureConfig(frame_rate_hz=30.0, pixel_sigma_px=0.3))
    rig, field = session.rig, session.control_field
    frames = list(frames_from_detections(group_frames(session.detections), rig))
    for fi in frames[1:]:
        fi.led_id = None                      # only the first frame is labelled: the rest is tracked

    def ours():
        tracker = Tracker(rig, field, TrackerConfig())
        tracker.step(frames[0])
        t0 = time.perf_counter()
        for fi in frames[1:]:
            tracker.step(fi)
        return (time.perf_counter() - t0) / (len(frames) - 1), tracker

    ours()                                    # the first pass loads the compiled kernels from their cache
    runs = [ours() for _ in range(args.repeat)]
    t_ours, tracker = sorted(runs, key=lambda r: r[0])[len(runs) // 2]
    res = tracker.result()
    n_visible = float(np.mean(res.frames["n_spots"]))
    out = {"frames": len(frames), "mean_spots_per_frame": n_visible, "ours_fps": 1.0 / t_ours,
           "ours_lost_frames": res.lost_frames}

    if not poselib_baseline.available():
        out["poselib"] = poselib_baseline.NOT_INSTALLED
    else:
        import poselib
        ext, cams = poselib_baseline.rig_arguments(rig)
        inputs = poselib_inputs(session)[1:]
        starts = [poselib_baseline.pose(invert_transform(T_prev)) for _, _, T_prev in inputs]
        def theirs():
            t0 = time.perf_counter()
            for (p2, p3, _), start in zip(inputs, starts):
                poselib.refine_generalized_absolute_pose(p2, p3, start, ext, cams, {})
            return (time.perf_counter() - t0) / len(inputs)

        theirs()
        t_pl = sorted(theirs() for _ in range(args.repeat))[args.repeat // 2]
        out.update({"poselib_refine_fps": 1.0 / t_pl, "ratio_ours_over_poselib": t_pl / t_ours})

    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"tracking, {out['frames']} frames, 4 cameras, {n_visible:.0f} spots per frame")
    print(f"  rigval whole loop (prediction, matching, resection + covariance) {out['ours_fps']:8.0f} frames/s"
          f"  ({out['ours_lost_frames']} lost)")
    if "poselib_refine_fps" in out:
        print(f"  poselib.refine_generalized_absolute_pose (true matches)         "
              f"{out['poselib_refine_fps']:8.0f} frames/s")
        print(f"  ratio (ours / PoseLib refinement alone) {out['ratio_ours_over_poselib']:.2f}   (goal >= {GOAL})")
    else:
        print(f"  PoseLib: {out['poselib']}")


if __name__ == "__main__":
    main()
