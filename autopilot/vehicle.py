"""The vehicle core: modes, arming, setpoints, and one control cycle from navigation to thruster commands.

No clock, no sockets: the shell passes the vehicle time (the AHRS timestamp) and the MAVLink messages
it received, and sends what comes back. Guidance in AUTO produces the same
``SET_POSITION_TARGET_LOCAL_NED`` objects a companion computer sends in GUIDED, and both reach control
through :func:`autopilot.setpoint.from_mavlink`.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.allocation import Allocation, Allocator
from autopilot.avoidance.manoeuvre import Avoidance
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.threats import threats_from
from autopilot.avoidance.types import Command, Limits, OwnMotion
from autopilot.control import Controller, ControlParams, Demand
from autopilot.guidance import GuidanceOutput, GuidanceParams, TrackGuidance, leg_geometry
from autopilot.modes import MODES, Mode
from autopilot.setpoint import Setpoint, SetpointError, from_mavlink, velocity_setpoint
from autopilot.sonar_steering import watch_centre
from drivers.thrusters import ESC_COUNT, ThrusterLayout, thrust_to_command
from estimation.angles import wrap
from estimation.navigation import OwnShip
from estimation.tracker import ContactEstimate

log = logging.getLogger(__name__)

ARM_FORCE_MAGIC = 21196


@dataclass(frozen=True)
class FailsafeParams:
    velocity_setpoint_timeout_s: float = 3.0  # ArduSub's GUIDED velocity timeout
    attitude_setpoint_timeout_s: float = 1.0
    pilot_input_timeout_s: float = 1.0

    def validate(self) -> None:
        if (
            min(
                self.velocity_setpoint_timeout_s, self.attitude_setpoint_timeout_s, self.pilot_input_timeout_s
            )
            <= 0
        ):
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


@dataclass
class PilotInput:
    stamp_s: float
    x: float  # -1..1 forward
    y: float  # -1..1 starboard
    r: float  # -1..1 yaw right


def command_long_from_int(m: mavlink.MAVLink_command_int_message) -> mavlink.MAVLink_command_long_message:
    """COMMAND_INT carries the same commands with x, y as integers (degE7 or local)."""
    out = mavlink.MAVLink_command_long_message(
        m.target_system,
        m.target_component,
        m.command,
        0,
        m.param1,
        m.param2,
        m.param3,
        m.param4,
        float(m.x),
        float(m.y),
        m.z,
    )
    out._header = m._header  # keep the sender's ids for the acknowledgement
    return out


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
        self._guided_holding = False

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
                self._start_track(0)
            else:
                self.guidance = None
                self.hold = None

    def set_current(self, index: int) -> bool:
        """Steer to turn point ``index`` next (MISSION_SET_CURRENT)."""
        if not 0 <= index < len(self.track):
            return False
        if self.mode == Mode.AUTO and self.own is not None:
            self._start_track(index)
        self.start_index = index
        return True

    def _start_track(self, index: int) -> None:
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
    ) -> float:
        """Where the sonar's sector should look, off the bow. "track": along the leg being followed
        in AUTO (contacts that threaten the track come from there, whichever way avoidance has turned
        the bow), else dead ahead. "watch": the bow in the sector, turned towards the confirmed
        contacts that close (``autopilot.sonar_steering``), and as far as they leave free towards
        the leg in AUTO. "bow": dead ahead."""
        if steer == "bow":
            return 0.0
        index = self.active_index
        along: float | None = None
        if index is not None and self.guidance is not None:
            start = self.guidance.origin if index == 0 else self.guidance.points[index - 1]
            goal = self.guidance.points[index]
            course = math.atan2(goal[1] - start[1], goal[0] - start[0])
            along = math.remainder(course - own.heading_rad, 2 * math.pi)
        if steer == "watch":
            return watch_centre(own.heading_rad, self.contacts, half_sector_rad, range_m, leg_rad=along)
        if along is None:
            return 0.0
        # The bow stays inside the sector (5 deg in): turned far off the track by avoidance, the
        # vehicle must still see where it is going.
        reach = max(0.0, half_sector_rad - math.radians(5.0))
        return max(-reach, min(reach, along))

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
        if not arm:
            if self.armed:
                self.armed = False
                self.announce("Disarmed")
            return mavlink.MAV_RESULT_ACCEPTED, ""
        if self.armed:
            return mavlink.MAV_RESULT_ACCEPTED, ""
        if self.own is None and not force:
            return mavlink.MAV_RESULT_DENIED, "Arm: no AHRS"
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
        self._guided_holding = False
        self.yaw_target_rad = None
        if mode == Mode.AUTO and o is not None:
            self._start_track(self.start_index)
        self.announce(f"Mode {mode.name}")
        return mavlink.MAV_RESULT_ACCEPTED, ""

    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        target = getattr(msg, "target_system", 0)
        comp = getattr(msg, "target_component", 0)
        ok = target in (0, self.params.system_id) and comp in (0, self.params.component_id)
        if not ok:
            self.rejected["other_target"] += 1
        return ok

    def handle(self, msg: mavlink.MAVLink_message, now_s: float) -> list[mavlink.MAVLink_message]:
        """Act on one received message; return the replies to send."""
        kind = msg.get_type()
        if kind == "COMMAND_INT":
            msg = command_long_from_int(msg)
            kind = "COMMAND_LONG"
        if kind == "COMMAND_LONG":
            if not self._for_us(msg):
                return []
            return [self._command(msg)]
        if kind == "SET_MODE":
            if msg.target_system != self.params.system_id:
                self.rejected["other_target"] += 1
                return []
            _, reason = self.set_mode(int(msg.custom_mode))
            if reason:
                self.announce(reason, mavlink.MAV_SEVERITY_WARNING)
            return []
        if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_ATTITUDE_TARGET"):
            if not self._for_us(msg):
                return []
            if self.mode != Mode.GUIDED:
                self.rejected["setpoint_not_guided"] += 1
                return []
            try:
                sp = from_mavlink(msg, now_s)
            except SetpointError as err:
                self.rejected["bad_setpoint"] += 1
                log.debug("setpoint rejected: %s", err)
                return []
            if sp.kind == "attitude" and self.external is not None and self.external.kind == "velocity":
                # An attitude target steers; the velocity part of the last velocity target still holds.
                sp = Setpoint(
                    stamp_s=now_s,
                    kind="attitude",
                    vx_mps=self.external.vx_mps,
                    vy_mps=self.external.vy_mps,
                    body_frame=self.external.body_frame,
                    heading_rad=sp.heading_rad,
                    yaw_rate_radps=sp.yaw_rate_radps,
                    source_system=sp.source_system,
                )
            self.external = sp
            if self._guided_holding:
                self._guided_holding = False
                self.announce("GUIDED: setpoints resumed")
            return []
        if kind == "MANUAL_CONTROL":
            if msg.target != self.params.system_id:
                self.rejected["other_target"] += 1
                return []
            vals = [float(msg.x), float(msg.y), float(msg.r)]
            if not all(math.isfinite(v) and abs(v) <= 1000 for v in vals):
                self.rejected["bad_manual_control"] += 1
                return []
            self.pilot = PilotInput(now_s, vals[0] / 1000.0, vals[1] / 1000.0, vals[2] / 1000.0)
            return []
        return []

    def _command(self, msg: mavlink.MAVLink_command_long_message) -> mavlink.MAVLink_message:
        cmd = int(msg.command)
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        reason = ""
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            p1 = params[0]
            if p1 not in (0.0, 1.0):
                result, reason = mavlink.MAV_RESULT_DENIED, "Arm: param1 must be 0 or 1"
            else:
                result, reason = self.arm(p1 == 1.0, force=params[1] == ARM_FORCE_MAGIC)
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not math.isfinite(params[1]) or params[1] != int(params[1]) or not int(params[0]) & 1:
                result, reason = mavlink.MAV_RESULT_DENIED, "Mode: custom mode required"
            else:
                result, reason = self.set_mode(int(params[1]))
        elif cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            speed = params[1]
            if not math.isfinite(speed) or not 0 < speed <= self.params.control.max_speed_mps:
                result, reason = mavlink.MAV_RESULT_DENIED, "Speed out of range"
            else:
                self.cruise_speed_mps = float(speed)
                result = mavlink.MAV_RESULT_ACCEPTED
        elif cmd == mavlink.MAV_CMD_MISSION_START:
            first = int(params[0]) if math.isfinite(params[0]) else -1
            if not self.track:
                result, reason = mavlink.MAV_RESULT_DENIED, "Mission start: no mission"
            elif first not in (0, 1) and not self.set_current(first - 1):
                result, reason = mavlink.MAV_RESULT_DENIED, f"Mission start: no item {first}"
            else:
                if first in (0, 1):
                    self.start_index = 0
                result, reason = self.set_mode(Mode.AUTO)
                if result == mavlink.MAV_RESULT_ACCEPTED and self.own is not None:
                    self._start_track(self.start_index)
        elif cmd == mavlink.MAV_CMD_CONDITION_YAW:
            angle, relative = params[0], params[3]
            if not math.isfinite(angle) or not 0 <= angle <= 360 or self.own is None:
                result, reason = mavlink.MAV_RESULT_DENIED, "Condition yaw: bad angle"
            elif self.mode != Mode.GUIDED:
                result, reason = mavlink.MAV_RESULT_TEMPORARILY_REJECTED, "Condition yaw: GUIDED only"
            else:
                direction = -1.0 if params[2] < 0 else 1.0
                base = self.own.heading_rad if relative else 0.0
                self.yaw_target_rad = wrap(
                    base + direction * math.radians(angle) if relative else math.radians(angle)
                )
                if self.hold is not None:
                    self.hold.heading_rad = self.yaw_target_rad
                result = mavlink.MAV_RESULT_ACCEPTED
        else:
            result, reason = mavlink.MAV_RESULT_UNSUPPORTED, f"Command {cmd} unsupported"
        if reason:
            self.announce(reason, mavlink.MAV_SEVERITY_WARNING)
        return mavlink.MAVLink_command_ack_message(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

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
                msg = velocity_setpoint(
                    surge_mps=avoid.speed_mps,
                    heading_rad=avoid.heading_rad,
                    yaw_rate_radps=avoid.yaw_rate_radps,
                    target_system=self.params.system_id,
                )
                setpoint = from_mavlink(msg, now_s)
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
                    self._guided_holding = True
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
        elif self.mode == Mode.STABILIZE:
            pilot = self._pilot(now_s)
            if self.hold is None:
                self.hold = HoldTarget(own.north_m, own.east_m, own.heading_rad)
            c = self.params.control
            if abs(pilot.r) > 0.05:
                self.hold.heading_rad = own.heading_rad
                demand = Demand(
                    pilot.x * c.max_speed_mps,
                    pilot.y * c.max_speed_mps,
                    None,
                    pilot.r * math.radians(c.yaw_rate_limit_dps),
                )
            else:
                demand = Demand(pilot.x * c.max_speed_mps, pilot.y * c.max_speed_mps, self.hold.heading_rad)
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
