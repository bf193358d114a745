"""The UKWIAL SITL: vehicle dynamics plus emulated devices, seen by the autopilot only through the buses.

``Simulator`` is the pure-ish core (state, RNG and device emulation, no I/O). ``SitlRunner`` is the
shell: CAN port, DVL server, truth log and the clock. Two clocks:

- realtime: one tick per 1/tick_hz of wall time;
- lockstep: after publishing the AHRS frame of a tick the runner waits (up to
  ``lockstep_timeout_s``) for the autopilot's RawCommand, then advances. The clock holds at zero
  until the autopilot's first command (re-sending the AHRS frame, its cue), as a lockstep SITL waits
  for its flight controller: a slow autopilot start must not let the contacts run on alone. Once
  engaged, when no command comes it free-runs until commands return, so the ESC timeouts play out in
  simulated time.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import dronecan
import numpy as np

from drivers import strict_json
from drivers.ahrs import AhrsSample, ahrs_solution
from drivers.canbus import DroneCANPort, data_type_id
from drivers.dvl import DvlDeadReckoning, DvlVelocity, dead_reckoning_report, velocity_report
from drivers.thrusters import ESC_COUNT, ThrusterLayout
from sitl.battery import Battery
from sitl.can_nodes import SitlNodes
from sitl.contacts import ContactState, contact_state
from sitl.devices import AhrsNoise, DvlServer, EscNode
from sitl.model import VehicleModel, initial_state, rk4_step, saturate_thrust
from sitl.scenario import Scenario
from sitl.sonar import SonarServer

log = logging.getLogger(__name__)


RAW_COMMAND_DTID = data_type_id(dronecan.uavcan.equipment.esc.RawCommand)


@dataclass
class Simulator:
    """Vehicle state and device emulation, advanced by :meth:`advance`."""

    scenario: Scenario
    model: VehicleModel
    layout: ThrusterLayout = field(default_factory=ThrusterLayout)
    t_s: float = 0.0
    x: np.ndarray = field(init=False)
    escs: list[EscNode] = field(init=False)
    rng: np.random.Generator = field(init=False)
    ahrs_noise: AhrsNoise = field(init=False)
    B: np.ndarray = field(init=False)
    _dr: np.ndarray = field(init=False)
    _future_stamp_sent: bool = False
    battery: Battery | None = field(init=False)

    def __post_init__(self) -> None:
        s = self.scenario
        self.x = initial_state(
            s.vehicle.north_m, s.vehicle.east_m, math.radians(s.vehicle.heading_deg), s.vehicle.speed_mps
        )
        e = s.escs
        self.escs = [
            EscNode(
                i, command_index=e.index[i] if e.index else i, reversed=bool(e.direction and e.direction[i])
            )
            for i in range(ESC_COUNT)
        ]
        self.rng = np.random.default_rng(s.sim.seed)
        a = s.sensors.ahrs
        self.ahrs_noise = AhrsNoise(
            heading_noise_rad=math.radians(a.heading_noise_deg),
            heading_bias_rad=math.radians(a.heading_bias_deg) * float(self.rng.choice([-1.0, 1.0])),
            gyro_noise_radps=math.radians(a.gyro_noise_dps),
            gyro_bias_radps=math.radians(a.gyro_bias_dps) * float(self.rng.choice([-1.0, 1.0])),
        )
        self.B = self.layout.matrix()
        self._dr = np.zeros(2)
        self.battery = Battery(s.sensors.battery) if s.sensors.battery.enabled else None

    @property
    def dt_s(self) -> float:
        return 1.0 / self.scenario.sim.tick_hz

    def command(self, commands: list[int]) -> None:
        for esc in self.escs:
            esc.accept_raw(commands, self.t_s)

    def thrust_demand_n(self) -> np.ndarray:
        timeout = self.model.thrusters.command_timeout_s
        demand = [
            self.escs[t.esc_index].thrust_demand_n(self.t_s, timeout, self.layout)
            for t in self.layout.thrusters
        ]
        return saturate_thrust(np.array(demand), self.layout)

    def advance(self) -> None:
        """One tick of the dynamics (RK4 substeps), the ESC commands held over it."""
        demand = self.thrust_demand_n()
        n = max(1, round(self.dt_s / self.scenario.sim.physics_dt_s))
        h = self.dt_s / n
        for _ in range(n):
            self.x = rk4_step(self.x, demand, h, self.model, self.B)
        # The DVL's own dead reckoning integrates its measured velocity with its heading.
        psi = self.x[2]
        self._dr += self.dt_s * np.array(
            [
                math.cos(psi) * self.x[3] - math.sin(psi) * self.x[4],
                math.sin(psi) * self.x[3] + math.cos(psi) * self.x[4],
            ]
        )
        if self.battery is not None:
            self.battery.step(self.x[6:10], self.dt_s)
        self.t_s += self.dt_s

    def ahrs(self) -> AhrsSample:
        heading, rate = self.ahrs_noise.measure(float(self.x[2]), float(self.x[5]), self.rng)
        reset = self.scenario.sensors.ahrs.clock_reset_at_s
        stamp = self.t_s - reset if 0.0 <= reset <= self.t_s else self.t_s
        return AhrsSample(stamp_s=stamp, heading_rad=heading, yaw_rate_radps=rate)

    def dvl_velocity(self) -> DvlVelocity:
        sigma = self.scenario.sensors.dvl.noise_mps
        valid = bool(self.rng.random() >= self.scenario.sensors.dvl.dropout_probability)
        vx, vy = (float(v) + float(self.rng.normal(0.0, sigma)) for v in self.x[3:5])
        future = self.scenario.sensors.dvl.future_stamp_at_s
        stamp = self.t_s
        if 0.0 <= future <= self.t_s and not self._future_stamp_sent:
            self._future_stamp_sent = True
            stamp += 600.0
        return DvlVelocity(
            stamp_s=stamp,
            vx_mps=vx if valid else 0.0,
            vy_mps=vy if valid else 0.0,
            vz_mps=float(self.rng.normal(0.0, sigma)),
            fom_mps=sigma * 2.0 if valid else 1.0,
            valid=valid,
            altitude_m=self.scenario.sensors.dvl.altitude_m,
        )

    def dvl_dead_reckoning(self) -> DvlDeadReckoning:
        return DvlDeadReckoning(
            stamp_s=self.t_s,
            x_m=float(self._dr[0]),
            y_m=float(self._dr[1]),
            z_m=0.0,
            std_m=0.01 * self.t_s**0.5,
            yaw_rad=float(self.x[2]),
        )

    def thrust_n(self) -> np.ndarray:
        return self.x[6:10].copy()

    def contacts(self) -> list[ContactState]:
        return [contact_state(c, self.t_s) for c in self.scenario.contacts]

    def truth(self) -> dict[str, Any]:
        """A ground-truth log line: NED, heading clockwise from north."""
        return {
            "t_s": round(self.t_s, 4),
            "own": {
                "north_m": float(self.x[0]),
                "east_m": float(self.x[1]),
                "heading_rad": float(self.x[2]),
                "u_mps": float(self.x[3]),
                "v_mps": float(self.x[4]),
                "r_radps": float(self.x[5]),
            },
            "thrust_n": [round(float(f), 2) for f in self.x[6:10]],
            "contacts": [
                {
                    "id": c.id,
                    "north_m": c.north_m,
                    "east_m": c.east_m,
                    "course_rad": c.course_rad,
                    "speed_mps": c.speed_mps,
                }
                for c in self.contacts()
            ],
        }


@dataclass
class SitlRunner:
    """Connects a :class:`Simulator` to the CAN bus and the DVL socket, and owns the clock."""

    sim: Simulator
    can_port: DroneCANPort
    dvl: DvlServer | None
    truth_log: IO[str] | None = None
    sonar: SonarServer | None = None
    commands_received: int = 0
    ticks: int = 0
    nodes: SitlNodes = field(init=False)
    _absent: bool = True
    _sonar_silent: bool = False  # the scenario's sonar outage under way

    def __post_init__(self) -> None:
        # Each device is its own DroneCAN node on the one bus.
        self.nodes = SitlNodes(self.can_port, self.sim.scenario, self.sim.escs)

    def _every(self, rate_hz: float) -> bool:
        period = max(1, round(self.sim.scenario.sim.tick_hz / rate_hz))
        return self.ticks % period == 0

    def absorb_commands(self, timeout_s: float = 0.0) -> bool:
        """Read the bus; apply RawCommands. True when at least one arrived."""
        got = False
        deadline = time.monotonic() + timeout_s
        while True:
            wait = max(0.0, deadline - time.monotonic()) if not got else 0.0
            received = self.nodes.poll(self.sim.t_s, timeout_s=wait)
            for r in received:
                if r.data_type_id == RAW_COMMAND_DTID:
                    self.sim.command([int(c) for c in r.payload.cmd])
                    self.commands_received += 1
                    got = True
            if got or time.monotonic() >= deadline:
                return got

    def publish(self) -> None:
        """Send this tick's sensor frames and telemetry, and the truth line when due."""
        sim = self.sim
        if self.dvl is not None:
            self.dvl.accept()
            spec = sim.scenario.sensors.dvl
            if self._every(spec.rate_hz):
                self.dvl.send(
                    velocity_report(sim.dvl_velocity(), transmit_s=sim.t_s, sigma_mps=spec.noise_mps)
                )
            if self._every(spec.dead_reckoning_rate_hz):
                self.dvl.send(dead_reckoning_report(sim.dvl_dead_reckoning()))
        if self._every(10.0):
            thrust = sim.thrust_n()
            by_esc = {t.esc_index: float(thrust[i]) for i, t in enumerate(sim.layout.thrusters)}
            for esc in sim.escs:
                status = esc.status(by_esc.get(esc.esc_index, 0.0), sim.model.thrusters, sim.layout, 0.1)
                self.nodes.broadcast_status(esc, status)
        if self.truth_log is not None and self._every(sim.scenario.sim.truth_rate_hz):
            self.truth_log.write(strict_json.dumps(sim.truth()) + "\n")
            self.truth_log.flush()  # readers (tests, plots) follow the log live
        if sim.battery is not None and self._every(sim.battery.spec.rate_hz):
            self.nodes.broadcast_battery(sim.battery.info())
        if self.sonar is not None:
            silent = sim.scenario.sensors.sonar.silent_at(sim.t_s)
            if silent != self._sonar_silent:  # the scenario's outage begins or ends
                self._sonar_silent = silent
                if silent:
                    self.sonar.close()
                else:
                    self.sonar.open()
            self.sonar.serve(sim.t_s, sim.x[0:3].copy(), sim.contacts())
        # The AHRS frame goes last: in lockstep it is the autopilot's cue to compute this tick's command.
        self._cue()

    def _cue(self) -> None:
        sim = self.sim
        self.nodes.broadcast_ahrs(ahrs_solution(sim.ahrs()))

    def tick(self, *, lockstep: bool) -> None:
        self.publish()
        if lockstep:
            got = self.absorb_commands(0.0 if self._absent else self.sim.scenario.sim.lockstep_timeout_s)
            if got and self._absent:
                log.info("autopilot commands arriving: lockstep engaged at t=%.2f s", self.sim.t_s)
            elif not got and not self._absent:
                log.warning("no command from the autopilot: free-running at t=%.2f s", self.sim.t_s)
            self._absent = not got
        else:
            self.absorb_commands(0.0)
        self.sim.advance()
        self.ticks += 1

    def _wait_for_autopilot(self, should_stop: Callable[[], bool], resend_s: float = 0.05) -> bool:
        """Tick 0 of the lockstep clock, its wait for a command held until the first one comes."""
        self.publish()
        while not self.absorb_commands(resend_s):
            if should_stop():
                return False
            self._cue()
        log.info("autopilot commands arriving: lockstep engaged at t=%.2f s", self.sim.t_s)
        self._absent = False
        self.sim.advance()
        self.ticks += 1
        return True

    def run(self, *, lockstep: bool, should_stop: Callable[[], bool] = lambda: False) -> dict[str, float]:
        """Run to the scenario's duration; returns wall time and the real-time factor."""
        start = time.monotonic()
        dt = self.sim.dt_s
        n_ticks = round(self.sim.scenario.sim.duration_s / dt)
        if lockstep and self.ticks == 0 and not self._wait_for_autopilot(should_stop):
            return {"sim_time_s": 0.0, "wall_time_s": time.monotonic() - start, "realtime_factor": 0.0}
        while self.ticks < n_ticks and not should_stop():
            self.tick(lockstep=lockstep)
            if not lockstep:
                lag = start + self.ticks * dt - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
        wall = time.monotonic() - start
        return {
            "sim_time_s": self.sim.t_s,
            "wall_time_s": wall,
            "realtime_factor": self.sim.t_s / max(wall, 1e-9),
        }

    def close(self) -> None:
        if self.dvl is not None:
            self.dvl.close()
        if self.sonar is not None:
            self.sonar.close()
        if self.truth_log is not None:
            self.truth_log.close()
        self.can_port.close()


def open_truth_log(path: str | Path | None) -> IO[str] | None:
    if path is None:
        return None
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return open(path, "w", buffering=1 << 16)
