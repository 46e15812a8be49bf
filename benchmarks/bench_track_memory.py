"""Peak memory of ``rigval track`` on a long synthetic session, with its ground truth beside it and without.

    python benchmarks/bench_track_memory.py [--frames 14500] [--json]

A moving session of ``--frames`` frames (about 69 spots each: 14 500 frames is a million detection rows)
is simulated once; ``rigval track`` then runs in a fresh process on it with the ground truth's detections
(the true LED of every spot, streamed row-aligned beside the detection file), on a copy without them, and
on a tenth of the frames. Each peak resident set size is the process's own (``ru_maxrss``). The goal: the
memory flat, i.e. the ground truth costs nothing (ratio 1.0) and ten times the frames cost nothing either.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

PEAK = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, capture_output=True); "
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")


def peak_mb(*args) -> float:
    out = subprocess.run([sys.executable, "-c", PEAK, sys.executable, "-m", "rigval", *map(str, args)],
                         check=True, capture_output=True, text=True).stdout
    return int(out.split()[-1]) / 1024.0


def simulate(folder: Path, frames: int):
    subprocess.run([sys.executable, "-m", "rigval", "simulate", str(folder), "--motion", "free_hand", "--frames",
                    str(frames), "--rate", "100", "--unlabelled"], check=True, capture_output=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=14500)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        simulate(tmp / "long", args.frames)
        simulate(tmp / "short", args.frames // 10)
        rows = sum(1 for _ in open(tmp / "long" / "detections.csv")) - 1
        shutil.copytree(tmp / "long", tmp / "no_truth")
        (tmp / "no_truth" / "ground_truth" / "detections.csv").unlink()
        out = {"rows": rows, "frames": args.frames,
               "with_truth_mb": peak_mb("track", tmp / "long", "--out", tmp / "a.csv"),
               "without_truth_mb": peak_mb("track", tmp / "no_truth", "--out", tmp / "b.csv"),
               "tenth_with_truth_mb": peak_mb("track", tmp / "short", "--out", tmp / "c.csv")}
    out["truth_ratio"] = out["with_truth_mb"] / out["without_truth_mb"]
    out["length_ratio"] = out["with_truth_mb"] / out["tenth_with_truth_mb"]
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"rigval track, {out['rows']} detection rows ({out['frames']} frames), peak resident memory:")
    print(f"  with the ground truth beside it  {out['with_truth_mb']:7.0f} MB")
    print(f"  without it                       {out['without_truth_mb']:7.0f} MB   "
          f"(with / without: {out['truth_ratio']:.2f}, goal 1.0)")
    print(f"  a tenth of the frames, with it   {out['tenth_with_truth_mb']:7.0f} MB   "
          f"(10 x the frames: {out['length_ratio']:.2f} x the memory, goal 1.0)")


if __name__ == "__main__":
    main()
