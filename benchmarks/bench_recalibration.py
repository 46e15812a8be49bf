"""Time of a recalibration: 4 cameras, 10 still stations x 20 frames, one camera turned 0.05 deg.

    python benchmarks/bench_recalibration.py [--repeat N] [--json]

Timed apart, each the median of ``--repeat`` runs: averaging the spots per station, the camera check
(which cameras moved), the adjustment that recalibrates the moved one (control field known, no snooping),
and the whole recalibration as ``rigval recalibrate`` runs it (check, control field observed, data snooping)
with and without the moved camera's intrinsics (focal length, principal point, distortion); the baseline, measured in the same
run, is resecting the 10 stations once with the rig as calibrated (what any protocol does first). The
machine is shared: read the ratios.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np


def capture():
    from rigval.protocols.distance import station_poses
    from rigval.simulate.capture import CaptureConfig, simulate_static
    poses = station_poses(5, 900.0, 1200.0, 7)                   # 10 stations
    cfg = CaptureConfig(n_frames=20, pixel_sigma_px=0.3, seed=5, extrinsic_error={"cam1": [0.05, 0, 0, 0, 0, 0]})
    session = simulate_static(poses=poses, cfg=cfg)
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
    args = ap.parse_args()
    from rigval.estimator.extrinsics import adjust_extrinsics, resect_stations, station_observations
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
    out = {"stations": len(stations), "frames_per_station": 20, "cameras": rig.n_cameras, "moved": check.moved,
           "baseline_resect_10_stations_s": t_base, "average_spots_s": t_obs, "camera_check_s": t_check,
           "recalibration_adjustment_s": t_adjust, "recalibration_s": t_whole,
           "recalibration_with_intrinsics_s": t_intr,
           "ratios_to_baseline": {"average_spots": t_obs / t_base, "camera_check": t_check / t_base,
                                  "recalibration_adjustment": t_adjust / t_base,
                                  "recalibration": t_whole / t_base,
                                  "recalibration_with_intrinsics": t_intr / t_base}}
    if args.json:
        print(json.dumps(out))
        return
    print(f"4 cameras, {len(stations)} stations x 20 frames (moved: {', '.join(check.moved) or 'none'})")
    print(f"  baseline: resect the 10 stations once   {t_base * 1e3:8.1f} ms")
    for name, t in (("average the spots per station", t_obs), ("camera check (which moved)", t_check),
                    ("recalibration adjustment", t_adjust), ("rigval recalibrate (library)", t_whole),
                    ("the same with cam1's intrinsics", t_intr)):
        print(f"  {name:38s} {t * 1e3:8.1f} ms   {t / t_base:6.1f} x baseline")


if __name__ == "__main__":
    main()
