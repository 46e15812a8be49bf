"""Start-up time of the command line, beside a bare Python interpreter started in the same run.

    python benchmarks/bench_cli.py [--repeat N] [--json]

Each command runs ``--repeat`` times in a fresh process; the medians and their ratios to
``python -c pass`` are printed (the machine is shared: read the ratios).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

COMMANDS = {"python -c pass": [sys.executable, "-c", "pass"],
            "rigval --help": [sys.executable, "-m", "rigval", "--help"],
            "rigval run --help": [sys.executable, "-m", "rigval", "run", "--help"],
            "rigval protocols": [sys.executable, "-m", "rigval", "protocols"]}
GOAL_S = 0.3


def median_start(cmd, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = {name: median_start(cmd, args.repeat) for name, cmd in COMMANDS.items()}
    base = out["python -c pass"]
    if args.json:
        print(json.dumps({"median_s": out, "ratio_to_python": {k: v / base for k, v in out.items()}}, indent=2))
        return
    print(f"command start-up, median of {args.repeat} fresh processes (goal: <= {GOAL_S} s)")
    for name, t in out.items():
        print(f"  {name:20s} {t:6.3f} s  ({t / base:5.1f} x bare Python)")


if __name__ == "__main__":
    main()
