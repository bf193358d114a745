"""``ukwial bench soak``: an hour of simulated time in lockstep with 20 random contacts about a survey
track and faults injected at random, the process's memory and file descriptors sampled throughout.

The SITL and the autopilot run in one process (:class:`ukwial.lab.fuzz.FuzzSession`, armed in AUTO
on a lawnmower track, armed again when a fault disarmed it). Contacts start about the survey area
at 0.2-1.0 m/s and turn toward a random point of it every 240 s, so they stay and keep meeting the
vehicle. Faults arrive as a Poisson process (one per 120 s of simulated time on average), each one
of:

- ``sonar_off``: the SITL's sonar stops answering for 10 s (the sonar-loss failsafe, contacts dropped);
- ``stall``: the loop stalls for 3 s of wall time (the AHRS watchdog, then resumption);
- ``garbage``: 400 fuzz MAVLink frames and 400 fuzz CAN frames in one tick;
- ``ahrs_reset`` and ``dvl_future``: the AHRS clock restarting and a DVL report 600 s ahead, once
  each at a random time (set in the scenario, as the SITL offers them).

Every 60 s of simulated time: RSS (``/proc/self/status``), open file descriptors (``/proc/self/fd``),
tracks held, control cycles and deadline misses (cycles over the 20 ms period). Reported: the series,
RSS growth over the second half (MB per hour), the descriptor range, deadline misses, the faults
injected, and any failure the session reported (an exception or an invalid state). ``DIR/soak.json``.
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from drivers import strict_json
from sitl.battery import BatterySpec
from sitl.contacts import ContactSpec, Manoeuvre
from sitl.scenario import AhrsSpec, DvlSpec, Scenario, SensorsSpec, SimSpec, TrackSpec
from ukwial.lab.fuzz import FuzzSession
from ukwial.lab.fuzz_frames import CanFrames, MavlinkFrames

AREA_M = 300.0
TURN_EVERY_S = 240.0
FAULT_MEAN_S = 120.0
SAMPLE_EVERY_S = 60.0


def survey_track(legs: int = 12, spacing_m: float = 60.0) -> list[tuple[float, float]]:
    """A lawnmower over the area: legs of ``AREA_M`` north and south, ``spacing_m`` apart."""
    points = []
    for k in range(legs):
        east = k * spacing_m % (AREA_M + spacing_m)
        ends = (AREA_M, 0.0) if k % 2 == 0 else (0.0, AREA_M)
        points += [(ends[0], east), (ends[0], east + spacing_m)] if k < legs - 1 else [(ends[0], east)]
    return points


def random_contacts(n: int, duration_s: float, rng: np.random.Generator) -> list[ContactSpec]:
    """``n`` contacts about the area, each turning toward a random point of it every 240 s."""
    out = []
    for i in range(n):
        north0, east0 = (float(v) for v in rng.uniform(-100.0, AREA_M + 100.0, 2))
        speed = float(rng.uniform(0.2, 1.0))
        course0 = course = float(rng.uniform(0.0, 360.0))
        north, east = north0, east0
        manoeuvres = []
        for k in range(1, int(duration_s // TURN_EVERY_S) + 1):
            north += speed * TURN_EVERY_S * math.cos(math.radians(course))
            east += speed * TURN_EVERY_S * math.sin(math.radians(course))
            goal_n, goal_e = rng.uniform(0.0, AREA_M, 2)
            course = math.degrees(math.atan2(goal_e - east, goal_n - north)) % 360.0
            manoeuvres.append(Manoeuvre(t_s=k * TURN_EVERY_S, course_deg=course))
        out.append(ContactSpec(i + 1, north0, east0, course0, speed, radius_m=1.5, manoeuvres=manoeuvres))
    return out


def soak_scenario(duration_s: float, contacts: int, seed: int) -> Scenario:
    rng = np.random.default_rng(seed)
    ahrs_reset, dvl_future = (float(t) for t in rng.uniform(0.2 * duration_s, 0.8 * duration_s, 2))
    return Scenario(
        name="soak",
        track=TrackSpec(points=survey_track()),
        sim=SimSpec(duration_s=duration_s + 60.0, seed=seed),
        sensors=SensorsSpec(
            ahrs=AhrsSpec(clock_reset_at_s=ahrs_reset),
            dvl=DvlSpec(future_stamp_at_s=dvl_future),
            battery=BatterySpec(capacity_wh=20_000.0),  # an hour's survey, not a battery test
        ),
        contacts=random_contacts(contacts, duration_s, rng),
    )


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan


def _fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def run_soak(out: Path, *, duration_s: float = 3600.0, contacts: int = 20, seed: int = 1) -> dict[str, Any]:
    rng = np.random.default_rng(seed + 1000)
    scenario = soak_scenario(duration_s, contacts, seed)
    session = FuzzSession(seed=seed, rearm_every=250, scenario=scenario, record=False)
    loop, app = session.loop, session.loop.app
    sonar = app.sonar
    mav = MavlinkFrames(rng, session.config.vehicle.system_id, session.config.mavlink.gcs_system_id)
    cans = CanFrames(rng, session.nodes)
    faults: Counter[str] = Counter()
    schedule: list[tuple[float, str]] = []
    failures: list[dict[str, Any]] = []
    samples: list[dict[str, float]] = []
    next_fault = float(rng.exponential(FAULT_MEAN_S))
    next_sample = 0.0
    sonar_back_at: float | None = None
    start = time.perf_counter()
    try:
        while (t := loop.runner.sim.t_s) < duration_s:
            batch_mav: list[bytes] = []
            batch_can: list[Any] = []
            if t >= next_fault:
                kind = ("sonar_off", "stall", "garbage")[int(rng.integers(3))]
                faults[kind] += 1
                schedule.append((round(t, 1), kind))
                if kind == "sonar_off" and loop.runner.sonar is not None and sonar_back_at is None:
                    loop.runner.sonar.close()
                    sonar_back_at = t + 10.0
                elif kind == "stall":
                    time.sleep(3.0)
                else:
                    batch_mav = [mav.frame() for _ in range(400)]
                    batch_can = [cans.frame() for _ in range(400)]
                next_fault = t + float(rng.exponential(FAULT_MEAN_S))
            if sonar_back_at is not None and t >= sonar_back_at and loop.runner.sonar is not None:
                loop.runner.sonar.open()
                sonar_back_at = None
            for kind, what in session.feed(batch_mav, batch_can):
                failures.append({"t_s": round(t, 2), "kind": kind, "what": what})
            if t >= next_sample:
                next_sample += SAMPLE_EVERY_S
                samples.append(
                    {
                        "t_s": round(t, 1),
                        "wall_s": round(time.perf_counter() - start, 1),
                        "rss_mb": round(_rss_mb(), 1),
                        "fds": _fds(),
                        "tracks": len(app.tracker.tracks),
                        "cycles": app.cycles,
                        "deadline_misses": app.budget.overruns,
                        "armed": app.core.armed,
                        "sonar_silent_s": round(t - (sonar.answered_s or 0.0), 1) if sonar else None,
                    }
                )
                s = samples[-1]
                print(
                    f"t {s['t_s']:>6.0f} s  wall {s['wall_s']:>6.0f} s  RSS {s['rss_mb']:>6.1f} MB  "
                    f"fds {s['fds']:>3}  tracks {s['tracks']:>2}  misses {s['deadline_misses']}"
                )
        summary = session.tally()
    finally:
        session.close()
    half = [s for s in samples if s["t_s"] >= duration_s / 2]
    growth = np.polyfit([s["t_s"] for s in half], [s["rss_mb"] for s in half], 1)[0] * 3600.0
    result = {
        "duration_s": duration_s,
        "contacts": contacts,
        "seed": seed,
        "wall_s": round(time.perf_counter() - start, 1),
        "faults": dict(faults) | {"ahrs_reset": 1, "dvl_future": 1},
        "fault_times": [
            *schedule,
            (scenario.sensors.ahrs.clock_reset_at_s, "ahrs_reset"),
            (scenario.sensors.dvl.future_stamp_at_s, "dvl_future"),
        ],
        "rss_mb_first_last": [samples[0]["rss_mb"], samples[-1]["rss_mb"]],
        "rss_growth_second_half_mb_per_h": round(float(growth), 2),
        "fds_min_max": [min(s["fds"] for s in samples), max(s["fds"] for s in samples)],
        "longest_sonar_silence_s": max((s["sonar_silent_s"] or 0.0) for s in samples),
        "armed_fraction": round(sum(s["armed"] for s in samples) / len(samples), 3),
        "control_cycles": app.cycles,
        "deadline_misses": app.budget.overruns,
        "longest_cycle_ms": round(app.budget.longest_s * 1e3, 2),
        "failures": failures[:50],
        "failure_count": len(failures),
        "counts": dict(sorted(summary.items())),
        "samples": samples,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "soak.json").write_text(strict_json.dumps(result, indent=1) + "\n")
    print(
        f"soak: RSS {result['rss_mb_first_last']} MB "
        f"(second half {result['rss_growth_second_half_mb_per_h']} MB/h), "
        f"fds {result['fds_min_max']}, deadline misses {result['deadline_misses']} of {app.cycles}, "
        f"failures {len(failures)}"
    )
    return result
