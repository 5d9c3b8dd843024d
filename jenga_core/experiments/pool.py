"""Where an evaluation's calls run: :class:`CellPool`, on worker processes or a Ray cluster, one
code path either way, at most ``workers`` calls at a time; :class:`Task`, a call that starts
once it is ready (a cell once its attempt's exploration pool exists).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

from jenga_core.store.cancelled import RunCancelled


def always_ready() -> bool:
    """A task's readiness when it needs nothing to start."""
    return True


@dataclass(frozen=True)
class Task:
    """One call for :meth:`CellPool.run_ready`: ``fn(*args())`` once ``ready()`` (its arguments
    are made when it starts: a cell's pool run exists by then); ``key`` names it."""

    key: Any
    fn: Callable[..., Any]
    args: Callable[[], tuple[Any, ...]]
    ready: Callable[[], bool] = always_ready


class CellPool:
    """Runs module-level (picklable) functions on worker processes (``concurrent.futures``) or
    on a Ray cluster (``ray_address``, e.g. "auto" or "ray://host:10001"): one code path, at most
    ``workers`` calls at a time, results as each finishes."""

    def __init__(self, workers: int = 2, ray_address: str | None = None) -> None:
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.workers = workers
        self.ray_address = ray_address
        self._pool: ProcessPoolExecutor | None = None
        self._ray: Any = None

    def __enter__(self) -> CellPool:
        if self.ray_address is not None:
            import ray  # noqa: PLC0415 - optional: only when a cluster is configured

            ray.init(address=self.ray_address, ignore_reinit_error=True, log_to_driver=False)
            self._ray = ray
        else:
            # spawn: the parent may run server threads, which fork would copy half-way
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=get_context("spawn"))
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def run(self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]], stop: Callable[[], bool]) -> Iterator[Any]:
        """``fn(*args)`` for each of ``calls``, yielded as they finish; once ``stop()`` the
        calls not yet started are dropped and :class:`RunCancelled` is raised."""
        tasks = [Task(i, fn, functools.partial(tuple, args)) for i, args in enumerate(calls)]
        for _, result in self.run_ready(tasks, stop):
            yield result

    def run_ready(self, tasks: Sequence[Task], stop: Callable[[], bool]) -> Iterator[tuple[Task, Any]]:
        """Each task's call, started in the order given as soon as it is ready and a worker is
        free; yields ``(task, result)`` as each finishes (the caller's bookkeeping between two
        yields can make later tasks ready). Once ``stop()`` the tasks not yet started are
        dropped and :class:`RunCancelled` is raised; RuntimeError if tasks are left that
        nothing running can make ready."""
        waiting = list(tasks)
        running: dict[Any, Task] = {}
        try:
            while waiting or running:
                for task in list(waiting):
                    if len(running) >= self.workers:
                        break
                    if task.ready():
                        waiting.remove(task)
                        running[self._submit(task.fn, task.args())] = task
                if not running:
                    raise RuntimeError(f"{len(waiting)} tasks can never start (first: {waiting[0].key!r})")
                for handle in self._finished(list(running)):
                    yield running.pop(handle), self._result(handle)
                if stop():
                    raise RunCancelled("cancelled on request")
        finally:
            for handle in running:
                self._cancel(handle)

    def _submit(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
        if self._ray is not None:
            return self._ray.remote(fn).remote(*args)
        assert self._pool is not None, "use CellPool as a context manager"
        return self._pool.submit(fn, *args)

    def _finished(self, handles: list[Any]) -> list[Any]:
        """The handles that finished within a second (an empty list if none did)."""
        if self._ray is not None:
            done, _ = self._ray.wait(handles, num_returns=1, timeout=1.0)
            return list(done)
        done, _ = wait(handles, timeout=1.0, return_when=FIRST_COMPLETED)
        return list(done)

    def _result(self, handle: Any) -> Any:
        return self._ray.get(handle) if self._ray is not None else handle.result()

    def _cancel(self, handle: Any) -> None:
        if self._ray is not None:
            self._ray.cancel(handle)
        else:
            handle.cancel()
