"""Issue 31: the tracker's sweep step in a process of its own (autopilot/sweep_worker.py)."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from autopilot.config import AutopilotConfig
from autopilot.sweep_worker import SweepWorker, SweepWorkerError
from estimation.navigation import OwnShip
from estimation.params import TrackerParams
from estimation.sweep import Sector, TrackerView, contacts_at, end_sweep, unconfirmed
from estimation.tracker import Tracker
from sitl.scenario import Scenario, packaged_scenario
from ukwial.demo import InProcessLoop
from ukwial.lab.synthetic import CROWD_NOISE, seen_ahead

SECTOR = Sector(0.0, math.radians(60.0), 120.0)
CONTACTS = np.array([[60.0, 10.0, 0.0, -0.5], [90.0, -20.0, -0.3, 0.0], [50.0, 30.0, 0.2, 0.2]])


def own_at(t: float) -> OwnShip:
    return OwnShip(t, t, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.1, True)


def sweeps(n: int, seed: int = 4) -> list[tuple[OwnShip, list]]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(1, n + 1):
        t = 8.1 * k
        me = np.array([t, 0.0, 1.0, 0.0])
        pos = CONTACTS[:, :2] + CONTACTS[:, 2:] * t
        out.append((own_at(t), [seen_ahead(p, me, t, CROWD_NOISE, rng) for p in pos]))
    return out


@pytest.fixture
def worker_of():
    made = []

    def make(latency_s: float = 0.0, wait: bool = True) -> SweepWorker:
        made.append(SweepWorker(TrackerParams(), latency_s=latency_s, wait=wait))
        return made[-1]

    yield make
    for w in made:
        with contextlib.suppress(ProcessLookupError):
            os.kill(w._proc.pid, signal.SIGCONT)
        w.close()


def test_the_worker_steps_the_tracker_as_the_cycle_would_and_sends_back_its_view(worker_of):
    inline = Tracker(TrackerParams())
    worker = worker_of()
    for own, dets in sweeps(6):
        confirmed = end_sweep(inline, own, dets, SECTOR, 25.0)
        worker.submit(own, dets, SECTOR, 25.0, 0.0)
        (r,) = worker.collect(own.stamp_s)
        assert isinstance(r.tracker, TrackerView)
        assert r.confirmed == tuple(t.track_id for t in confirmed)
        assert [(t.track_id, t.x.tolist(), t.cov.tolist(), t.quality()) for t in r.tracker.tracks] == [
            (t.track_id, t.x.tolist(), t.cov.tolist(), t.quality()) for t in inline.tracks
        ]
    assert len(r.confirmed) == 3  # the three contacts, so the comparison above saw tracks
    me = own_at(60.0)
    assert [repr(e) for e in contacts_at(r.tracker, me)] == [repr(e) for e in contacts_at(inline, me)]
    assert unconfirmed(r.tracker, me) == unconfirmed(inline, me)


def test_a_result_is_taken_latency_after_the_sweep_and_never_before(worker_of):
    worker = worker_of(latency_s=0.3)
    own, dets = sweeps(1)[0]
    worker.submit(own, dets, SECTOR, 25.0, 0.0)
    assert worker._conn.poll(30.0)  # the reply has come: still not taken before its time
    assert worker.collect(own.stamp_s) == [] and worker.collect(own.stamp_s + 0.29) == []
    (r,) = worker.collect(own.stamp_s + 0.3)
    assert r.job.own == own and len(r.tracker.tracks) == 3 and worker.late == 0


@pytest.mark.parametrize("wait", [True, False])
def test_a_late_sweep_is_waited_for_in_lockstep_and_counted_late_either_way(worker_of, wait):
    worker = worker_of(latency_s=0.1, wait=wait)
    own, dets = sweeps(1)[0]
    os.kill(worker._proc.pid, signal.SIGSTOP)  # a worker that has not finished at the result's time
    worker.submit(own, dets, SECTOR, 25.0, 0.0)
    if wait:
        threading.Timer(0.3, os.kill, (worker._proc.pid, signal.SIGCONT)).start()
        t0 = time.monotonic()
        (r,) = worker.collect(own.stamp_s + 0.1)  # returns only once the worker is done
        assert time.monotonic() - t0 >= 0.25
    else:
        assert worker.collect(own.stamp_s + 0.1) == []  # the loop goes on without it
        assert worker.collect(own.stamp_s + 0.12) == []
        os.kill(worker._proc.pid, signal.SIGCONT)
        deadline = time.monotonic() + 10.0
        while not (got := worker.collect(own.stamp_s + 0.14)) and time.monotonic() < deadline:
            time.sleep(0.01)
        (r,) = got
    assert len(r.tracker.tracks) == 3 and worker.late == 1


def test_forgetting_drops_the_sweep_under_way_and_clears_the_workers_tracker(worker_of):
    worker = worker_of()
    (own1, dets1), (own2, dets2), (own3, dets3) = sweeps(3)
    worker.submit(own1, dets1, SECTOR, 25.0, 0.0)
    (first,) = worker.collect(own1.stamp_s)
    os.kill(worker._proc.pid, signal.SIGSTOP)
    worker.submit(own2, dets2, SECTOR, 25.0, 0.0)
    worker.forget()  # the sonar-loss failsafe, with the second sweep still on the worker
    os.kill(worker._proc.pid, signal.SIGCONT)
    assert worker.collect(own2.stamp_s + 10.0) == []
    worker.submit(own3, dets3, SECTOR, 25.0, 0.0)
    (third,) = worker.collect(own3.stamp_s)
    old = {t.track_id for t in first.tracker.tracks}
    assert len(old) == 3 and not old & {t.track_id for t in third.tracker.tracks}
    assert len(third.tracker.tracks) == 3 and third.tracker.deleted >= 3  # the second sweep's, cleared


def test_a_failed_step_or_a_dead_worker_fails_the_cycle_with_a_clear_error(worker_of):
    worker = worker_of()
    own, dets = sweeps(1)[0]
    worker.submit(own, [None], SECTOR, 25.0, 0.0)  # type: ignore[list-item]
    with pytest.raises(SweepWorkerError, match="tracker step failed"):
        worker.collect(own.stamp_s)
    worker.submit(own, dets, SECTOR, 25.0, 0.0)
    assert len(worker.collect(own.stamp_s)[0].tracker.tracks) == 3  # it goes on after a failed step
    os.kill(worker._proc.pid, signal.SIGKILL)
    worker._proc.join(5.0)
    with pytest.raises(SweepWorkerError, match="gone"):
        worker.submit(own, dets, SECTOR, 25.0, 0.0)
        worker.collect(own.stamp_s)


def test_the_sweep_latency_is_checked():
    config = AutopilotConfig()
    with pytest.raises(ValueError, match="sweep_latency_s"):
        replace(config.sonar, sweep_latency_s=-0.1).validate()
    with pytest.raises(ValueError, match="sweep_latency_s"):
        replace(config.sonar, sweep_latency_s=6.0).validate()


def fly_p1(worker: bool, latency_s: float, until_s: float = 90.0):
    config = AutopilotConfig()
    config = replace(config, sonar=replace(config.sonar, sweep_worker=worker, sweep_latency_s=latency_s))
    loop = InProcessLoop(Scenario.load(packaged_scenario("p1")), config)
    try:
        loop.start_auto()
        loop.run_until(until_s)
    finally:
        loop.close()
    return loop


def test_in_the_lockstep_loop_the_worker_at_no_latency_flies_the_inline_run_and_a_latency_delays_it():
    inline, same, later = fly_p1(False, 0.0), fly_p1(True, 0.0), fly_p1(True, 0.5)
    assert later.app.sonar_front.worker is not None and inline.app.sonar_front.worker is None
    first = next(t for t, c in inline.estimates if c)  # the contact confirmed, so the runs can differ
    assert list(same.app.sweeps) == list(inline.app.sweeps)
    assert [(t, [repr(e) for e in c]) for t, c in same.estimates] == [
        (t, [repr(e) for e in c]) for t, c in inline.estimates
    ]
    assert same.truth[-1] == inline.truth[-1]
    # With 0.5 s the same sweeps come back 0.5 s after their end, to the cycle.
    late_first = next(t for t, c in later.estimates if c)
    assert [s[0] for s in later.app.sweeps] == [s[0] for s in inline.app.sweeps]
    assert abs(late_first - first - 0.5) < 0.021
    assert later.app.sonar_front.worker.late == 0
    assert isinstance(later.app.tracker, TrackerView)
