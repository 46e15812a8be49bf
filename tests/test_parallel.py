"""The local process pool: each worker runs its BLAS with one thread (the pool already fills the cores), whatever
the parent's environment says, and the results do not depend on the pool."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest


@pytest.mark.parametrize("loaded_before_the_pool", [False, True])
def test_every_worker_of_the_pool_runs_one_blas_thread_though_the_parent_allows_more(loaded_before_the_pool):
    """In a process whose environment allows 2 BLAS threads (as a user's shell does), the parent's BLAS has 2 and
    each worker of ``executor(2)`` has 1, as threadpoolctl reports it (an independent reading of the library);
    whether NumPy's BLAS was loaded before the pool forked or only in the worker."""
    probe = ("import numpy\n" if loaded_before_the_pool else "") + textwrap.dedent("""
        import json
        from threadpoolctl import threadpool_info
        from rigval.parallel import executor

        def blas_threads(_):
            import numpy as np
            np.dot(np.ones((64, 64)), np.ones((64, 64)))
            return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

        if __name__ == "__main__":
            with executor(2) as (ex, info):
                workers = list(ex.map(blas_threads, range(4)))
            print(json.dumps({"parent": blas_threads(0), "workers": workers, "kind": info.kind}))
    """)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2", "MKL_NUM_THREADS": "2"}
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    import json
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["kind"] == "processes" and out["parent"] and all(n == 2 for n in out["parent"]), out
    assert all(threads == [1] * len(out["parent"]) for threads in out["workers"]), out


WARMING_PROBE = textwrap.dedent("""
    import json, os, sys, time
    from functools import partial
    from rigval.parallel import executor

    def warm(name, fail=False):
        start = time.time()
        time.sleep(0.5)
        if fail:
            raise ValueError("the warm-up failed")
        with open(os.path.join(sys.argv[1], name), "w") as fh:
            json.dump([os.getpid(), start, time.time()], fh)

    def work(i):
        return i * i, time.time()

    if __name__ == "__main__":
        fail = sys.argv[2] == "fail"
        with executor(2, warm_up=(partial(warm, "a"), partial(warm, "b", fail))) as (ex, info):
            try:
                done = list(ex.map(work, range(6)))
            except ValueError as exc:
                print(json.dumps({"error": str(exc)}))
                raise SystemExit(0)
        print(json.dumps({"results": [d[0] for d in done], "started": [d[1] for d in done]}))
""")


def test_the_warm_up_tasks_run_on_different_workers_before_the_pools_first_task(tmp_path):
    """``executor(2, warm_up=...)``: the two warm-up tasks run at once on the two workers (two process ids, their
    half-second sleeps overlapping), no task starts before both are done, and the tasks' results are those of
    the plain pool; a warm-up that raises makes the first submission raise it."""
    script = tmp_path / "probe.py"
    script.write_text(WARMING_PROBE)
    r = subprocess.run([sys.executable, str(script), str(tmp_path), "ok"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    import json
    out = json.loads(r.stdout.strip().splitlines()[-1])
    (pid_a, start_a, end_a), (pid_b, start_b, end_b) = (json.loads((tmp_path / n).read_text()) for n in "ab")
    assert pid_a != pid_b and pid_a != os.getpid()
    assert max(start_a, start_b) < min(end_a, end_b)            # side by side
    assert min(out["started"]) >= max(end_a, end_b)
    assert out["results"] == [i * i for i in range(6)]
    r = subprocess.run([sys.executable, str(script), str(tmp_path), "fail"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.strip().splitlines()[-1]) == {"error": "the warm-up failed"}


STOPPING_PROBE = textwrap.dedent("""
    import json, os, sys, time
    from rigval.parallel import executor

    def slow(path):
        time.sleep(3.0)
        open(path, "w").close()

    def warm():
        pass

    if __name__ == "__main__":
        try:
            with executor(2, warm_up=(warm,)) as (ex, info):
                ex.submit(slow, sys.argv[1])
                time.sleep(0.5)                  # the task is running on a worker
                raise ValueError("a user's mistake")
        except ValueError:
            pass
        print(json.dumps({"left_at": time.time()}))
""")


def test_a_block_that_fails_ends_its_workers_and_their_running_tasks(tmp_path):
    """An error inside ``executor(2)``'s block (a bad session read while the workers compile) ends the workers at
    once: the task they were running never finishes (its file is never written), instead of the error waiting
    for it."""
    import json
    import time
    script, marker = tmp_path / "stop.py", tmp_path / "finished"
    script.write_text(STOPPING_PROBE)
    r = subprocess.run([sys.executable, str(script), str(marker)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    left_at = json.loads(r.stdout.strip().splitlines()[-1])["left_at"]
    time.sleep(max(0.0, left_at + 4.0 - time.time()))          # past the moment the task would have ended
    assert not marker.exists()


COMPILE_COUNTER = textwrap.dedent("""
    import json, sys
    from numba.core import event
    from rigval.cli import main

    compiled = []
    class Count(event.Listener):
        def on_start(self, ev):
            pass
        def on_end(self, ev):
            f = ev.data["dispatcher"].py_func
            compiled.append(f.__module__ + "." + f.__qualname__)
    if sys.argv[1] == "warm-up":
        from rigval.estimator import warm_up
        event.register("numba:compile", Count())
        for task in warm_up.KERNELS if len(sys.argv) == 2 else warm_up.tasks_for(sys.argv[2:]):
            task()
    elif sys.argv[1] == "detect":
        event.register("numba:compile", Count())
        main(["detect", sys.argv[2], "--label", "--workers", "1", "--force"])
    else:
        main(["simulate", sys.argv[2], "--frames", "12", "--motion", "rotary_table", "--force"])
        event.register("numba:compile", Count())
        main(["track", sys.argv[2], "--out", sys.argv[2] + "-track.csv", "--force"])
    print(json.dumps(sorted(set(compiled))))
""")


def compiled_by(tmp_path, *args) -> list:
    """The kernels a fresh process of :data:`COMPILE_COUNTER` compiles (``args``: what it does), with the compile
    cache of ``tmp_path`` (empty at first)."""
    import json
    script = tmp_path / "count.py"
    script.write_text(COMPILE_COUNTER)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    r = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_after_the_warm_up_tracking_a_session_compiles_no_kernel_of_the_estimator(tmp_path):
    """With an empty compile cache, the warm-up tasks compile the kernels (counted by numba's own compile events),
    and a later process that simulates a rotary-table session and tracks it (prediction, predicted image,
    matching, robust resection) compiles none of the estimator's: every call of its kernels has the types the
    warm-up gave them, so the cache serves it."""
    warmed = compiled_by(tmp_path, "warm-up")
    assert {"rigval.estimator.pose.robust_fit.attempt_kernel",
            "rigval.estimator.tracking.correspondence.match_by_group"} <= set(warmed)
    later = compiled_by(tmp_path, "track", str(tmp_path / "session"))
    assert [name for name in later if name.startswith("rigval.estimator.")] == []


@pytest.mark.slow
def test_after_the_warm_up_for_a_session_of_images_detecting_and_labelling_it_compiles_no_kernel(tmp_path):
    """A session of rendered images with no prior pose: the warm-up tasks for its folder compile the spot
    extraction for its images' type and the acquisition from the control field alone, and a later process that
    extracts its spots and labels them (acquiring every frame without a prior) compiles none of the estimator's
    kernels. Before, the acquisition's kernel was compiled again for the session's read-only field."""
    from rigval.cli import main
    session = tmp_path / "session"
    assert main(["simulate", str(session), "--frames", "3", "--render", "3", "--force"]) == 0
    assert "prior_pose" not in (session / "session.yaml").read_text()
    warmed = compiled_by(tmp_path, "warm-up", str(session))
    assert {"rigval.estimator.image.spot_windows._measure_windows",
            "rigval.estimator.tracking.acquisition._hypotheses",
            "rigval.estimator.pose.robust_fit.attempt_kernel"} <= set(warmed)
    later = compiled_by(tmp_path, "detect", str(session))
    assert [name for name in later if name.startswith("rigval.estimator.")] == []


def test_a_rig_sent_to_a_worker_gives_the_kernels_the_array_types_it_has_here():
    """A rig pickled for a worker (with its cached per-camera arrays made already) is unpickled with those
    arrays made again, read-only as here: compiled code sees the same types and is not compiled again for the
    worker's writable copies (as it was: 8 s per worker on a captured lab's first run)."""
    import pickle
    from multiprocessing.reduction import ForkingPickler
    import numba
    from rigval.geometry.camera import Camera
    from rigval.geometry.rig import Rig
    rig = Rig([Camera(f"c{k}", 640, 480, 500.0, 500.0, 320.0, 240.0, np.zeros(5)) for k in range(2)],
              np.tile(np.eye(4), (2, 1, 1)))
    here = [*rig.per_camera_arrays(), rig.T_cam_rig, rig.image_sizes]
    there = pickle.loads(ForkingPickler.dumps(rig))          # as a process pool sends it
    sent = [*there.per_camera_arrays(), there.T_cam_rig, there.image_sizes]
    assert [numba.typeof(a) for a in sent] == [numba.typeof(a) for a in here]
    assert all(np.array_equal(a, b) for a, b in zip(sent, here))


@pytest.mark.slow
def test_the_main_job_gives_the_same_tables_with_one_worker_and_two_where_blas_may_use_two_threads(tmp_path):
    """``rigval acceptance`` in a shell whose environment lets BLAS use 2 threads (as a user's does): with one
    worker (everything in the command's process) and with two, every table of every result is the same to the
    last bit, but the processing rates the operating-speed protocol measures. Before the command's own BLAS ran
    one thread as its workers' do, the distance protocol's intrinsic check differed in its tenth digit."""
    import pandas as pd
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2", "MKL_NUM_THREADS": "2"}
    for w in (1, 2):
        r = subprocess.run([sys.executable, "-m", "rigval", "acceptance", "--no-history", "--workers", str(w),
                            "--out", str(tmp_path / f"w{w}")], capture_output=True, text=True, env=env, timeout=900)
        assert r.returncode == 0, r.stderr
    tables = sorted((tmp_path / "w1" / "results").rglob("*.csv"))
    assert len(tables) > 10
    for one in tables:
        a = pd.read_csv(one)
        b = pd.read_csv(tmp_path / "w2" / one.relative_to(tmp_path / "w1"))
        rates = [c for c in a.columns if c.startswith("fps_") or c.endswith("_fps")]
        pd.testing.assert_frame_equal(a.drop(columns=rates), b.drop(columns=rates), check_exact=True, obj=str(one))
