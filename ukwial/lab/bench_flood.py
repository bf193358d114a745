"""``ukwial bench flood``: the control rate while the sonar's UDP port is flooded at 10 MB/s.

Real-time clock, as ``ukwial bench mavlink``: the SITL steps on the wall clock in a thread (python-can
``virtual`` bus, DVL and sonar on loopback) while the autopilot runs its loop armed in AUTO; a
separate process (``ukwial.lab.udp_flood``) sends random datagrams to the autopilot's sonar socket.
Two cases, each against a quiet baseline measured in the same run:

- ``foreign``: from another port than the sonar's (anyone on the network; refused by address);
- ``sonar``: the configured sonar address is the flood's own (a sonar gone wrong, or its address
  spoofed), so every datagram gets past the address check: random bytes, and Ping-shaped
  ``device_data`` with a wrong checksum.

Per row: control cycles per second (the AHRS gives 50; issue 28 asks 45 or more), the p99 interval
between cycles, and the datagrams the client refused, by reason. Writes ``DIR/flood.json``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.app import AutopilotApp
from autopilot.commands import arm_then_auto
from autopilot.config import AutopilotConfig
from drivers import strict_json
from drivers.config import CanSpec
from sitl.scenario import Scenario, packaged_scenario
from ukwial.runtime import build_autopilot, build_sitl, with_overrides
from ukwial.stack import free_port

RATE_BPS = 10e6
FLOODS = {
    "foreign": [("quiet", 0, ""), ("1 KB random", 1024, ""), ("60 KB random", 60_000, "")],
    "sonar": [("quiet", 0, ""), ("1 KB random", 1024, ""), ("1 KB ping-shaped", 1024, "ping")],
}


@contextlib.contextmanager
def flying(name: str, *, sonar_from: int = 0, **overrides: Any) -> Iterator[tuple[AutopilotApp, list[float]]]:
    """The box scenario's SITL on the wall clock in a thread and the autopilot armed in AUTO beside
    it; yields the app and the list its cycles stamp (monotonic). ``sonar_from``: the sonar address
    the autopilot is given is that port (a flood's own) instead of the SITL's sonar."""
    scenario = Scenario.load(packaged_scenario("box"))
    can = CanSpec("virtual", f"ukwial-flood-{os.getpid()}-{name}")
    runner = build_sitl(scenario, can, dvl_port=0, sonar_port=0)
    assert runner.sonar is not None, "the box scenario has a sonar"
    stop = threading.Event()
    with tempfile.TemporaryDirectory() as tmp:
        config = with_overrides(
            AutopilotConfig(),
            dvl=f"127.0.0.1:{runner.dvl.port}",
            track=list(scenario.track.points),
            sonar=f"127.0.0.1:{sonar_from or runner.sonar.port}",
            **overrides,
        )
        config = dataclasses.replace(
            config, avoidance=dataclasses.replace(config.avoidance, background_planning=False)
        )
        app = build_autopilot(config, can, state_dir=Path(tmp), track_forced=True)
        stamps: list[float] = []
        app.on_cycle = lambda _c: stamps.append(time.monotonic())
        sim = threading.Thread(target=runner.run, kwargs={"lockstep": False, "should_stop": stop.is_set})
        sim.start()
        try:
            t_end = time.monotonic() + 3.0
            while time.monotonic() < t_end:
                app.spin_once(0.02)
            for msg in arm_then_auto():
                app.core.handle(msg, 0.0)
            yield app, stamps
        finally:
            stop.set()
            sim.join()
            runner.close()
            app.close()


def flood_process(
    port: int, rate_bps: float, seconds: float, size: int, bind_port: int = 0, header: str = ""
):
    """``ukwial.lab.udp_flood`` started in its own process (read its JSON from stdout when done)."""
    args = [str(port), str(rate_bps if size else 0), str(seconds), str(max(size, 1)), str(bind_port), header]
    return subprocess.Popen(
        [sys.executable, "-m", "ukwial.lab.udp_flood", *args], stdout=subprocess.PIPE, text=True
    )


def cycle_figures(stamps: list[float], t0: float) -> dict[str, float]:
    """Control rate and the p99 interval between cycles, after the flood's first second."""
    window = [t for t in stamps if t0 + 1.0 <= t]
    gaps = np.diff(window)
    return {
        "control_hz": round((len(window) - 1) / (window[-1] - window[0]), 2),
        "cycle_interval_p99_ms": round(float(np.percentile(gaps, 99)) * 1e3, 2),
        "late_cycles": int(np.sum(gaps > 0.03)),  # more than 1.5 periods after the one before
        "cycles": len(window),
    }


def _case(case: str, seconds: float) -> list[dict[str, Any]]:
    flood_from = free_port() if case == "sonar" else 0
    rows = []
    with flying(case, sonar_from=flood_from) as (app, stamps):
        assert app.sonar is not None
        target = app.sonar.local_port
        for name, size, header in FLOODS[case]:
            rejected_before = dict(app.sonar.rejected)
            proc = flood_process(target, RATE_BPS, seconds, size, flood_from, header)
            stamps.clear()
            t0 = time.monotonic()
            while proc.poll() is None:
                app.spin_once(0.02)
            sent = json.loads(proc.communicate()[0] or "{}")
            figures = cycle_figures(stamps, t0)
            rows.append(
                {
                    "case": case,
                    "flood": name,
                    "sent_mbps": round(sent["sent_mbps"], 2) if size else 0.0,
                    "control_hz": figures["control_hz"],
                    "cycle_interval_p99_ms": figures["cycle_interval_p99_ms"],
                    "rejected": {
                        k: v - rejected_before.get(k, 0)
                        for k, v in app.sonar.rejected.items()
                        if v != rejected_before.get(k, 0)
                    },
                    "armed": app.core.armed,
                }
            )
            r = rows[-1]
            print(
                f"{case:>8} {name:>17}: {r['sent_mbps']:>5.1f} MB/s, control {r['control_hz']:.1f} Hz, "
                f"p99 interval {r['cycle_interval_p99_ms']} ms, refused {r['rejected']}"
            )
    return rows


def run_flood_bench(out: Path, *, seconds: float = 8.0) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    rows = _case("foreign", seconds) + _case("sonar", seconds)
    flooded = [r for r in rows if r["flood"] != "quiet"]
    result = {
        "rows": rows,
        "rate_offered_mbps": RATE_BPS / 1e6,
        "control_hz_required": 45.0,
        "control_hz_min_flooded": min(r["control_hz"] for r in flooded),
    }
    (out / "flood.json").write_text(strict_json.dumps(result, indent=2) + "\n")
    print(f"least control rate under a 10 MB/s flood: {result['control_hz_min_flooded']} Hz (45 asked)")
    return result
