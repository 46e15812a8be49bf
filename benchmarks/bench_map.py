"""The work-volume map (``rigval map``'s computation): a 20 x 20 x 5 grid with 8 orientations (16 000 poses).

    python benchmarks/bench_map.py [--workers 2] [--repeat 3]

Times :func:`rigval.metrology.work_volume.map_work_volume` on the synthetic scene's rig and field (every source:
image noise, control points, each camera's extrinsics and intrinsics), median of ``--repeat`` runs after an
untimed one, with ``--workers`` processes (goal: 10 s on 2 cores). Baseline in the same run: the resection's own
Cramér-Rao bound (``cramer_rao_std``, image noise only) computed pose by pose in Python over a sample of the same
poses, scaled to all of them.
"""

import argparse
import os
import statistics
import time

import numpy as np


def main():
    from rigval.estimator.pose.pose_covariance import cramer_rao_std
    from rigval.metrology.error_sources import error_sources
    from rigval.metrology.work_volume import central_volume, grid_poses, map_work_volume
    from rigval.parallel import executor
    from rigval.protocols import load_spec
    from rigval.simulate.scene import make_scene, visible_leds
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    scene = make_scene()
    rig, field = scene.rig, scene.control_field
    sources = error_sources(rig, load_spec("error_simulation").parameters, np.zeros(len(field), int),
                            control_sigma_mm=field.sigma)
    volume = central_volume(field.xyz, (20, 20, 5))
    seen = dict(normals=scene.led_normals, max_view_angle_deg=scene.config.led_max_view_angle_deg,
                max_range_mm=scene.config.max_range_mm)
    times = []
    with executor(a.workers) as (ex, info):
        for i in range(a.repeat + 1):
            t = time.perf_counter()
            result = map_work_volume(rig, field, volume, sources, 8, executor=ex, **seen)
            if i:
                times.append(time.perf_counter() - t)
    T, _, _ = grid_poses(volume, 8)
    sample = T[:: len(T) // 400]
    t = time.perf_counter()
    for pose in sample:
        cam, led, _ = visible_leds(scene, pose)
        cramer_rao_std(rig, cam, field.xyz[led], pose, 1.2)
    per_pose = (time.perf_counter() - t) / len(sample)
    median = statistics.median(times)
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}; executor {info.kind} x {info.workers}")
    print(f"map of {len(result.poses)} poses, all sources: median {median:.2f} s over {a.repeat} runs "
          f"({', '.join(f'{x:.2f}' for x in times)}), goal 10 s: {median / 10:.2f} x the goal")
    print(f"baseline: the Cramér-Rao bound pose by pose (image noise only), {per_pose * 1e3:.2f} ms a pose, "
          f"{per_pose * len(T):.1f} s for the grid; the map is {median / (per_pose * len(T)):.2f} x that")


if __name__ == "__main__":
    main()
