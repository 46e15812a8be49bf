"""Speed of the core estimator, each figure beside a baseline measured in the same run.

    python benchmarks/bench_core.py [--repeat N] [--json]

Spot extraction on 4 frames of 2448 x 2048 px with about 15 spots each (the default
scenario's frames), against one plain read of the same frames (``numpy.max``) and
``cv2.SimpleBlobDetector``; ROI mode on windows around the known positions;
resection from a prior pose with covariance (4 cameras, ~60 points) against
``cv2.solvePnP`` (SQPnP) summed over the 4 cameras; resection from priors 1 deg and 20 mm off
against PoseLib's ``refine_generalized_absolute_pose`` from the same priors (``pip install -e ".[bench]"``;
its ``Camera`` objects, the fastest call; the goals of #43: robust default <= 1.0 x, ``loss='linear'`` <= 0.8 x),
on the simulator's scene and on frames of the tests' independent lab (3 cameras, 12 or more LEDs a frame,
some cameras with few). Times are the median of ``--repeat`` runs; the machine is shared, so read the
ratios rather than the times.
"""

from __future__ import annotations

import argparse
import json
import timeit

import cv2
import numpy as np

from rigval.estimator.pose.resection import resect
from rigval.estimator.image.spots import SpotConfig, blob_detector_centres, extract_spots, extract_spots_roi
from rigval.geometry import invert_transform, perturb_pose
from rigval.simulate.render import RenderConfig, render_frame
from rigval.simulate.scene import SceneConfig, default_pose, make_scene, visible_leds

import poselib_baseline

#: #43's goals against PoseLib's refinement from the same priors
GOAL_ROBUST, GOAL_LINEAR = 1.0, 0.8


def median_time(fn, repeat, number=1):
    return float(np.median(timeit.repeat(fn, repeat=repeat, number=number))) / number


def frames_and_spots(seed=0, n_frames=4, n_spots=15):
    cfg = RenderConfig()
    rng = np.random.default_rng(seed)
    frames, centres = [], []
    for _ in range(n_frames):
        c = np.stack([rng.uniform(30, 2418, n_spots), rng.uniform(30, 2018, n_spots)], 1)
        frames.append(render_frame((2048, 2448), c, np.full(n_spots, cfg.spot_peak_dn), cfg, rng))
        centres.append(c)
    return frames, centres


def far_priors(T, rng):
    """A prior 1 deg and 20 mm off ``T_world_rig``, in a random direction."""
    axis, shift = rng.normal(size=3), rng.normal(size=3)
    return perturb_pose(T, np.r_[np.radians(1.0) * axis / np.linalg.norm(axis), 20.0 * shift / np.linalg.norm(shift)])


def simulated_frames(T, cam, X, uv, n_frames=40):
    """The simulator's scene at one pose: ``n_frames`` of 0.1 px noise, each with its own far prior."""
    rng = np.random.default_rng(3)
    frames = []
    for _ in range(n_frames):
        prior = far_priors(T, rng)
        frames.append((cam, uv + rng.normal(0, 0.1, uv.shape), X, prior))
    return frames


def lab_frames(n_frames=40, min_points=12):
    """The tests' independent lab (``tests/independent_lab.py``: three cameras of different lenses, LEDs on
    the walls and columns of a hall, projection by ``cv2.projectPoints`` alone): frames at random poses in
    the hall with at least ``min_points`` LEDs seen, 0.1 px noise, each with its far prior; and the rig."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import independent_lab as lab
    cams = lab.lab_rig()
    ids, xyz, normals = lab.lab_field()
    rig, _ = lab.as_rigval(cams, ids, xyz)
    rng = np.random.default_rng(7)
    frames = []
    while len(frames) < n_frames:
        T = lab.random_rig_pose(rng)
        seen = lab.observe(cams, xyz, normals, T)
        cam = np.concatenate([np.full(len(leds), k) for k, leds, _ in seen])
        if cam.size < min_points:
            continue
        X = xyz[np.concatenate([leds for _, leds, _ in seen])]
        uv = np.vstack([uv for _, _, uv in seen])
        frames.append((cam, uv + rng.normal(0, 0.1, uv.shape), X, far_priors(T, rng)))
    return rig, frames


def against_poselib(rig, frames, repeat):
    """Per-frame time of our resection (robust and linear) and of PoseLib's refinement (its fastest call),
    from the same far priors; the points per frame and per camera."""
    def ours(loss):
        return [resect(rig, cam, uv, X, prior, sigma_px=0.1, loss=loss) for cam, uv, X, prior in frames]

    n = len(frames)
    per_camera = np.array([np.bincount(cam, minlength=rig.n_cameras) for cam, *_ in frames])
    points = per_camera.sum(axis=1)
    out = {"frames": n, "cameras": rig.n_cameras, "points": [int(points.min()), int(points.max())],
           "points_per_camera": [int(per_camera.min()), int(per_camera.max())],
           "robust_us": median_time(lambda: ours("robust"), repeat) / n * 1e6,
           "linear_us": median_time(lambda: ours("linear"), repeat) / n * 1e6}
    if not poselib_baseline.available():
        out["poselib"] = poselib_baseline.NOT_INSTALLED
        return out
    import poselib
    ext, cams = poselib_baseline.rig_arguments(rig)
    inputs = [(*poselib_baseline.points_per_camera(rig, cam, uv, X), poselib_baseline.pose(invert_transform(prior)))
              for cam, uv, X, prior in frames]

    def theirs():
        return [poselib.refine_generalized_absolute_pose(p2, p3, start, ext, cams, {})[0] for p2, p3, start in inputs]
    out["poselib_us"] = median_time(theirs, repeat) / n * 1e6
    diff = [np.linalg.norm(invert_transform(r.T_world_rig)[:3, 3] - p.t) for r, p in zip(ours("linear"), theirs())]
    out.update({"poselib_max_difference_mm": float(np.max(diff)), "robust_over_poselib": out["robust_us"] /
                out["poselib_us"], "linear_over_poselib": out["linear_us"] / out["poselib_us"]})
    return out


def print_against_poselib(title, f):
    points, per_camera = f["points"], f["points_per_camera"]
    print(f"{title}: {f['frames']} frames of {points[0]}-{points[1]} points in {f['cameras']} cameras "
          f"({per_camera[0]}-{per_camera[1]} per camera), priors 1 deg and 20 mm off")
    print(f"  rigval resect, robust       {f['robust_us']:8.1f} us")
    print(f"  rigval resect, linear       {f['linear_us']:8.1f} us")
    if "poselib_us" in f:
        print(f"  poselib refine_generalized  {f['poselib_us']:8.1f} us   (baseline, Camera objects; linear fits agree "
              f"to {f['poselib_max_difference_mm']:.1e} mm)")
        print(f"  robust / PoseLib {f['robust_over_poselib']:5.2f} x (goal <= {GOAL_ROBUST} x), "
              f"linear / PoseLib {f['linear_over_poselib']:5.2f} x (goal <= {GOAL_LINEAR} x)")
    else:
        print(f"  PoseLib: {f['poselib']}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    out = {}

    frames, centres = frames_and_spots()
    predicted = [c + np.random.default_rng(1).uniform(-1.5, 1.5, c.shape) for c in centres]
    t_read = median_time(lambda: [np.max(f) for f in frames], args.repeat)
    t_full = median_time(lambda: [extract_spots(f) for f in frames], args.repeat)
    t_blob = median_time(lambda: [blob_detector_centres(f) for f in frames], max(3, args.repeat // 3))
    t_roi = median_time(lambda: [extract_spots_roi(f, p) for f, p in zip(frames, predicted)], args.repeat,
                        number=20)
    no_fit = SpotConfig(fit=False)
    t_roi_moments = median_time(lambda: [extract_spots_roi(f, p, cfg=no_fit) for f, p in zip(frames, predicted)],
                                args.repeat, number=20)
    n_spots = sum(len(c) for c in centres)
    out["spots"] = {
        "frames": 4, "spots_per_frame": 15,
        "numpy_max_ms": t_read * 1e3, "full_frame_ms": t_full * 1e3, "blob_detector_ms": t_blob * 1e3,
        "roi_ms": t_roi * 1e3, "roi_moments_only_ms": t_roi_moments * 1e3,
        "fit_us_per_spot": (t_roi - t_roi_moments) / n_spots * 1e6,
        "full_frame_over_read": t_full / t_read, "blob_over_read": t_blob / t_read,
        "blob_over_full_frame": t_blob / t_full,
    }

    scene = make_scene(SceneConfig())
    T = default_pose()
    cam, led, uv = visible_leds(scene, T)
    X = scene.control_field.xyz[led]
    rng = np.random.default_rng(2)
    noisy = uv + rng.normal(0, 0.1, uv.shape)
    prior = perturb_pose(T, np.r_[np.radians([0.05, -0.05, 0.05]), [1.0, -1.0, 1.0]])
    t_res = median_time(lambda: resect(scene.rig, cam, noisy, X, prior, sigma_px=0.1), args.repeat, number=20)
    t_lin = median_time(lambda: resect(scene.rig, cam, noisy, X, prior, sigma_px=0.1, loss="linear"), args.repeat,
                        number=20)
    t_nosig = median_time(lambda: resect(scene.rig, cam, noisy, X, prior), args.repeat, number=20)
    t_nosig_lin = median_time(lambda: resect(scene.rig, cam, noisy, X, prior, loss="linear"), args.repeat,
                              number=20)
    sel = [cam == k for k in range(scene.rig.n_cameras)]
    Ks = [c.K for c in scene.rig.cameras]
    Ds = [c.dist8 for c in scene.rig.cameras]
    t_pnp = median_time(lambda: [cv2.solvePnP(X[s], noisy[s], K, D, flags=cv2.SOLVEPNP_SQPNP)
                                 for s, K, D in zip(sel, Ks, Ds)], args.repeat, number=20)
    res = resect(scene.rig, cam, noisy, X, prior, sigma_px=0.1)
    out["resection"] = {"points": int(len(cam)), "cameras": scene.rig.n_cameras, "iterations": res.iterations,
                        "resect_ms": t_res * 1e3, "sqpnp_4_cameras_ms": t_pnp * 1e3,
                        "resect_over_sqpnp": t_res / t_pnp, "linear_ms": t_lin * 1e3,
                        "robust_over_linear": t_res / t_lin, "robust_over_linear_unit_weights": t_nosig / t_nosig_lin}

    out["resection_far_prior"] = against_poselib(scene.rig, simulated_frames(T, cam, X, uv), args.repeat)
    out["resection_lab"] = against_poselib(*lab_frames(), args.repeat)

    if args.json:
        print(json.dumps(out, indent=2))
        return
    s, r = out["spots"], out["resection"]
    print("spot extraction, 4 frames of 2448x2048 px, 15 spots each (median of runs)")
    print(f"  numpy.max over the frames   {s['numpy_max_ms']:8.2f} ms   (baseline)")
    print(f"  full-frame extraction       {s['full_frame_ms']:8.2f} ms   {s['full_frame_over_read']:6.1f} x read"
          f"   (goal <= 10 x)")
    print(f"  cv2.SimpleBlobDetector      {s['blob_detector_ms']:8.2f} ms   {s['blob_over_read']:6.1f} x read"
          f"   {s['blob_over_full_frame']:5.1f} x ours")
    print(f"  ROI mode, 60 windows        {s['roi_ms']:8.3f} ms   (goal <= 0.1 ms)")
    print(f"  the same without the fit    {s['roi_moments_only_ms']:8.3f} ms   PSF fit {s['fit_us_per_spot']:5.1f} us"
          f" per spot   (goal <= 20 us; photutils' centroid_2dg 3-9 ms)")
    print(f"resection from a prior with covariance, {r['points']} points, {r['cameras']} cameras, "
          f"{r['iterations']} iterations")
    print(f"  cv2.solvePnP SQPnP x 4      {r['sqpnp_4_cameras_ms']:8.3f} ms   (baseline)")
    print(f"  rigval resect               {r['resect_ms']:8.3f} ms   {r['resect_over_sqpnp']:6.2f} x SQPnP"
          f"   (goal <= 2 x)")
    print(f"  the same, loss='linear'     {r['linear_ms']:8.3f} ms   robust default {r['robust_over_linear']:5.2f} x"
          f" linear, {r['robust_over_linear_unit_weights']:5.2f} x without sigma   (goal <= 1.5 x)")
    print_against_poselib("resection, the simulator's scene", out["resection_far_prior"])
    print_against_poselib("resection, the independent lab", out["resection_lab"])

if __name__ == "__main__":
    main()
