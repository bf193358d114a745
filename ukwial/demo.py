"""The in-process demo: SITL and autopilot in one process on python-can's ``virtual`` bus, lockstep.

The two sides still meet only on the buses: DroneCAN frames on the virtual channel and the DVL's
JSON over TCP on 127.0.0.1. Arming and the mode change are real MAVLink COMMAND_LONG messages handed
to the core, as the MAVLink link would.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.app import AutopilotApp
from autopilot.commands import arm_then_auto
from autopilot.config import AutopilotConfig
from autopilot.vehicle import CycleOutput
from drivers import strict_json
from drivers.config import CanSpec
from drivers.strict_json import fmt
from sitl.metrics import track_figures
from sitl.scenario import Scenario, packaged_scenario
from sitl.simulator import SitlRunner
from ukwial.runtime import build_autopilot, build_sitl, with_overrides

log = logging.getLogger(__name__)
_channels = itertools.count()


@dataclass
class InProcessLoop:
    """A lockstep closed loop of the SITL and the autopilot inside one process."""

    scenario: Scenario
    config: AutopilotConfig
    mavlink: list[str] = field(default_factory=list)  # endpoints, e.g. for a ground station in a test
    forward: list[str] = field(default_factory=list)  # those of them that forward
    state_dir: Path | None = None  # persistent state; a temporary directory when None
    find_escs: bool = True  # wait (on the wall clock, the simulation held) for the ESC nodes
    record: bool = True  # keep truth, cycles and estimates (a soak keeps none: memory is what it measures)
    runner: SitlRunner = field(init=False)
    app: AutopilotApp = field(init=False)
    truth: list[dict[str, Any]] = field(default_factory=list)
    cycles: list[CycleOutput] = field(default_factory=list)
    estimates: list[tuple[float, list[Any]]] = field(default_factory=list)  # (t, confirmed contacts)
    channel: str = field(init=False)
    state: tempfile.TemporaryDirectory[str] = field(init=False)

    def __post_init__(self) -> None:
        # python-can's virtual channels are process-wide: a fresh name per loop keeps loops apart.
        self.channel = f"ukwial-{os.getpid()}-{next(_channels)}"
        can = CanSpec("virtual", self.channel)
        self.runner = build_sitl(self.scenario, can, dvl_port=0, sonar_port=0)
        cfg = with_overrides(
            self.config,
            mavlink=list(self.mavlink),
            forward=list(self.forward),
            dvl=f"127.0.0.1:{self.runner.dvl.port}",
            track=list(self.scenario.track.points),
            sonar=f"127.0.0.1:{self.runner.sonar.port}" if self.runner.sonar is not None else None,
        )
        # One thread, one clock: a plan takes no simulated time here, so runs repeat exactly.
        cfg = dataclasses.replace(
            cfg, avoidance=dataclasses.replace(cfg.avoidance, background_planning=False)
        )
        self.state = tempfile.TemporaryDirectory(prefix="ukwial-demo-")
        state = self.state_dir or Path(self.state.name)
        self.app = build_autopilot(cfg, can, state_dir=state, track_forced=bool(self.scenario.track.points))
        self.app.on_cycle = self._record if self.record else None
        if self.find_escs:
            self.wait_for_escs()

    def _record(self, out: CycleOutput) -> None:
        self.cycles.append(out)
        if self.app.core.contacts or (self.estimates and self.estimates[-1][1]):
            self.estimates.append((out.stamp_s, list(self.app.core.contacts)))

    def tick(self) -> None:
        r = self.runner
        r.publish()
        self.app.spin_once(timeout_s=0.0)
        r.absorb_commands(0.0)
        if (
            self.record
            and r.ticks % max(1, round(r.sim.scenario.sim.tick_hz / r.sim.scenario.sim.truth_rate_hz)) == 0
        ):
            self.truth.append(r.sim.truth())
        r.sim.advance()
        r.ticks += 1

    def send(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        return self.app.core.handle(msg, self.runner.sim.t_s)

    def run_until(self, t_s: float) -> None:
        while self.runner.sim.t_s < t_s - 1e-9:
            self.tick()

    def wait_for_escs(self, wall_s: float = 15.0) -> None:
        """Run the two buses, the simulation held, until the autopilot has found the six ESC nodes
        (NodeStatus, node info and parameters come on the wall clock, which lockstep outruns)."""
        end = time.monotonic() + wall_s
        while self.app.bus.arming_block() is not None:
            if time.monotonic() > end:
                raise RuntimeError(f"ESCs not found: {self.app.bus.check()}")
            self.runner.absorb_commands(0.0)
            self.app.spin_once(timeout_s=0.005)

    def start_auto(self, settle_s: float = 2.0) -> None:
        """Let navigation converge, then arm and switch to AUTO with MAVLink commands."""
        self.run_until(self.runner.sim.t_s + settle_s)
        for msg in arm_then_auto():
            acks = self.send(msg)
            if not acks or acks[0].result != mavlink.MAV_RESULT_ACCEPTED:
                raise RuntimeError(f"command {msg.command} refused: {self.app.core.take_events()}")

    def close(self) -> None:
        self.runner.close()
        self.app.close()
        self.state.cleanup()


def summarise(loop: InProcessLoop, wall_s: float) -> dict[str, Any]:
    points = list(loop.scenario.track.points)
    figs = track_figures(loop.truth, points)
    sim_t = loop.runner.sim.t_s
    return {
        "scenario": loop.scenario.name,
        "sim_time_s": round(sim_t, 3),
        "wall_time_s": round(wall_s, 3),
        "realtime_factor": round(sim_t / max(wall_s, 1e-9), 2),
        "waypoints": [
            {"north_m": p[0], "east_m": p[1], "closest_m": round(c, 3), "passed_at_s": round(t, 2)}
            for p, c, t in zip(points, figs.closest_m, figs.passed_at_s, strict=True)
        ],
        "cross_track_rms_m": round(figs.cross_track_rms_m, 4),
        "cross_track_max_m": round(figs.cross_track_max_m, 4),
        "turn_points_reached": [i + 1 for i in loop.app.core.reached],
        "control_cycles": len(loop.cycles),
        "can_dropped": dict(loop.app.can_port.dropped),
        "dvl_rejected": dict(loop.app.dvl.rejected),
    }


def plot(loop: InProcessLoop, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [s["t_s"] for s in loop.truth]
    north = [s["own"]["north_m"] for s in loop.truth]
    east = [s["own"]["east_m"] for s in loop.truth]
    start = (loop.scenario.vehicle.north_m, loop.scenario.vehicle.east_m)
    pts = [start, *loop.scenario.track.points]
    files = []

    fig, ax = plt.subplots(figsize=(7, 7))
    ax.plot([p[1] for p in pts], [p[0] for p in pts], "k--", lw=1, label="preset track")
    ax.plot([p[1] for p in pts[1:]], [p[0] for p in pts[1:]], "ko", ms=5)
    ax.plot(east, north, "b-", lw=1.5, label="vehicle (truth)")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(f"{loop.scenario.name}: trajectory over the track")
    fig.savefig(out / "trajectory.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append("trajectory.png")

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    a1.plot(t, [math.degrees(s["own"]["heading_rad"]) % 360 for s in loop.truth], label="heading (truth)")
    ct = [c.stamp_s for c in loop.cycles if c.setpoint is not None and c.setpoint.heading_rad is not None]
    ch = [
        math.degrees(c.setpoint.heading_rad) % 360
        for c in loop.cycles
        if c.setpoint is not None and c.setpoint.heading_rad is not None
    ]
    a1.plot(ct, ch, "r:", lw=1, label="heading setpoint")
    a1.set_ylabel("heading [deg]")
    a1.legend()
    a1.grid(True, alpha=0.3)
    a2.plot(t, [math.degrees(s["own"]["r_radps"]) for s in loop.truth], label="yaw rate (truth)")
    a2.set_ylabel("yaw rate [deg/s]")
    a2.set_xlabel("t [s]")
    a2.grid(True, alpha=0.3)
    fig.savefig(out / "heading.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append("heading.png")

    fig, ax = plt.subplots(figsize=(9, 4))
    names = [th.name for th in loop.runner.sim.layout.thrusters]
    for i, name in enumerate(names):
        ax.plot(t, [s["thrust_n"][i] for s in loop.truth], lw=1, label=name)
    ax.set_ylabel("thrust [N]")
    ax.set_xlabel("t [s]")
    ax.grid(True, alpha=0.3)
    ax.legend(ncol=2, fontsize=8)
    fig.savefig(out / "thrust.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append("thrust.png")
    return files


def run_demo(scenario_path: str | None, out: Path, config_path: str | None = None) -> dict[str, Any]:
    """Run a scenario (default: the reference encounter P1) end to end until its track is complete."""
    scenario = Scenario.load(scenario_path or packaged_scenario("p1"))
    config = AutopilotConfig.load(config_path) if config_path else AutopilotConfig()
    out.mkdir(parents=True, exist_ok=True)
    loop = InProcessLoop(scenario, config)
    t0 = time.perf_counter()
    arrival = None
    try:
        loop.start_auto()
        while loop.runner.sim.t_s < scenario.sim.duration_s:
            loop.run_until(loop.runner.sim.t_s + 1.0)
            g = loop.app.core.guidance
            if g is not None and g.complete:
                arrival = loop.runner.sim.t_s
                break
    finally:
        loop.close()
    wall = time.perf_counter() - t0
    summary = summarise(loop, wall)
    summary["plots"] = plot(loop, out)
    if scenario.contacts:
        from ukwial.lab import demo_encounter
        from ukwial.lab.encounter import nominal_arrival

        d_b = config.avoidance.safe_distance_m
        # The undisturbed run: the same model and controller without contacts (bus-free, 50 Hz).
        nominal = nominal_arrival(scenario, tick_hz=scenario.sim.tick_hz) if arrival is not None else None
        summary.update(
            demo_encounter.summary(
                loop.truth, loop.cycles, d_b, list(scenario.track.points), arrival, nominal
            )
        )
        summary["plots"] += demo_encounter.plot(
            loop.truth, loop.cycles, loop.estimates, d_b, config.control.yaw_rate_limit_dps, out
        )
    summary = strict_json.finite(summary)  # what does not exist is None, in the file and the table alike
    (out / "summary.json").write_text(strict_json.dumps(summary, indent=2) + "\n")
    with open(out / "truth.jsonl", "w") as f:
        for s in loop.truth:
            f.write(strict_json.dumps(s) + "\n")
    _print_table(summary)
    return summary


def _print_table(s: dict[str, Any]) -> None:
    rows = [
        ("scenario", s["scenario"]),
        ("simulated time", f"{s['sim_time_s']:.1f} s"),
        ("real-time factor", f"x{s['realtime_factor']:.1f}"),
        ("cross-track RMS after leg 1", fmt(s["cross_track_rms_m"], ".3f", " m")),
        ("cross-track max after leg 1", fmt(s["cross_track_max_m"], ".3f", " m")),
    ]
    for c in s.get("contacts", []):
        rows.append((f"contact {c['id']}: CPA", f"{fmt(c['cpa_m'], '.2f', ' m')} (D_b {c['d_b_m']:.0f} m)"))
    if "time_loss_s" in s:
        rows += [
            ("turn t_p", fmt(s["t_p_s"], "", " s")),
            ("heading change", fmt(s["heading_change_deg"], "", " deg")),
            ("time loss", fmt(s["time_loss_s"], "", " s")),
        ]
    rows += [
        (f"turn point {i + 1} ({w['north_m']:.0f}, {w['east_m']:.0f})", f"closest {w['closest_m']:.2f} m")
        for i, w in enumerate(s["waypoints"])
    ]
    width = max(len(r[0]) for r in rows)
    print("-" * (width + 24))
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    print("-" * (width + 24))
