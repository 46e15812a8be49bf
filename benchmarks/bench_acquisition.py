"""Time to the first pose of a station: acquisition from the control field alone, beside a prior.

    python benchmarks/bench_acquisition.py [--stations N] [--json]

Each station is one frame of unlabelled spots of the bundled synthetic scene at a random pose (any
heading, up to 15 degrees of tilt, anywhere within 2 m of the default position). Timed per station:
the tracker's first frame with no prior (P3P hypotheses over LED triples, verified; see
``rigval.estimator.tracking.acquisition``), and the baseline, the same frame acquired from a prior pose 2 deg
and 50 mm off (the widening-gate search). Both run in this process one after the other on the same
frames; the machine is shared, so read the ratio. Also counted: stations identified and wrong labels
(the simulator's ground truth), with no prior and with it.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from rigval.estimator.tracking.acquisition import AcquisitionConfig, field_index
from rigval.estimator.tracking.tracker import STATUS_LOST, STATUSES, FrameInput, Tracker
from rigval.geometry.transforms import perturb_pose, rotvec_to_matrix
from rigval.simulate.capture import CaptureConfig, simulate_static
from rigval.simulate.scene import default_pose, make_scene


def stations(n: int, seed: int = 5):
    rng = np.random.default_rng(seed)
    T0 = default_pose()
    poses = []
    for _ in range(n):
        T = T0.copy()
        tilt = rng.normal(0, 1, 2)
        tilt = tilt / np.linalg.norm(tilt) * np.radians(rng.uniform(0, 15))
        T[:3, :3] = rotvec_to_matrix(np.r_[0.0, 0.0, np.radians(rng.uniform(-180, 180))]) @ \
            rotvec_to_matrix(np.r_[tilt, 0.0]) @ T0[:3, :3]
        T[:3, 3] = T0[:3, 3] + rng.uniform(-2000, 2000, 3) * [1, 1, 0.25]
        poses.append(T)
    session = simulate_static(poses=np.stack(poses), cfg=CaptureConfig(n_frames=1, labelled=False, seed=seed))
    return session, np.stack(poses)


def run(n: int) -> dict:
    session, poses = stations(n)
    rig, field = session.rig, session.control_field
    truth = session.ground_truth.detections["true_led_id"].fillna("").astype(str).to_numpy()
    det = session.detections.reset_index(drop=True)
    lookup = {name: k for k, name in enumerate(rig.names)}
    field_index(field, AcquisitionConfig())                     # built once per field (and compiled)
    out = {"unaided": [], "prior": []}
    counts = {k: {"identified": 0, "wrong_labels": 0} for k in out}
    Tracker(rig, field).step(FrameInput(0, 0.0, np.zeros(0, int), np.zeros((0, 2))))
    for (frame, g), T in zip(det.groupby("frame", sort=True), poses):
        fi = FrameInput(int(frame), 0.0, g["camera"].map(lookup).to_numpy(), g[["u_px", "v_px"]].to_numpy(float))
        prior = perturb_pose(T, np.r_[np.radians([2.0, 0.0, 0.0]), 50.0, 0.0, 0.0])
        for kind, tracker in (("unaided", Tracker(rig, field)), ("prior", Tracker(rig, field, prior_pose=prior))):
            t0 = time.perf_counter()
            rec = tracker.step(fi)
            out[kind].append(time.perf_counter() - t0)
            if STATUSES[rec["status"]] != STATUS_LOST:
                rows, leds = tracker.accepted_pairs
                counts[kind]["identified"] += 1
                counts[kind]["wrong_labels"] += int(np.sum(truth[g.index.to_numpy()[rows]] != field.ids[leds]))
    med = {k: float(np.median(v)) for k, v in out.items()}
    return {"stations": n, "median_s": med, "max_s": {k: float(np.max(v)) for k, v in out.items()},
            "ratio_unaided_to_prior": med["unaided"] / med["prior"], "counts": counts}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stations", type=int, default=20)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    r = run(args.stations)
    if args.json:
        print(json.dumps(r))
        return
    print(f"{r['stations']} stations, one frame each")
    for kind in ("unaided", "prior"):
        c = r["counts"][kind]
        print(f"  {kind:8s} first pose: median {1e3 * r['median_s'][kind]:8.1f} ms, max {1e3 * r['max_s'][kind]:8.1f} ms;"
              f" identified {c['identified']}/{r['stations']}, wrong labels {c['wrong_labels']}")
    print(f"  no prior / prior: {r['ratio_unaided_to_prior']:.1f} x")


if __name__ == "__main__":
    main()
