"""The vehicle core: modes, arming, setpoints, and one control cycle from navigation to thruster commands.

No clock, no sockets: the shell passes the vehicle time (the AHRS timestamp) and the MAVLink messages
it received (``autopilot.commands``), and sends what comes back. Guidance in AUTO hands control a
:class:`autopilot.setpoint.Setpoint`, the same one a companion computer's SET_POSITION_TARGET_LOCAL_NED
gives in GUIDED; MAVLink is decoded at the edge.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import astuple, dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import commands
from autopilot.allocation import Allocation, Allocator
from autopilot.avoidance.manoeuvre import Avoidance
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.threats import threats_from
from autopilot.avoidance.types import Command, Limits, OwnMotion
from autopilot.commands import PilotInput
from autopilot.control import Controller, ControlParams, Demand
from autopilot.guidance import GuidanceOutput, GuidanceParams, TrackGuidance, leg_geometry
from autopilot.modes import MODES, Mode
from autopilot.pilot_modes import pilot_demand
from autopilot.setpoint import Setpoint, body_velocity
from autopilot.sonar_steering import sector_centre
from drivers.thrusters import ESC_COUNT, ThrusterLayout, thrust_to_command
from estimation.contacts import ContactEstimate
from estimation.navigation import OwnShip

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FailsafeParams:
    velocity_setpoint_timeout_s: float = 3.0  # ArduSub's GUIDED velocity timeout
    attitude_setpoint_timeout_s: float = 1.0
    pilot_input_timeout_s: float = 1.0
    althold_attitude_timeout_s: float = 5.0  # ArduSub's ALT_HOLD attitude target

    def validate(self) -> None:
        if min(astuple(self)) <= 0:
            raise ValueError("timeouts must be positive")


@dataclass(frozen=True)
class CoreParams:
    system_id: int = 1
    component_id: int = 1
    control: ControlParams = field(default_factory=ControlParams)
    guidance: GuidanceParams = field(default_factory=GuidanceParams)
    failsafe: FailsafeParams = field(default_factory=FailsafeParams)
    layout: ThrusterLayout = field(default_factory=ThrusterLayout)
    avoidance: AvoidanceParams = field(default_factory=AvoidanceParams)


@dataclass(frozen=True)
class CycleOutput:
    stamp_s: float
    esc_commands: list[int]
    allocation: Allocation
    wrench_demand: np.ndarray
    demand: Demand | None
    setpoint: Setpoint | None
    cross_track_m: float | None
    leg_index: int | None
    avoidance: Command | None = None  # what avoidance made of guidance's setpoint (AUTO)


@dataclass
class HoldTarget:
    north_m: float
    east_m: float
    heading_rad: float


class VehicleCore:
    """Mode logic and the control cycle; see module docstring."""

    def __init__(self, params: CoreParams, track: list[tuple[float, float]] | None = None) -> None:
        self.params = params
        self.track: list[tuple[float, float]] = list(track or [])
        self.mode = Mode.MANUAL
        self.armed = False
        self.controller = Controller(params.control)
        self.allocator = Allocator(params.layout)
        self.guidance: TrackGuidance | None = None
        self.external: Setpoint | None = None
        self.hold: HoldTarget | None = None
        self.pilot: PilotInput | None = None
        self.cruise_speed_mps = params.guidance.cruise_speed_mps
        self._base_cruise_mps = params.guidance.cruise_speed_mps
        self.start_index = 0
        self.yaw_target_rad: float | None = None  # CONDITION_YAW in GUIDED
        self.contacts: list[ContactEstimate] = []  # confirmed contacts, refreshed by the shell each cycle
        self.avoidance = self._new_avoidance(params)
        self.own: OwnShip | None = None
        self.events: list[tuple[int, str]] = []  # (MAV_SEVERITY, text) for STATUSTEXT
        self.reached: list[int] = []
        self.rejected: Counter[str] = Counter()
        self.last_stamp_s: float | None = None
        self.guided_holding = False
        self.arming_check: Callable[[], tuple[int, str] | None] = lambda: None  # outside the core

    # ---- configuration and mission --------------------------------------------------------------
    def apply_params(self, params: CoreParams) -> None:
        """New gains and limits (a PARAM_SET); controller state and the track progress are kept."""
        self.params = params
        self.controller.params = params.control
        self.avoidance.configure(params.avoidance, self._new_avoidance(params).limits)
        if self.guidance is not None:
            self.guidance.params = params.guidance
        if self.cruise_speed_mps == self._base_cruise_mps:
            self.cruise_speed_mps = params.guidance.cruise_speed_mps
        self._base_cruise_mps = params.guidance.cruise_speed_mps

    def set_track(self, points: list[tuple[float, float]]) -> None:
        """A new preset track (a mission upload). In AUTO the vehicle starts it from where it is."""
        self.track = list(points)
        if self.mode == Mode.AUTO:
            if self.track and self.own is not None:
                self.start_track(0)
            else:
                self.guidance = None
                self.hold = None

    def set_current(self, index: int) -> bool:
        """Steer to turn point ``index`` next (MISSION_SET_CURRENT). The item already flown to is kept
        as it is: restarting it would reset avoidance, and a repeated request would keep it planning."""
        if not 0 <= index < len(self.track):
            return False
        if self.mode == Mode.AUTO and self.own is not None and index != self.active_index:
            self.start_track(index)
        self.start_index = index
        return True

    def start_track(self, index: int) -> None:
        o = self.own
        assert o is not None
        self.guidance = TrackGuidance(self.track, (o.north_m, o.east_m), self.params.guidance, index=index)
        if index > 0:
            self.guidance.origin = self.track[index - 1]
        self.reached = []
        self.avoidance.reset()

    @property
    def active_index(self) -> int | None:
        if self.mode != Mode.AUTO or self.guidance is None or self.guidance.complete:
            return None
        return self.guidance.index

    def sonar_centre_rad(
        self,
        own: OwnShip,
        steer: str = "track",
        half_sector_rad: float = math.radians(60.0),
        range_m: float = 120.0,
        tentative: Sequence[tuple[float, float]] = (),
        keep_bow: bool = True,
        look_back: bool = False,
    ) -> float:
        """Where the sonar's sector should look, off the bow (``autopilot.sonar_steering.sector_centre``);
        ``tentative``: the (bearing, distance) of tentative tracks not yet looked at again."""
        index = self.active_index
        along: float | None = None
        if index is not None and self.guidance is not None:
            start = self.guidance.origin if index == 0 else self.guidance.points[index - 1]
            goal = self.guidance.points[index]
            course = math.atan2(goal[1] - start[1], goal[0] - start[0])
            along = math.remainder(course - own.heading_rad, 2 * math.pi)
        sweep = (tentative, keep_bow, look_back)
        return sector_centre(steer, own.heading_rad, along, self.contacts, half_sector_rad, range_m, *sweep)

    # ---- events -------------------------------------------------------------------------------
    def announce(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """An event for the ground stations (STATUSTEXT, 50 characters) and the log."""
        log.info("%s", text)
        self.events.append((severity, text[:50]))

    def take_events(self) -> list[tuple[int, str]]:
        out, self.events = self.events, []
        return out

    # ---- commands -----------------------------------------------------------------------------
    def _nav_ok(self) -> bool:
        return self.own is not None and self.own.healthy

    def arm(self, arm: bool, force: bool = False) -> tuple[int, str]:
        if not arm and self.armed:
            self.armed = False
            self.announce("Disarmed")
        if not arm or self.armed:
            return mavlink.MAV_RESULT_ACCEPTED, ""
        if self.own is None and not force:
            return mavlink.MAV_RESULT_DENIED, "Arm: no AHRS"
        if not force and (block := self.arming_check()) is not None:
            return block
        if MODES[self.mode].needs_position and not self._nav_ok() and not force:
            return mavlink.MAV_RESULT_DENIED, "Arm: navigation not healthy"
        self.armed = True
        self.controller.reset(*self._body_velocity())
        self.announce("Armed")
        return mavlink.MAV_RESULT_ACCEPTED, ""

    def _body_velocity(self) -> tuple[float, float, float]:
        o = self.own
        return (o.u_mps, o.v_mps, o.yaw_rate_radps) if o is not None else (0.0, 0.0, 0.0)

    def set_mode(self, number: int) -> tuple[int, str]:
        try:
            mode = Mode(number)
        except ValueError:
            return mavlink.MAV_RESULT_DENIED, f"Mode {number} not supported"
        info = MODES[mode]
        if info.needs_position and not self._nav_ok():
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, f"{mode.name}: navigation not healthy"
        if info.needs_track and not self.track:
            return mavlink.MAV_RESULT_DENIED, f"{mode.name}: no track"
        if mode == self.mode:
            return mavlink.MAV_RESULT_ACCEPTED, ""
        self.mode = mode
        o = self.own
        self.hold = HoldTarget(o.north_m, o.east_m, o.heading_rad) if o is not None else None
        self.external = None
        self.guided_holding = False
        self.yaw_target_rad = None
        if mode == Mode.AUTO and o is not None:
            self.start_track(self.start_index)
        self.announce(f"Mode {mode.name}")
        return mavlink.MAV_RESULT_ACCEPTED, ""

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> list[mavlink.MAVLink_message]:
        """Act on one received message; return the replies to send (``autopilot.commands``)."""
        return commands.handle(self, msg, now_s)

    # ---- the control cycle --------------------------------------------------------------------
    @staticmethod
    def _new_avoidance(params: CoreParams) -> Avoidance:
        c = params.control
        limits = Limits(math.radians(c.yaw_rate_limit_dps), math.radians(c.yaw_accel_limit_dps2))
        return Avoidance(params.avoidance, limits)

    def _avoid(self, g: GuidanceOutput, own: OwnShip, now_s: float) -> Command:
        """Avoidance constrains guidance's setpoint by the contacts (course, yaw rate and speed)."""
        p = self.params.avoidance
        threats = threats_from(self.contacts, p)
        assert self.guidance is not None
        goal = self.guidance.points[g.leg_index]
        start = self.guidance.origin if g.leg_index == 0 else self.guidance.points[g.leg_index - 1]
        leg = leg_geometry(start, goal, own.north_m, own.east_m)
        if p.return_horizon_m > 0 and leg.length_m - leg.along_m > p.return_horizon_m:
            # Rejoin the track this far ahead rather than at the end of a long leg.
            along = max(0.0, leg.along_m) + p.return_horizon_m
            goal = (
                start[0] + along * math.cos(leg.course_rad),
                start[1] + along * math.sin(leg.course_rad),
            )
        motion = OwnMotion(own.north_m, own.east_m, own.heading_rad, own.speed_mps, own.yaw_rate_radps)
        cmd = self.avoidance.step(now_s, motion, g.course_rad, g.speed_mps, goal, g.cross_track_m, threats)
        for text in self.avoidance.events:
            self.announce(text)
        self.avoidance.events.clear()
        return cmd

    def _hold_demand(self, own: OwnShip) -> Demand:
        if self.hold is None:
            self.hold = HoldTarget(own.north_m, own.east_m, own.heading_rad)
        c = self.params.control
        en, ee = self.hold.north_m - own.north_m, self.hold.east_m - own.east_m
        vn, ve = c.position_kp * en, c.position_kp * ee
        speed = math.hypot(vn, ve)
        if speed > c.hold_speed_limit_mps:
            vn, ve = vn * c.hold_speed_limit_mps / speed, ve * c.hold_speed_limit_mps / speed
        ch, sh = math.cos(own.heading_rad), math.sin(own.heading_rad)
        return Demand(
            surge_mps=ch * vn + sh * ve, sway_mps=-sh * vn + ch * ve, heading_rad=self.hold.heading_rad
        )

    def _setpoint_demand(self, sp: Setpoint, own: OwnShip) -> Demand:
        vx, vy = sp.vx_mps or 0.0, sp.vy_mps or 0.0
        if not sp.body_frame:
            ch, sh = math.cos(own.heading_rad), math.sin(own.heading_rad)
            vx, vy = ch * vx + sh * vy, -sh * vx + ch * vy
        return Demand(surge_mps=vx, sway_mps=vy, heading_rad=sp.heading_rad, yaw_rate_radps=sp.yaw_rate_radps)

    def _pilot(self, now_s: float) -> PilotInput:
        p = self.pilot
        if p is None or now_s - p.stamp_s > self.params.failsafe.pilot_input_timeout_s:
            return PilotInput(now_s, 0.0, 0.0, 0.0)
        return p

    def step(self, own: OwnShip, now_s: float) -> CycleOutput:
        """One control cycle at vehicle time ``now_s``."""
        dt = 0.02 if self.last_stamp_s is None else now_s - self.last_stamp_s
        self.last_stamp_s = now_s
        self.own = own
        setpoint: Setpoint | None = None
        demand: Demand | None = None
        avoid: Command | None = None
        cross = leg = None
        wrench = np.zeros(3)
        if self.mode in (Mode.AUTO, Mode.GUIDED, Mode.POSHOLD) and not own.healthy:
            # No position: fall back to heading hold at zero speed, as ArduSub drops to a non-GPS mode.
            self.announce("Navigation lost: STABILIZE", mavlink.MAV_SEVERITY_CRITICAL)
            self.mode = Mode.STABILIZE
            self.hold = HoldTarget(own.north_m, own.east_m, own.heading_rad)
        if self.mode == Mode.AUTO and self.guidance is not None:
            g = self.guidance.step(own.north_m, own.east_m, self.cruise_speed_mps)
            for i in g.reached:
                self.reached.append(i)
                self.announce(f"Reached turn point {i + 1}")
                if self.guidance.complete:
                    self.announce("Track complete: holding")
                    last = self.track[-1]
                    self.hold = HoldTarget(last[0], last[1], own.heading_rad)
            if g.complete:
                demand = self._hold_demand(own)
            else:
                cross, leg = g.cross_track_m, g.leg_index
                avoid = self._avoid(g, own, now_s)
                setpoint = body_velocity(
                    now_s,
                    surge_mps=avoid.speed_mps,
                    heading_rad=avoid.heading_rad,
                    yaw_rate_radps=avoid.yaw_rate_radps,
                )
                demand = self._setpoint_demand(setpoint, own)
        elif self.mode == Mode.GUIDED:
            sp = self.external
            if sp is not None:
                limit = (
                    self.params.failsafe.velocity_setpoint_timeout_s
                    if sp.kind == "velocity"
                    else self.params.failsafe.attitude_setpoint_timeout_s
                )
                if now_s - sp.stamp_s > limit:
                    self.announce("GUIDED: setpoint timeout, holding", mavlink.MAV_SEVERITY_WARNING)
                    self.guided_holding = True
                    self.external = None
                    self.hold = HoldTarget(own.north_m, own.east_m, own.heading_rad)
                    sp = None
            if sp is None:
                demand = self._hold_demand(own)
            else:
                setpoint = sp
                demand = self._setpoint_demand(sp, own)
                if (
                    demand.heading_rad is None
                    and demand.yaw_rate_radps is None
                    and self.yaw_target_rad is not None
                ):
                    demand = Demand(demand.surge_mps, demand.sway_mps, self.yaw_target_rad)
        elif self.mode == Mode.POSHOLD:
            demand = self._hold_demand(own)
        elif self.mode in (Mode.STABILIZE, Mode.ALT_HOLD):
            if self.hold is None:
                self.hold = HoldTarget(own.north_m, own.east_m, own.heading_rad)
            fs = self.params.failsafe
            target = self.external if self.mode == Mode.ALT_HOLD else None
            p = pilot_demand(
                self._pilot(now_s), self.hold.heading_rad, own.heading_rad, self.params.control,
                target=target, target_timeout_s=fs.althold_attitude_timeout_s, now_s=now_s,
            )  # fmt: skip
            if p.target_expired:
                self.external = None
                self.announce("ALT_HOLD: attitude target timeout, holding", mavlink.MAV_SEVERITY_WARNING)
            self.hold.heading_rad, demand = p.hold_heading_rad, p.demand
        if not self.armed:
            self.controller.reset(own.u_mps, own.v_mps, own.yaw_rate_radps)
            alloc = self.allocator.allocate(np.zeros(3))
            return CycleOutput(now_s, [0] * ESC_COUNT, alloc, wrench, demand, setpoint, cross, leg, avoid)
        if self.mode == Mode.MANUAL:
            pilot = self._pilot(now_s)
            lay = self.params.layout
            full = lay.count * lay.max_forward_n * math.cos(math.pi / 4)
            wrench = np.array([pilot.x * full, pilot.y * full, pilot.r * full * 0.53])
        elif demand is not None:
            wrench = self.controller.step(
                demand,
                heading_rad=own.heading_rad,
                u_mps=own.u_mps,
                v_mps=own.v_mps,
                r_radps=own.yaw_rate_radps,
                dt_s=dt,
            )
        alloc = self.allocator.allocate(wrench)
        commands = [0] * ESC_COUNT
        for t, f in zip(self.params.layout.thrusters, alloc.thrust_n, strict=True):
            commands[t.esc_index] = thrust_to_command(float(f), self.params.layout)
        return CycleOutput(now_s, commands, alloc, wrench, demand, setpoint, cross, leg, avoid)
