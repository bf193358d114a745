"""The shell that solves avoidance's plans on a thread of its own, so the control loop never waits
for one: the core leaves each plan in ``Avoidance.waiting()`` and holds the track course meanwhile."""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor

from autopilot.avoidance.manoeuvre import Avoidance
from autopilot.avoidance.method import Pending


class PlanWorker:
    def __init__(self) -> None:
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
                self._running[job] = self._pool.submit(job.solve)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
