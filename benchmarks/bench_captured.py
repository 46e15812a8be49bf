"""A captured lab's acceptance beside the time only to decode its images, and where the rest goes.

    python benchmarks/bench_captured.py [--workers 2] [--speeds 4] [--profile] [--json]

The lab is the tests' independent one (``tests/independent_lab.py``, written without the suite's
simulator): a still rig, ten distance stations with a laser tracker, ``--speeds`` rotary-table speeds
with the encoder, a hand-carried rig with a 6-DOF probe; images only (16-bit PNG for the still
sessions, uncompressed TIFF for the moving ones, as the lab's cameras write them), written once into a
temporary folder. Measured in the same run, on the same files and cores:

* **decode only**: every image file read and decoded (:func:`rigval.io.images.read_image`) through
  :func:`rigval.parallel.executor` with ``--workers`` workers;
* **the acceptance**: ``python -m rigval acceptance --session ...`` in a fresh process with
  ``--workers`` workers and a filled compile cache;
* their ratio (the goal: at most 1.5 x);
* **the report alone**: ``python -m rigval report`` of the warm run's saved results into other files, in a
  fresh process: the HTML with its figures and WeasyPrint's PDF. It bounds the acceptance's own report from
  above (the acceptance's workers have drawn its figures already), so the acceptance less it bounds the image
  work and the statistics from below, against decode only;
* **the first run**: the same acceptance before it, with an empty compile cache of its own (as on a fresh
  installation), against the warm run (the goal: at most 1.5 x);
* with ``--profile``: the acceptance once more in this process with one worker under ``cProfile``,
  its time split by what the suite does (decoding, spot extraction, labelling, resection, tracking,
  statistics, the report) with the largest functions by own time.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

GOAL_RATIO = 1.5
IMAGE_SUFFIXES = (".png", ".tif", ".tiff")
#: the suite's entry functions whose inclusive time is reported (nested: tracking holds labelling and the
#: resections it runs, images to detections holds decoding and spot extraction)
STAGES = {
    "images to detections": ("estimator/image/detection.py", "detect_images"),
    "  decode": ("io/images.py", "read_frame_images"),
    "  spot extraction": ("estimator/image/spots.py", "extract_spots"),
    "labelling": ("estimator/image/detection.py", "label_spots"),
    "tracking (per frame)": ("estimator/tracking/tracker.py", "step"),
    "  unaided acquisition": ("estimator/tracking/tracker.py", "_acquire_unaided"),
    "  resection": ("estimator/pose/resection.py", "resect"),
    "report (HTML, PDF)": ("report/issue.py", "write_reports"),
}


def _decode(path: str) -> int:
    from rigval.io.images import read_image
    return int(read_image(Path(path)).size)


def decode_only(files: list, workers: int) -> float:
    from rigval.parallel import executor, ordered_map
    t0 = time.perf_counter()
    with executor(workers) as (ex, _):
        for _ in ordered_map(ex, _decode, [str(f) for f in files], window=4 * workers):
            pass
    return time.perf_counter() - t0


def acceptance_args(lab: dict, out: Path, workers: int) -> list:
    sessions = [a for name, folder in lab.items() for a in ("--session", f"{name}={folder}")]
    return ["acceptance", *sessions, "--out", str(out), "--no-history", "--force", "--workers", str(workers)]


def acceptance(lab: dict, out: Path, workers: int, cache: Path) -> float:
    """Seconds of the acceptance in a fresh process whose compile cache is the folder ``cache``."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "rigval", *acceptance_args(lab, out, workers)], capture_output=True,
                       text=True, env={**os.environ, "NUMBA_CACHE_DIR": str(cache)})
    if r.returncode != 0:
        raise SystemExit(f"the acceptance ended with exit {r.returncode}:\n{r.stderr[-2000:]}")
    return time.perf_counter() - t0


def report_alone(run: Path, cache: Path) -> float:
    """Seconds of ``rigval report`` rendering the saved run ``run`` again (HTML and PDF, into other files) in a
    fresh process."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "rigval", "report", str(run), "--html", str(run.parent / "again.html"),
                        "--pdf", str(run.parent / "again.pdf")], capture_output=True, text=True,
                       env={**os.environ, "NUMBA_CACHE_DIR": str(cache)})
    if r.returncode != 0:
        raise SystemExit(f"rigval report ended with exit {r.returncode}:\n{r.stderr[-2000:]}")
    return time.perf_counter() - t0


def profile(lab: dict, out: Path) -> dict:
    """The acceptance in this process, one worker, under cProfile: seconds per stage (cumulative time of the
    stage's entry function, outermost calls only) and the 15 largest functions by own time."""
    from rigval.cli import main
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    try:
        main(acceptance_args(lab, out, 1))
    except SystemExit:
        pass
    prof.disable()
    total = time.perf_counter() - t0
    stats = pstats.Stats(prof)
    stages = {}
    for stage, (file, fn) in STAGES.items():
        stages[stage] = sum(v[3] for (f, _, name), v in stats.stats.items()
                            if f.replace(os.sep, "/").endswith(file) and name == fn)
    top = sorted(((v[2], f"{Path(f).name}:{name}") for (f, _, name), v in stats.stats.items()), reverse=True)[:15]
    return {"total_s": total, "stages_s": stages, "top_own_s": top}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--speeds", type=int, default=4, help="rotary-table speeds, 10 deg/s apart from 10 deg/s")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        os.environ["NUMBA_CACHE_DIR"] = str(tmp / "numba")      # this run's own cache, empty (before numba loads)
        from independent_lab import write_lab
        t0 = time.perf_counter()
        lab = write_lab(tmp / "lab", speeds_deg_s=tuple(10.0 * (k + 1) for k in range(args.speeds)))
        written = time.perf_counter() - t0
        files = sorted(p for p in (tmp / "lab").rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)
        megapixels = sum(_decode(str(f)) for f in files[:1]) / 1e6
        first = acceptance(lab, tmp / "first", args.workers, tmp / "numba")     # empty cache: it fills it
        decode = decode_only(files, args.workers)
        run = acceptance(lab, tmp / "run", args.workers, tmp / "numba")
        decode_after = decode_only(files, args.workers)              # the load may change over a minute
        report = report_alone(tmp / "run", tmp / "numba")
        split = profile(lab, tmp / "profiled") if args.profile else None
    load = os.getloadavg()
    result = {"images": len(files), "megapixels_per_image": megapixels, "workers": args.workers,
              "decode_only_s": [decode, decode_after], "acceptance_s": run,
              "ratio": run / min(decode, decode_after), "goal_ratio": GOAL_RATIO, "written_s": written,
              "first_run_s": first, "first_over_warm": first / run, "report_alone_s": report,
              "without_report_over_decode": (run - report) / min(decode, decode_after),
              "load_average": load, "profile": split}
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"a captured lab: {len(files)} images of {megapixels:.2f} MP ({written:.0f} s to write), "
          f"{args.workers} workers, {os.cpu_count()} cores")
    print(f"  decode only        {decode:6.1f} s and {decode_after:.1f} s after the acceptance (baseline)")
    print(f"  the acceptance     {run:6.1f} s   {result['ratio']:.2f} x decode only   (goal <= {GOAL_RATIO:g} x)")
    print(f"  the report alone   {report:6.1f} s   (rendered again from the saved results, fresh process)")
    print(f"  acceptance less it {run - report:6.1f} s   {result['without_report_over_decode']:.2f} x decode only"
          "   (at least: the image work and the statistics)")
    print(f"  its first run      {first:6.1f} s   {first / run:.2f} x the warm run, empty compile cache "
          f"(goal <= {GOAL_RATIO:g} x)")
    print("  load average at the end " + " ".join(f"{x:.2f}" for x in load))
    if split:
        print(f"profile, in process, one worker: {split['total_s']:.1f} s (cProfile's own cost included)")
        for stage, t in split["stages_s"].items():
            print(f"  {stage:16s} {t:6.1f} s  {100 * t / split['total_s']:4.0f} %")
        print("  largest own times:")
        for t, name in split["top_own_s"]:
            print(f"    {t:6.2f} s  {name}")


if __name__ == "__main__":
    main()
