"""Peak memory of spot extraction from a ROS bag against the bag's size: the bag is streamed one message at a
time, so a bag of four times the frames needs no more memory.

    python benchmarks/bench_bag_memory.py [--frames 10]

Writes a rendered static session of FRAMES and of 4 x FRAMES frames as ROS 2 mcap bags, then runs
``rigval detect`` on each in a fresh process (one worker) and prints each process's peak resident memory (from
``resource.getrusage`` of the child) beside the bag's size.
"""

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


WRAPPER = ("import resource, subprocess, sys; r = subprocess.run(sys.argv[1:], capture_output=True); "
           "print(r.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")


def peak_mb(args) -> float:
    """Peak resident memory (MB) of one ``rigval`` command, measured by a fresh parent process of its own."""
    r = subprocess.run([sys.executable, "-c", WRAPPER, sys.executable, "-m", "rigval", *map(str, args)],
                       capture_output=True, text=True, check=True)
    code, kb = r.stdout.split()
    if code != "0":
        raise SystemExit(f"rigval {' '.join(map(str, args))} failed with exit {code}")
    return int(kb) / 1024.0


def main():
    from bag_sessions import bag_session
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=10)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rows = []
        for n in (a.frames, 4 * a.frames):
            png = tmp / f"png{n}"
            subprocess.run([sys.executable, "-m", "rigval", "simulate", str(png), "--frames", str(n), "--render",
                            str(n), "--unlabelled"], check=True, capture_output=True)
            (png / "detections.csv").unlink()
            bag = bag_session(png, tmp / f"bag{n}", "mcap")
            size = sum(p.stat().st_size for p in (bag / "capture").rglob("*") if p.is_file()) / 1e6
            rows.append((n, size, peak_mb(["detect", bag, "--workers", "1"])))
        for n, size, mb in rows:
            print(f"{n:4d} frames, bag {size:7.1f} MB: peak {mb:6.1f} MB")
        print(f"peak memory ratio {rows[1][2] / rows[0][2]:.2f} x for {rows[1][1] / rows[0][1]:.2f} x the bag")


if __name__ == "__main__":
    main()
