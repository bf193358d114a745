"""The shell that runs the tracker's sweep step in a process of its own, so the control cycle does not
carry a sweep's tens of milliseconds: meanwhile the loop predicts from the tracker view last sent back.

A process, not a thread: the step is mostly Python (filterpy's IMM), and on a thread it holds the GIL
the loop needs, which stretched the cycle that handed a sweep over as far as the step itself
(``ukwial bench cycle``, docs/decisions.md). The tracker lives in the worker process; each step sends
back a :class:`TrackerView` (states and covariances, no filters), a few KB.

A sweep's result is used from ``latency_s`` after the sweep's end (simulated or vehicle time). With
``wait`` the loop waits for it then if the worker is not done, so a lockstep run gives the same rows
at any speed; without, the loop goes on and uses it the first cycle it has come (counted ``late``).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
from collections import deque
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

from estimation.models import Detection
from estimation.navigation import OwnShip
from estimation.params import TrackerParams
from estimation.sweep import Sector, TrackerView, end_sweep, view_of
from estimation.tracker import Tracker


@dataclass(frozen=True)
class SweepJob:
    """One sweep's detections for the tracker, and what the loop reports of the sweep afterwards."""

    own: OwnShip  # at the sweep's end
    detections: list[Detection]
    sector: Sector
    safe_distance_m: float
    centre_rad: float  # the sweep's centre, for the contact log
    ready_s: float  # when the loop takes the result


@dataclass(frozen=True)
class SweepResult:
    job: SweepJob
    tracker: TrackerView  # the worker's tracker after the step
    confirmed: tuple[int, ...]  # track ids confirmed at the sweep's end


def serve(conn: Connection, params: TrackerParams) -> None:
    """The worker process: one tracker, stepped on each job in turn; ``None`` ends it."""
    tracker = Tracker(params)
    conn.send("ready")
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return  # the loop's process is gone
        if msg is None:
            return
        kind, job = msg
        if kind == "forget":
            tracker.deleted += len(tracker.tracks)
            tracker.tracks.clear()
            continue
        try:
            confirmed = end_sweep(tracker, job.own, job.detections, job.sector, job.safe_distance_m)
            conn.send((view_of(tracker), tuple(t.track_id for t in confirmed), None))
        except Exception as err:  # sent back, so the loop's cycle fails as an inline step would
            conn.send((None, (), f"{type(err).__name__}: {err}"))


START_TIMEOUT_S = 30.0


class SweepWorkerError(RuntimeError):
    """The tracker's step failed in the worker, or the worker is gone."""


@dataclass
class SweepWorker:
    params: TrackerParams
    latency_s: float = 0.1
    wait: bool = True
    late: int = 0  # sweeps whose result had not come at its time
    _running: deque[SweepJob] = field(default_factory=deque)
    _late_head: bool = False
    _discard: int = 0  # replies still to come for sweeps forgotten
    _conn: Connection = field(init=False)
    _proc: Any = field(init=False)

    def __post_init__(self) -> None:
        ctx = mp.get_context("spawn")  # no fork of a process with threads and sockets
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=serve, args=(child, self.params), name="tracker-sweep", daemon=True)
        self._proc.start()
        child.close()
        # Started before the first sweep is handed over, or not at all: a clear error at start.
        try:
            started = self._conn.poll(START_TIMEOUT_S) and self._conn.recv() == "ready"
        except (EOFError, OSError):
            started = False
        if not started:
            self.close()
            raise SweepWorkerError(f"tracker worker did not start (exit code {self._proc.exitcode})")

    def submit(
        self,
        own: OwnShip,
        detections: list[Detection],
        sector: Sector,
        safe_distance_m: float,
        centre_rad: float,
    ) -> None:
        job = SweepJob(own, detections, sector, safe_distance_m, centre_rad, own.stamp_s + self.latency_s)
        self._send(("sweep", job))
        self._running.append(job)

    def collect(self, now_s: float) -> list[SweepResult]:
        """The results due by ``now_s``, oldest first (waiting for them with ``wait``)."""
        out = []
        while self._running and now_s >= self._running[0].ready_s:
            if not self._ready():
                if not self._late_head:
                    self._late_head = True
                    self.late += 1
                if not self.wait:
                    break
            view, confirmed, err = self._recv()
            job = self._running.popleft()
            self._late_head = False
            if err is not None:
                raise SweepWorkerError(f"tracker step failed: {err}")
            out.append(SweepResult(job, view, confirmed))
        return out

    def forget(self) -> None:
        """Drop every track (the sonar-loss failsafe): results still under way are not used, and the
        worker's tracker is cleared after them, in turn."""
        self._discard += len(self._running)
        self._running.clear()
        self._late_head = False
        self._send(("forget", None))

    def _ready(self) -> bool:
        """Whether the head sweep's reply has come (replies to forgotten sweeps read and dropped)."""
        while self._discard and self._conn.poll():
            self._recv()
            self._discard -= 1
        return not self._discard and self._conn.poll()

    def _recv(self) -> tuple[TrackerView | None, tuple[int, ...], str | None]:
        while True:
            try:
                reply = self._conn.recv()
            except (EOFError, OSError) as err:
                raise SweepWorkerError(f"tracker worker gone (exit code {self._proc.exitcode})") from err
            if not self._discard:
                return reply
            self._discard -= 1

    def _send(self, msg: tuple[str, Any]) -> None:
        try:
            self._conn.send(msg)
        except (BrokenPipeError, OSError) as err:
            raise SweepWorkerError(f"tracker worker gone (exit code {self._proc.exitcode})") from err

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._conn.send(None)
        self._proc.join(2.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(2.0)
        self._conn.close()
