"""Time of the main job, ``rigval acceptance`` on the bundled scenarios, whole and by phase.

    python benchmarks/bench_acceptance.py [--repeat N] [--json]

* **Whole run**, as a user meets it: ``python -m rigval acceptance`` in a fresh process, ``--repeat`` times
  a pair: first with an empty compile cache (the kernels compile, as on a new machine), then with that
  cache filled; the medians, goals 30 s and 20 s, and the first run against the warm one, goal 1.5 x
  (the median of the pairs' ratios and their range: pairs run minutes apart see the same load).
* **Phases**, in one process with one worker (so that all the work is timed here): every function of
  ``rigval.simulate`` counts as *simulation*, of ``rigval.estimator`` as *estimation*, of
  ``rigval.metrology`` as *statistics*, of ``rigval.report`` as *report* (HTML, figures, PDF); a function
  called from another phase's counts for its own (exclusive times); the rest (protocol code, files,
  hashing) is *other*.
* **Baseline** measured in the same run: a fresh ``python -c pass`` and a fixed NumPy workload (200
  solves of a 300 x 300 system), so that runs on a loaded or another machine can be compared by ratio.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import importlib
import json
import os
import pkgutil
import statistics
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

GOAL_WARM_S, GOAL_COLD_S, GOAL_COLD_OVER_WARM = 20.0, 30.0, 1.5
PHASES = {"rigval.simulate": "simulation", "rigval.estimator": "estimation", "rigval.metrology": "statistics",
          "rigval.report": "report"}


def whole_run(cache_dir: str, out: Path) -> float:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "rigval", "acceptance", "--no-history", "--out", str(out), "--force"],
                   check=True, capture_output=True, env=env)
    return time.perf_counter() - t0


class PhaseClock:
    """Exclusive wall time per phase of wrapped functions (a call inside another phase's is its own)."""

    def __init__(self):
        self.totals = {p: 0.0 for p in PHASES.values()}
        self.stack = []

    def wrap(self, fn, phase):
        @functools.wraps(fn)
        def timed(*args, **kwargs):
            if self.stack and self.stack[-1][0] == phase:
                return fn(*args, **kwargs)
            t0 = time.perf_counter()
            self.stack.append([phase, 0.0])
            try:
                return fn(*args, **kwargs)
            finally:
                _, inner = self.stack.pop()
                dt = time.perf_counter() - t0
                self.totals[phase] += dt - inner
                if self.stack:
                    self.stack[-1][1] += dt
        return timed


def instrument(clock: PhaseClock):
    """Wrap every plain function of the phase packages, wherever a module of the suite refers to it."""
    import rigval
    for info in pkgutil.walk_packages(rigval.__path__, "rigval."):
        if not info.name.endswith("__main__"):                  # importing it would run the command line
            importlib.import_module(info.name)
    modules = [m for name, m in sys.modules.items() if name.startswith("rigval.") and m is not None]
    wrapped = {}
    for m in modules:
        phase = next((p for prefix, p in PHASES.items() if m.__name__.startswith(prefix)), None)
        for name, obj in list(vars(m).items()):
            if phase and isinstance(obj, types.FunctionType) and obj.__module__ == m.__name__:
                wrapped[id(obj)] = clock.wrap(obj, phase)
    for m in modules:
        for name, obj in list(vars(m).items()):
            if id(obj) in wrapped and isinstance(obj, types.FunctionType):
                setattr(m, name, wrapped[id(obj)])
    return len(wrapped)


def phases(out: Path) -> dict:
    clock = PhaseClock()
    n = instrument(clock)
    from rigval.cli import main as cli
    t0 = time.perf_counter()
    with open(os.devnull, "w") as quiet, contextlib.redirect_stdout(quiet):
        code = cli(["acceptance", "--no-history", "--workers", "1", "--out", str(out), "--force"])
    total = time.perf_counter() - t0
    if code != 0:
        raise SystemExit(f"the acceptance did not conform (exit {code})")
    return {"total_s": total, **{f"{p}_s": t for p, t in clock.totals.items()},
            "other_s": total - sum(clock.totals.values()), "functions_timed": n}


def baseline() -> dict:
    import numpy as np
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    python = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    A, b = rng.normal(size=(300, 300)) + 300 * np.eye(300), rng.normal(size=300)
    t0 = time.perf_counter()
    for _ in range(200):
        np.linalg.solve(A, b)
    return {"python_start_s": python, "numpy_workload_s": time.perf_counter() - t0}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3, help="pairs of a cold and a warm run (medians reported)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        base = baseline()
        pairs = []
        for i in range(args.repeat):
            cache = str(tmp / f"cache{i}")
            pairs.append((whole_run(cache, tmp / "run"), whole_run(cache, tmp / "run")))
        cold, warm = (statistics.median(p[k] for p in pairs) for k in (0, 1))
        ratios = sorted(c / w for c, w in pairs)
        os.environ["NUMBA_CACHE_DIR"] = str(tmp / "cache0")
        split = phases(tmp / "phases")
    result = {"cold_s": cold, "warm_s": warm, "goal_cold_s": GOAL_COLD_S, "goal_warm_s": GOAL_WARM_S,
              "pairs_s": pairs, "cold_over_warm": statistics.median(ratios), "goal_cold_over_warm": GOAL_COLD_OVER_WARM,
              "load_average": os.getloadavg(),
              "phases_one_worker": split, "baseline": base}
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"rigval acceptance, fresh process (machine: {os.cpu_count()} cores)")
    print(f"  empty compile cache, median of {args.repeat}  {cold:6.1f} s   goal <= {GOAL_COLD_S:g} s  "
          f"({cold / GOAL_COLD_S:.2f} x the goal)")
    print(f"  warm, median of {args.repeat}                 {warm:6.1f} s   goal <= {GOAL_WARM_S:g} s  "
          f"({warm / GOAL_WARM_S:.2f} x the goal)")
    print(f"  first run / warm run: {statistics.median(ratios):.2f} x, median of {args.repeat} pairs "
          f"({ratios[0]:.2f}-{ratios[-1]:.2f}; goal <= {GOAL_COLD_OVER_WARM:g} x); load average at the end "
          + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    print(f"phases, in process, one worker: {split['total_s']:.1f} s")
    for p in (*PHASES.values(), "other"):
        t = split[f"{p}_s"]
        print(f"  {p:12s} {t:6.1f} s  {100 * t / split['total_s']:4.0f} %")
    print(f"baseline, same run: python start {base['python_start_s']:.3f} s; NumPy workload "
          f"{base['numpy_workload_s']:.3f} s (warm run = {warm / base['numpy_workload_s']:.0f} x it)")


if __name__ == "__main__":
    main()
