"""Static repeatability on rendered images: the spot centre estimators side by side.

    python benchmarks/bench_spot_precision.py [--frames N] [--peak-dn DN] [--json]

A still rig (the default scene, 4 cameras of 2448 x 2048 px) is rendered ``--frames`` times with
the spots at their true projections (no detection jitter), so the pose scatter is the spot
extraction's alone. Each frame's spots are extracted from the images, labelled by their nearest
true projection (within 1 px), and resected; the repeatability is the sample std (n - 1) of each
degree of freedom over the frames (``rigval.metrology.statistics.repeatability_table``).
``--peak-dn`` sets the spots' mean peak (the simulator's default, 160 DN over a noise of about 2 DN,
is bright: there moment centroids are nearly efficient). Beside each other, in the same run, on
the same images:

* moment centroids (``SpotConfig(fit=False)``: the estimator before the PSF fit);
* the PSF fit with the background noise measured from the images (no sensor model);
* the PSF fit with the renderer's sensor model (gain, read noise, bit depth) stated, and each
  spot's stated uncertainty weighing the resection (``spot_weights``).
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from rigval.estimator.pose.frames import resect_frames
from rigval.estimator.image.spots import SpotConfig, extract_spots
from rigval.metrology.statistics import repeatability_table
from rigval.simulate.capture import CaptureConfig, simulate_static
from rigval.simulate.render import RenderConfig

DOF = ["rx_deg", "ry_deg", "rz_deg", "x_mm", "y_mm", "z_mm"]


def labelled_detections(session, cfg: SpotConfig) -> pd.DataFrame:
    """Spots of every rendered image, labelled by the nearest true projection within 1 px."""
    rows = []
    det = session.detections
    for (frame, cam), image in sorted(session.images.items()):
        truth = det[(det["frame"] == frame) & (det["camera"] == cam)]
        s = extract_spots(image, cfg)
        s = s.select(s.accepted)
        if len(s) == 0 or truth.empty:
            continue
        d, i = cKDTree(truth[["u_px", "v_px"]].to_numpy()).query(s.uv)
        ok = d < 1.0
        rows.append(pd.DataFrame({"frame": frame, "time_s": float(truth["time_s"].iloc[0]), "camera": cam,
                                  "u_px": s.uv[ok, 0], "v_px": s.uv[ok, 1],
                                  "sigma_u_px": s.uv_sigma[ok, 0], "sigma_v_px": s.uv_sigma[ok, 1],
                                  "led_id": truth["led_id"].to_numpy()[i[ok]]}))
    return pd.concat(rows, ignore_index=True).sort_values(["frame", "camera"], kind="stable")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--peak-dn", type=float, default=RenderConfig().spot_peak_dn)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    render = RenderConfig(spot_peak_dn=args.peak_dn)
    session = simulate_static(cfg=CaptureConfig(n_frames=args.frames, render_frames=args.frames, pixel_sigma_px=0.0),
                              render=render)
    sensor = SpotConfig(gain_e_per_dn=render.gain_e_per_dn, read_noise_dn=render.read_noise_dn,
                        bit_depth=render.bit_depth)
    variants = {"moment centroid": (SpotConfig(fit=False), False),
                "PSF fit, noise measured": (SpotConfig(), False),
                "PSF fit, sensor model, spot weights": (sensor, True)}
    out = {}
    for name, (cfg, weights) in variants.items():
        det = labelled_detections(session, cfg)
        poses = resect_frames(session.rig, session.control_field, det, spot_weights=weights)
        table = repeatability_table(poses).set_index("dof")
        out[name] = {"frames": int(table["n"].iloc[0]), **{dof: float(table.loc[dof, "std"]) for dof in DOF}}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    base = out["moment centroid"]
    print(f"static repeatability on rendered images, {args.frames} frames, 4 x 2448 x 2048 px, spot peak "
          f"{args.peak_dn:g} DN (sample std, n - 1, deg and mm; ratio to moment centroids, +-{100 / np.sqrt(2 * (args.frames - 1)):.0f} % "
          f"sampling error)")
    print(f"  {'':38s}" + "".join(f"{d:>16s}" for d in DOF))
    for name, r in out.items():
        print(f"  {name:38s}" + "".join(f"{r[d]:9.5f} {r[d] / base[d]:5.2f}x" for d in DOF))


if __name__ == "__main__":
    main()
