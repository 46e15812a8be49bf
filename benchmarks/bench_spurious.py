"""``rigval track`` on a session of spurious spots alone (random positions, no LED layout): it must end in a
bounded time (goal: 60 s), its searches without a prior bounded (TrackerConfig.max_unaided_without_pose).

    python benchmarks/bench_spurious.py [--frames 300] [--spots 18]

Writes the bundled sample session's rig and field with FRAMES frames of SPOTS random spots per camera (numpy),
and beside it, as the baseline in the same run, FRAMES frames of the sample session's own detections (the rig
standing still, identified in its first frame), and times ``rigval track`` on each in a fresh process.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import yaml


def _session(src: Path, dst: Path, det: pd.DataFrame):
    dst.mkdir()
    for name in ("rig.yaml", "control_field.csv"):
        shutil.copy(src / name, dst / name)
    meta = yaml.safe_load((src / "session.yaml").read_text())
    meta["files"] = {"rig": "rig.yaml", "control_field": "control_field.csv", "detections": "detections.csv"}
    meta.pop("synthetic", None)
    (dst / "session.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    det.to_csv(dst / "detections.csv", index=False)


def _timed(folder: Path) -> tuple[float, str]:
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "rigval", "track", str(folder)], capture_output=True, text=True)
    return time.perf_counter() - t, f"exit {r.returncode}: {r.stdout.strip()}"


def main():
    from rigval.io.rig_file import read_rig
    from rigval.resources import sample_session_dir
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--spots", type=int, default=18)
    a = ap.parse_args()
    src = sample_session_dir()
    rig = read_rig(src / "rig.yaml")
    real = pd.read_csv(src / "detections.csv").drop(columns=["led_id"])
    rng = np.random.default_rng(0)
    rows = []
    for f in range(a.frames):
        for k, cam in enumerate(rig.cameras):
            uv = rng.uniform(0, 1, (a.spots, 2)) * [cam.width - 1, cam.height - 1]
            rows.append(pd.DataFrame({"frame": f, "time_s": f / 30.0, "camera": cam.name, "u_px": uv[:, 0],
                                      "v_px": uv[:, 1]}))
    spurious = pd.concat(rows, ignore_index=True)
    reps = -(-a.frames // real["frame"].nunique())
    still = pd.concat([real.assign(frame=real["frame"] + i * real["frame"].nunique()) for i in range(reps)])
    still = still[still["frame"] < a.frames].assign(time_s=lambda d: d["frame"] / 30.0)
    with tempfile.TemporaryDirectory() as tmp:
        _session(src, Path(tmp) / "spurious", spurious)
        _session(src, Path(tmp) / "still", still)
        t_spur, said_spur = _timed(Path(tmp) / "spurious")
        t_still, said_still = _timed(Path(tmp) / "still")
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    print(f"spurious spots alone, {a.frames} frames x {rig.n_cameras} cameras x {a.spots} spots: {t_spur:.1f} s "
          f"(goal 60 s: {t_spur / 60:.2f} x); {said_spur}")
    print(f"baseline, the still rig's own detections, {a.frames} frames: {t_still:.1f} s; {said_still}")
    print(f"ratio {t_spur / t_still:.2f} x")


if __name__ == "__main__":
    main()
