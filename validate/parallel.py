"""One executor seam for the suite's parallel work (image extraction, Monte Carlo trials, batches).

:func:`executor` gives a ``concurrent.futures``-style executor: in-process for one worker, local
processes sized to the machine by default, or a Dask ``distributed`` cluster when a scheduler
address is given (``tcp://HOST:PORT``; start one with ``dask scheduler`` and, on each machine,
``dask worker tcp://HOST:PORT``). :func:`ordered_map` streams work through it with a bounded
number of tasks in flight and yields results in input order, so a sequential stage (tracking)
can consume a parallel one (detection) with flat memory. Results never depend on the executor:
every task gets its inputs (and its own seed, spawned with ``numpy.random.SeedSequence.spawn``)
from the caller, never from shared state.
"""

from __future__ import annotations

import os
from collections import deque
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass


class SerialExecutor(Executor):
    """Runs each task at once in this process (one worker; also the reference for the others)."""

    def submit(self, fn, /, *args, **kwargs):
        f = Future()
        try:
            f.set_result(fn(*args, **kwargs))
        except BaseException as exc:          # the caller sees it when it asks for the result
            f.set_exception(exc)
        return f


@dataclass
class ExecutorInfo:
    """What ran the work: recorded in the provenance of results."""
    kind: str            # serial, processes or dask
    workers: int
    address: str = ""

    def to_dict(self) -> dict:
        return {"kind": self.kind, "workers": self.workers, **({"address": self.address} if self.address else {})}


def default_workers() -> int:
    """The local workers by default: the cores this process may run on.

    Returns
    -------
    int, at least 1.
    """
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


@contextmanager
def executor(workers: int | None = None, scheduler: str | None = None, warm_up=()):
    """Yield ``(executor, ExecutorInfo)``.

    With local workers (or one, in this process) this process's BLAS runs one thread inside the block, as each
    worker's does (:func:`_start_worker`): a matrix product summed by two threads differs in its last bits from
    one summed by one, and a result would then depend on which process computed it (one p-value of the main
    job differed in its tenth digit between one worker and two).

    Parameters
    ----------
    workers : local worker processes (default: the machine's cores); 1 runs in this process.
    scheduler : address of a Dask scheduler; the work then runs on its cluster.
    warm_up : callables without arguments, each run once on a local pool's workers as soon as it starts,
        side by side, before its first task (e.g. :data:`rigval.estimator.warm_up.KERNELS`: on a fresh
        installation they compile the kernels a run needs on different workers instead of every worker
        compiling them all). They must change no state a task reads; this process goes on meanwhile.
    """
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise RuntimeError("--scheduler needs Dask's distributed package (pip install 'rigval[dask]')") \
                from None
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            from .io.errors import InputError
            raise InputError("--scheduler", f"cannot reach a Dask scheduler at {scheduler!r} ({exc})",
                             expected="the address 'dask scheduler' printed, e.g. tcp://10.0.0.5:8786") from None
        try:
            n = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())
            yield client.get_executor(pure=False), ExecutorInfo("dask", n, str(scheduler))
        finally:
            client.close()
        return
    n = default_workers() if workers is None else int(workers)
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1):       # this process too, as every worker: the same sums whichever runs a task
        if n <= 1:
            yield SerialExecutor(), ExecutorInfo("serial", 1)
            return
        with ProcessPoolExecutor(max_workers=n, initializer=_start_worker, initargs=(os.getpid(),)) as ex:
            try:
                yield (_WarmingPool(ex, [ex.submit(task) for task in warm_up]) if warm_up else ex), \
                    ExecutorInfo("processes", n)
            except BaseException:
                _stop_workers(ex)
                raise


def _stop_workers(ex: ProcessPoolExecutor) -> None:
    """End a pool's workers now, their running tasks too: the block using the pool failed (a user's mistake
    in the third session, Ctrl-C) and nothing they compute is wanted. Without it the error would wait for
    the tasks running, e.g. a fresh installation's warm-up (half a minute)."""
    processes = list((getattr(ex, "_processes", None) or {}).values())    # shutdown forgets them
    ex.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.kill()


class _WarmingPool(Executor):
    """A process pool whose first task waits until its warm-up tasks are done (so that no worker starts
    compiling what another is compiling); a warm-up task's error is raised there."""

    def __init__(self, pool: ProcessPoolExecutor, warming: list):
        self._pool, self._warming = pool, warming

    def submit(self, fn, /, *args, **kwargs):
        while self._warming:
            self._warming.pop().result()
        return self._pool.submit(fn, *args, **kwargs)

    def shutdown(self, wait=True, *, cancel_futures=False):
        self._pool.shutdown(wait=wait, cancel_futures=cancel_futures)


def _start_worker(parent_pid: int):
    """Worker initializer: one BLAS thread per worker, and an end with the parent.

    The pool already fills the cores; a BLAS library's own threads on top of it spin while they wait for
    work and take the other workers' cores (on 2 cores the test suite took twice as long before its workers
    were pinned). threadpoolctl sets the limit of whichever BLAS is loaded already (OpenBLAS, MKL, BLIS); the
    environment, that of one the worker loads later."""
    for name in BLAS_THREAD_VARIABLES:
        os.environ[name] = "1"
    from threadpoolctl import threadpool_limits
    threadpool_limits(limits=1)
    _exit_with_parent(parent_pid)


#: the variables a BLAS library reads its thread count from when it loads
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS")


def _exit_with_parent(parent_pid: int):
    """End this worker when the process that started it is gone. A parent killed outright (SIGKILL, the
    out-of-memory killer) never shuts its pool down, and its workers would wait on their queue for ever."""
    import threading
    import time

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)
    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def ordered_map(ex: Executor, fn, items, window: int = 8):
    """``fn(item)`` for each item, through ``ex``, in input order, at most ``window`` tasks in flight.

    Parameters
    ----------
    ex : concurrent.futures.Executor
    fn : callable of one item, picklable for a process pool.
    items : iterable, consumed as tasks finish (lazily).
    window : int, the most tasks submitted and not yet yielded.

    Yields
    ------
    ``fn(item)`` of each item, in order; an exception of a task is raised when its turn comes.
    """
    pending = deque()
    for item in items:
        pending.append(ex.submit(fn, item))
        if len(pending) >= window:
            yield pending.popleft().result()
    while pending:
        yield pending.popleft().result()
