"""``ukwial bench cycle``: compute time of the tracker plus avoidance per control cycle, 1-30 contacts.

The autopilot's loop runs at the AHRS rate (50 Hz). Every cycle it predicts each confirmed track to
the cycle's time and converts it to D, N, V, psi and their sigmas (``estimate``), chooses where the
sonar's sector looks (``watch_centre``), then runs the avoidance planner; at the end of each sonar
sweep (8.1 s) it also runs the tracker on the sweep's detections, with the sweep's coverage: in the
cycle, or (the ``with_worker`` rows, paced at 50 Hz on the wall clock) handed to the sweep worker.
Contacts are placed around the own vehicle's track with random courses, so that some threaten and
avoidance plans, re-plans and follows boundaries as in service. Reported per contact count: p50 and
p99 of the per-cycle time (estimates plus avoidance), of the tracker's per-sweep time, and of the
cycles that include a sweep. Writes ``DIR/cycle.json``.

The cycle in which a manoeuvre is planned is rarer and dearer (candidate sides and speeds rolled out
to the goal): ``plan_cycle_ms`` times it on its own, over 100 random encounters of 1-5 contacts, each
on a collision course (0-1.5 m/s, meeting the vehicle 60-200 s ahead, at least 30 m away).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.avoidance.geometry import Encounter
from autopilot.avoidance.manoeuvre import Avoidance
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.threats import threats_from
from autopilot.avoidance.types import OwnMotion, Phase, Threat
from autopilot.plan_worker import PlanWorker
from autopilot.sonar_steering import watch_centre
from autopilot.sweep_worker import SweepWorker
from drivers import strict_json
from estimation.navigation import OwnShip
from estimation.params import TrackerParams
from estimation.sweep import Sector, contacts_at, end_sweep
from estimation.tracker import Tracker
from ukwial.lab.synthetic import CROWD_NOISE, seen_ahead

RATE_HZ = 50.0
SWEEP_S = 8.1
SECTOR = Sector(0.0, math.radians(60.0), 120.0)


def _contacts(n: int, rng: np.random.Generator) -> np.ndarray:
    """(north, east, v_north, v_east) per contact: 40-110 m ahead within the sonar's sector."""
    r = rng.uniform(40.0, 110.0, n)
    b = rng.uniform(-math.radians(55), math.radians(55), n)
    c = rng.uniform(0, 2 * math.pi, n)
    v = rng.uniform(0.0, 1.2, n)
    return np.stack([r * np.cos(b), r * np.sin(b), v * np.cos(c), v * np.sin(c)], 1)


def measure(
    n: int, seconds: float, seed: int, worker: bool = False, paced: bool = True, planner: str = "inline"
) -> dict[str, Any]:
    """Cycle times at ``n`` contacts, the loop paced at 50 Hz on the wall clock as on a vehicle (a
    cycle just woken runs slower than one of a back-to-back loop, so both kinds of row are paced).
    With ``worker`` the sweep's tracker step goes to a ``SweepWorker`` process, its result used 0.1 s
    after the sweep's end and not waited for. ``planner``: plans solved in the cycle (``inline``, as
    the campaign does) or by a ``PlanWorker`` on a ``thread`` or in a ``process``, as the app does."""
    rng = np.random.default_rng(seed)
    x = _contacts(n, rng)
    params = TrackerParams()
    tracker = Tracker(params)
    sweeper = SweepWorker(params, latency_s=0.1, wait=False) if worker else None
    view: Any = tracker
    avoid = Avoidance(AvoidanceParams(), background=planner != "inline")
    plans = None if planner == "inline" else PlanWorker(process=planner == "process")
    own = np.array([0.0, 0.0, 1.0, 0.0])
    cycle_ms, sweep_ms, with_sweep_ms = [], [], []
    dt = 1.0 / RATE_HZ
    next_sweep = SWEEP_S
    wall0 = time.perf_counter()
    for k in range(int(seconds * RATE_HZ)):
        t = k * dt
        if paced:
            time.sleep(max(0.0, wall0 + t - time.perf_counter()))
        pos = x[:, :2] + x[:, 2:] * t
        me = own + np.array([own[2] * t, own[3] * t, 0.0, 0.0])
        ship = OwnShip(t, me[0], me[1], me[2], me[3], 0.0, 0.0, 1.0, 0.0, 0.1, True)
        c0 = time.perf_counter()
        swept = t >= next_sweep
        if swept:
            next_sweep += SWEEP_S
            dets = []
            for p in pos:
                dets.append(seen_ahead(p, me, t, CROWD_NOISE, rng))
            s0 = time.perf_counter()
            # As the autopilot runs it: with the sweep's coverage (the gate's P_in and the misses).
            if sweeper is None:
                end_sweep(tracker, ship, dets, SECTOR, 25.0)
            else:
                sweeper.submit(ship, dets, SECTOR, 25.0, 0.0)
            sweep_ms.append((time.perf_counter() - s0) * 1e3)
        if sweeper is not None:
            for r in sweeper.collect(t):
                view = r.tracker
        est = contacts_at(view, ship)
        threats = threats_from(est, avoid.params)  # as the vehicle inflates them, cap included
        watch_centre(0.0, est, math.radians(60.0), 120.0)  # the sonar's steering, every cycle in the app
        if plans is not None:
            plans.pump(avoid)
        avoid.step(t, OwnMotion(me[0], me[1], 0.0, 1.0, 0.0), 0.0, 1.0, (me[0] + 300.0, 0.0), me[1], threats)
        if plans is not None:
            plans.pump(avoid)
        ms = (time.perf_counter() - c0) * 1e3
        (with_sweep_ms if swept else cycle_ms).append(ms)
    if plans is not None:
        plans.close()
    late = 0
    if sweeper is not None:
        late = sweeper.late
        sweeper.close()
    # Cycles before the first confirmation carry no contacts: measure from the fifth sweep on.
    start = int(5 * SWEEP_S * RATE_HZ) - len(with_sweep_ms[:5])
    steady = cycle_ms[start:]
    every = steady + with_sweep_ms[5:]

    def pct(v: list[float]) -> dict[str, float]:
        return (
            {
                "p50": round(float(np.percentile(v, 50)), 3),
                "p99": round(float(np.percentile(v, 99)), 3),
                "max": round(float(np.max(v)), 3),
            }
            if v
            else {}
        )

    return {
        "contacts": n,
        "worker": worker,
        "planner": planner,
        "confirmed_at_end": sum(tr.confirmed for tr in view.tracks),
        "cycle_ms": pct(steady),
        "sweep_tracker_ms": pct(sweep_ms[5:]),
        "cycle_with_sweep_ms": pct(with_sweep_ms[5:]),
        "every_cycle_ms": pct(every),
        "over_5ms": sum(v > 5.0 for v in every),
        "cycles": len(every),
        "sweeps_late": late,
    }


def measure_plans(cases: int, seed: int) -> dict[str, Any]:
    """The planning cycle: one ``Avoidance.step`` from track following with fresh threats."""
    rng = np.random.default_rng(seed)
    ms: list[float] = []
    planned = 0
    for _ in range(cases):
        threats = []
        for j in range(int(rng.integers(1, 6))):
            # On a collision course: the contact aims at where we will be at its time to collision.
            t_c = rng.uniform(60.0, 200.0)
            v = rng.uniform(0.0, 1.5)
            meet = np.array([t_c * 1.0, 0.0])
            c = rng.uniform(0, 2 * math.pi)
            start = meet - v * t_c * np.array([math.cos(c), math.sin(c)])
            d = max(float(np.hypot(*start)), 30.0)
            threats.append(Threat(Encounter(d, math.atan2(start[1], start[0]), v, c), 25.0, j + 1))
        avoid = Avoidance(AvoidanceParams())
        c0 = time.perf_counter()
        out = avoid.step(0.0, OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0), 0.0, 1.0, (300.0, 0.0), 0.0, threats)
        ms.append((time.perf_counter() - c0) * 1e3)
        planned += out.phase != Phase.TRACK
    return {
        "cases": cases,
        "planned": planned,
        "p50": round(float(np.percentile(ms, 50)), 1),
        "p99": round(float(np.percentile(ms, 99)), 1),
        "max": round(float(np.max(ms)), 1),
    }


def run_cycle_bench(out: Path, seconds: float = 60.0, seed: int = 3) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    result = {
        "rate_hz": RATE_HZ,
        "sweep_s": SWEEP_S,
        "by_contacts": {str(n): measure(n, seconds, seed) for n in (1, 10, 30)},
        "with_worker": {str(n): measure(n, seconds, seed, worker=True) for n in (1, 10, 30)},
        # As the app flies: sweeps to the worker and plans in the background, on a thread or a process.
        "planner_thread": {"30": measure(30, seconds, seed, worker=True, planner="thread")},
        "planner_process": {"30": measure(30, seconds, seed, worker=True, planner="process")},
        "plan_cycle_ms": measure_plans(100, seed),
    }
    (out / "cycle.json").write_text(strict_json.dumps(result, indent=2) + "\n")
    print(
        f"{'contacts':>8} {'sweep':>7} {'plans':>8} {'cycle p50':>10} {'p99':>8} "
        f"{'sweep p50':>10} {'p99':>8} "
        f"{'with sweep p99':>15} {'all p99':>8} {'> 5 ms':>7}"
    )
    for how in ("by_contacts", "with_worker", "planner_thread", "planner_process"):
        for n, r in result[how].items():
            print(
                f"{n:>8} {'worker' if r['worker'] else 'inline':>7} {r['planner']:>8} "
                f"{r['cycle_ms']['p50']:>10.3f} "
                f"{r['cycle_ms']['p99']:>8.3f} {r['sweep_tracker_ms']['p50']:>10.3f} "
                f"{r['sweep_tracker_ms']['p99']:>8.3f} {r['cycle_with_sweep_ms']['p99']:>15.3f} "
                f"{r['every_cycle_ms']['p99']:>8.3f} {r['over_5ms']:>4}/{r['cycles']}"
            )
    pl = result["plan_cycle_ms"]
    print(
        f"planning cycle ({pl['planned']} plans of {pl['cases']}): "
        f"p50 {pl['p50']} ms, p99 {pl['p99']}, max {pl['max']}"
    )
    return result
