"""The shell that solves avoidance's plans off the control loop, so the loop never waits for one: the
core leaves each plan in ``Avoidance.waiting()`` and holds the track course meanwhile.

On a thread (the default) or, with ``process``, in a worker process: a plan is Python for 30-130 ms
and on a thread it holds the GIL the loop needs. A request holds no reference to the loop's state
(``PlanRequest``), so it pickles; the process is started and its imports made before the first plan.
"""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor

from autopilot.avoidance.manoeuvre import Avoidance
from autopilot.avoidance.method import Pending


def _solve(job: Pending) -> object:
    return job.solve()


def _warm() -> None:
    import autopilot.avoidance.constrained.replan  # noqa: F401  (the imports a first plan makes)


class PlanWorker:
    def __init__(self, process: bool = False) -> None:
        self._pool: Executor
        if process:
            self._pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"))
            self._pool.submit(_warm).result(60.0)
        else:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="avoidance-plan")
        self._running: dict[Pending, Future[object]] = {}

    def pump(self, avoidance: Avoidance) -> None:
        """Deliver the plans solved, drop those the core no longer waits for, submit the new ones.
        Called on the control loop's thread, so only it ever touches the core's state."""
        waiting = avoidance.waiting()
        for job, fut in list(self._running.items()):
            if job not in waiting:
                fut.cancel()  # a plan for a situation that is gone
                del self._running[job]
            elif fut.done():
                del self._running[job]
                job.deliver(fut.result())
        for job in waiting:
            if not job.done and job not in self._running:
                self._running[job] = self._pool.submit(_solve, job)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
