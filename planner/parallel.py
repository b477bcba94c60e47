"""Independent work on several cores: forked worker processes, results in order.

`a2g-isac plan` runs its schemes and renders its two plots this way.  Every result is a
pure function of its input (the planners keep no solver state between solves, and no
decision depends on the clock), so running in parallel changes when a result arrives,
never what it is.  A task that fails in a worker is run again in the calling process,
which raises the real exception (its type decides the exit code).  Where forking is not
safe (not Linux, other threads running, a daemon process) or there is one core, the
tasks run one after the other.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import threading
from contextlib import contextmanager

__all__ = ["cores", "can_fork", "fork_map", "workers_limit"]

_LIMIT: list[int | None] = [None]  # set by workers_limit: the work around this process already uses the cores


def cores() -> int:
    """CPUs this process may use for its own parallel work."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        n = os.cpu_count() or 1
    return n if _LIMIT[0] is None else max(1, min(n, _LIMIT[0]))


@contextmanager
def workers_limit(n: int | None):
    """Within the block, :func:`fork_map` uses at most ``n`` workers (None: no limit); e.g. in a
    figure worker process, whose siblings already occupy the other cores."""
    old = _LIMIT[0]
    _LIMIT[0] = n
    try:
        yield
    finally:
        _LIMIT[0] = old


def can_fork() -> bool:
    """A forked child is safe only from a single-threaded Linux process that may have children."""
    return (sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods()
            and threading.current_thread() is threading.main_thread() and threading.active_count() == 1
            and not mp.current_process().daemon)


def _worker(conn, fn, item):  # pragma: no cover - runs in the forked child
    try:
        conn.send(("ok", fn(item)))
    except BaseException as e:  # noqa: BLE001 - reported; the parent re-runs the task
        try:
            conn.send(("error", f"{type(e).__name__}: {e}"))
        except BaseException:  # noqa: BLE001
            pass
    finally:
        conn.close()
        os._exit(0)


def fork_map(fn, items, workers: int | None = None, threads: bool = False, while_waiting=None) -> list:
    """[fn(item) for item in items] on up to ``workers`` cores (default: all): this process takes
    items from the front of the queue while forked children work on the next ones; results in order.
    Where forking is not safe: threads if ``threads`` (work that releases the GIL), else in turn.
    ``while_waiting()``: run here once this process has no item left but children are still busy."""
    items = list(items)
    n = min(len(items), workers or cores())
    if n <= 1:
        return [fn(it) for it in items]
    if not can_fork():
        if not threads:
            return [fn(it) for it in items]
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=n, thread_name_prefix="a2g-worker") as pool:
            return list(pool.map(fn, items))
    ctx = mp.get_context("fork")
    results: list = [None] * len(items)
    done = [False] * len(items)
    queue = list(range(len(items)))
    running: list = []

    def reap(block: bool) -> None:
        for entry in list(running):
            i, proc, r = entry
            if not block and not r.poll():
                continue
            try:
                status, value = r.recv()
            except (EOFError, OSError):
                status, value = "error", "the worker died"
            r.close()
            proc.join()
            running.remove(entry)
            if status == "ok":
                results[i], done[i] = value, True

    def launch() -> None:
        while len(queue) > 1 and len(running) < n - 1:  # the front item stays for this process
            i = queue.pop(1)
            r, w = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_worker, args=(w, fn, items[i]), name=f"a2g-worker-{i}")
            proc.start()
            w.close()
            running.append((i, proc, r))

    try:
        while queue:
            launch()
            i = queue.pop(0)
            results[i], done[i] = fn(items[i]), True
            reap(block=False)
        if running and while_waiting is not None:
            while_waiting()
        reap(block=True)
        for i in range(len(items)):  # failed in a worker: again here, for the real exception
            if not done[i]:
                results[i] = fn(items[i])
        return results
    finally:
        for _, proc, r in running:
            r.close()
            if proc.is_alive():
                proc.terminate()
                proc.join()
