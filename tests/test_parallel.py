"""The local process pool: each worker runs its BLAS with one thread (the pool already fills the cores), whatever
the parent's environment says, and the results do not depend on the pool."""

import os
import subprocess
import sys
import textwrap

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
