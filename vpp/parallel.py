"""Per-view work in worker processes, with results in task order whatever the worker count.

The planner's costly loops are one independent job per view: the nominal scan of a candidate pose
at its exposures (``--coverage simulated``), the learned model's prediction (``learned``), and the
reality-twin what-if scans of ``--robust`` (one per view and setup, 3–6 s each). Every such job
is seeded by its own key (the view, the setup), never by a random stream shared across views, so
a pool of processes gives the same matrices as one process, bit for bit (the tests check it).

:func:`pool_map` runs ``fn(shared, task)`` for each task: ``shared`` is built once per process by
``init(*init_args)`` (the part's Embree scene, a mesh-distance index, a loaded model: what is
costly to make and cannot be pickled), the tasks and results travel by pickle. Workers are
started with ``spawn``, never ``fork``: Embree's and PyTorch's thread pools do not survive a fork.
With ``workers`` ≤ 1 (the default everywhere) nothing is started and the same code runs inline.
Each worker traces with its share of the cores (``VPP_THREADS`` = cores ÷ workers, unless set):
two workers on two cores each with two Embree threads would only fight over them.
A script that calls the library with ``workers`` > 1 needs Python's usual ``if __name__ ==
"__main__":`` guard around its top level (a spawned process imports the script again).
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Callable, Iterator, Sequence

_SHARED = None


def _init(init: Callable, init_args: tuple, threads: int = 0) -> None:
    global _SHARED
    if threads and "VPP_THREADS" not in os.environ:
        # this process's share of the cores for Embree (read when its tracers are built)
        os.environ["VPP_THREADS"] = str(threads)
    _SHARED = init(*init_args)


def _call(fn: Callable, task):
    return fn(_SHARED, task)


def pool_map(fn: Callable, tasks: Sequence, workers: int, init: Callable, init_args: tuple = ()) -> Iterator:
    """``fn(shared, task)`` for each of ``tasks``, yielded in task order; ``shared`` =
    ``init(*init_args)`` once per process. ``fn`` and ``init`` must be module-level functions
    (they are pickled by name)."""
    tasks = list(tasks)
    workers = min(int(workers), len(tasks))
    if workers <= 1:
        shared = init(*init_args)
        for t in tasks:
            yield fn(shared, t)
        return
    ctx = multiprocessing.get_context("spawn")
    from vpp.simulation.raytrace import default_threads

    threads = max(1, default_threads() // workers)   # N workers on N cores: one tracing thread each
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init,
                             initargs=(init, init_args, threads)) as pool:
        futures = [pool.submit(_call, fn, t) for t in tasks]
        try:
            for f in futures:
                yield f.result()
        finally:
            for f in futures:
                f.cancel()
