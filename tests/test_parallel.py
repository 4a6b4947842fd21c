"""vpp.parallel.pool_map: results in task order, the same as inline, and each worker's share of
the cores for tracing."""

import os

from vpp.parallel import pool_map
from vpp.simulation.raytrace import default_threads


def _init(offset):
    return {"offset": offset, "pid": os.getpid()}


def _task(shared, x):
    return x * x + shared["offset"], os.environ.get("VPP_THREADS"), shared["pid"]


def test_inline_and_two_workers_give_the_same_results_in_task_order(monkeypatch):
    monkeypatch.delenv("VPP_THREADS", raising=False)
    tasks = list(range(7))
    inline = list(pool_map(_task, tasks, 1, _init, (3,)))
    assert [r[0] for r in inline] == [x * x + 3 for x in tasks]
    assert {r[2] for r in inline} == {os.getpid()}                # nothing started
    pooled = list(pool_map(_task, tasks, 2, _init, (3,)))
    assert [r[0] for r in pooled] == [r[0] for r in inline]
    assert os.getpid() not in {r[2] for r in pooled}
    # two workers share the cores: each traces with half of them (one at least)
    assert {r[1] for r in pooled} == {str(max(1, default_threads() // 2))}


def test_a_thread_count_the_user_set_is_kept(monkeypatch):
    monkeypatch.setenv("VPP_THREADS", "3")
    assert {r[1] for r in pool_map(_task, [1, 2], 2, _init, (0,))} == {"3"}
