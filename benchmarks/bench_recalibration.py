"""Time of a recalibration: 4 cameras, 10 still stations x 20 frames, one camera turned 0.05 deg.

    python benchmarks/bench_recalibration.py [--repeat N] [--json]

Timed apart, each the median of ``--repeat`` runs: averaging the spots per station, the camera check
(which cameras moved), the adjustment that recalibrates the moved one (control field known, no snooping),
and the whole recalibration as ``rigval recalibrate`` runs it (check, control field observed, data snooping)
with and without the moved camera's intrinsics (focal length, principal point, distortion); the bundle
adjustment with a camera's intrinsics and the control points observed, beside the same problem solved by
scipy.optimize.least_squares (cv2.projectPoints, a finite-difference Jacobian of stated sparsity: the peer),
and on a larger lab (40 stations, LEDs every 650 mm); the baseline, measured in the same
run, is resecting the 10 stations once with the rig as calibrated (what any protocol does first). The
machine is shared: read the ratios.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np


def capture(pairs=5, spacing_mm=None):
    from rigval.protocols.builtin.distance import station_poses
    from rigval.simulate.capture import CaptureConfig, simulate_static
    from rigval.simulate.scene import SceneConfig, make_scene
    poses = station_poses(pairs, 900.0, 1200.0, 7)               # 2 x pairs stations
    cfg = CaptureConfig(n_frames=20, pixel_sigma_px=0.3, seed=5, extrinsic_error={"cam1": [0.05, 0, 0, 0, 0, 0]})
    scene = make_scene(SceneConfig(led_spacing_mm=spacing_mm)) if spacing_mm else None
    session = simulate_static(scene=scene, poses=poses, cfg=cfg)
    import pandas as pd
    stations = pd.DataFrame({"station": [f"S{i}" for i in range(len(poses))], "first_frame": np.arange(len(poses)) * 20,
                             "last_frame": np.arange(len(poses)) * 20 + 19})
    return session, stations


def timed(fn, repeat):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-peer", action="store_true", help="skip scipy.optimize.least_squares (the peer)")
    args = ap.parse_args()
    from rigval.estimator.calibration.extrinsics import adjust_extrinsics, resect_stations, station_observations
    from rigval.metrology.camera_check import check_cameras
    session, stations = capture()
    rig, field = session.rig, session.control_field
    t_obs, obs = timed(lambda: station_observations(session.detections, rig, field, stations), args.repeat)
    t_base, T0 = timed(lambda: resect_stations(rig, field, obs), args.repeat)
    t_check, check = timed(lambda: check_cameras(rig, field, obs, T0), args.repeat)
    free = [rig.index(c) for c in check.moved]
    t_adjust, _ = timed(lambda: adjust_extrinsics(rig, field, obs, T0, free), args.repeat)
    from rigval.metrology.recalibration import recalibrate

    def whole(intrinsics):
        return recalibrate(rig, field, session.detections, stations, intrinsics=intrinsics, calibration_id="new",
                           method="bench", date="2027-01-01")
    t_whole, _ = timed(lambda: whole(None), args.repeat)
    t_intr, _ = timed(lambda: whole({"cam1": ("focal", "principal_point", "distortion")}), args.repeat)
    from rigval.estimator.calibration.extrinsics import adjust_calibration
    intrinsics = {2: ("focal", "principal_point")}
    t_bundle, _ = timed(lambda: adjust_calibration(rig, field, obs, T0, free, intrinsics, field_observed=True),
                        args.repeat)
    t_peer = np.nan
    if not args.no_peer:       # the same problem by scipy.optimize.least_squares, cv2 and a sparse FD Jacobian
        import sys
        from pathlib import Path
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from opencv_stations import scipy_adjustment
        t_peer, _ = timed(lambda: scipy_adjustment(rig, field, obs, T0, free, intrinsic_camera=2), 1)
    # a larger lab: 40 stations, a field of LEDs every 650 mm
    big, big_stations = capture(pairs=20, spacing_mm=650.0)
    big_obs = station_observations(big.detections, big.rig, big.control_field, big_stations)
    big_T0 = resect_stations(big.rig, big.control_field, big_obs)
    t_big, _ = timed(lambda: adjust_calibration(big.rig, big.control_field, big_obs, big_T0, free, intrinsics,
                                                field_observed=True), max(1, args.repeat // 2))
    out = {"stations": len(stations), "frames_per_station": 20, "cameras": rig.n_cameras, "moved": check.moved,
           "baseline_resect_10_stations_s": t_base, "average_spots_s": t_obs, "camera_check_s": t_check,
           "recalibration_adjustment_s": t_adjust, "recalibration_s": t_whole,
           "recalibration_with_intrinsics_s": t_intr, "bundle_adjustment_s": t_bundle,
           "scipy_least_squares_s": t_peer, "large_lab": {"stations": len(big_stations), "leds": len(big.control_field),
                                                         "spot_centres": int(len(big_obs.uv)),
                                                         "bundle_adjustment_s": t_big},
           "ratios_to_baseline": {"average_spots": t_obs / t_base, "camera_check": t_check / t_base,
                                  "recalibration_adjustment": t_adjust / t_base,
                                  "recalibration": t_whole / t_base,
                                  "recalibration_with_intrinsics": t_intr / t_base},
           "bundle_adjustment_over_scipy": t_bundle / t_peer}
    if args.json:
        print(json.dumps(out))
        return
    print(f"4 cameras, {len(stations)} stations x 20 frames (moved: {', '.join(check.moved) or 'none'})")
    print(f"  baseline: resect the 10 stations once   {t_base * 1e3:8.1f} ms")
    for name, t in (("average the spots per station", t_obs), ("camera check (which moved)", t_check),
                    ("recalibration adjustment", t_adjust), ("rigval recalibrate (library)", t_whole),
                    ("the same with cam1's intrinsics", t_intr)):
        print(f"  {name:38s} {t * 1e3:8.1f} ms   {t / t_base:6.1f} x baseline")
    print(f"bundle adjustment (cam1 extrinsics, cam2 fx fy cx cy, {len(field)} control points observed):")
    print(f"  rigval adjust_calibration              {t_bundle * 1e3:8.1f} ms")
    if np.isfinite(t_peer):
        print(f"  scipy least_squares (cv2, sparse FD)   {t_peer * 1e3:8.1f} ms   rigval at {t_bundle / t_peer:.3f} x")
    print(f"  larger lab: {len(big_stations)} stations, {len(big.control_field)} LEDs, {len(big_obs.uv)} spot centres: "
          f"{t_big * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
