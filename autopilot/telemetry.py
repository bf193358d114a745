"""Vehicle state -> MAVLink messages for ground stations (ArduSub's identity), by pure builders."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.threats import inflated_m
from autopilot.avoidance.types import Command, Phase
from autopilot.battery_failsafe import BatteryReading, battery_status
from autopilot.mission import Origin
from autopilot.modes import MODES, Mode
from autopilot.vehicle import CycleOutput, VehicleCore
from drivers.thrusters import ESC_COUNT, RAW_COMMAND_MAX, EscStatusSample
from estimation.contacts import ContactEstimate
from estimation.navigation import OwnShip

S = mavlink  # short alias for the MAV_SYS_STATUS_SENSOR_* bits
UNKNOWN_U16 = 0xFFFF  # a MAVLink uint16 field "not sent"

VERSION = (0, 1, 0)
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
)


@dataclass(frozen=True)
class Health:
    ahrs: bool
    dvl: bool
    escs: bool
    armed: bool
    control: bool = True  # False from a fault of the control cycle until a cycle runs again
    sonar: bool | None = None  # None: no sonar configured; False: the sonar-loss failsafe declared
    battery: BatteryReading | None = None  # None: no BatteryInfo heard lately


def failing(h: Health) -> bool:
    """A failsafe is in force (HEARTBEAT's CRITICAL, as ArduSub's): no AHRS, a control fault, or no
    position or no sonar while armed."""
    return not h.ahrs or not h.control or (h.armed and (not h.dvl or h.sonar is False))


def heartbeat(mode: Mode, armed: bool, critical: bool = False) -> mavlink.MAVLink_heartbeat_message:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if MODES[mode].holds_heading:
        base |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    else:
        base |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if mode in (Mode.AUTO, Mode.GUIDED):
        base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    if mode == Mode.AUTO:
        base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    status = mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY
    if critical:
        status = mavlink.MAV_STATE_CRITICAL
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(mode), status, 3
    )


def sys_status(
    h: Health, load_fraction: float, drop_rate_comm: int = 0, errors_comm: int = 0
) -> mavlink.MAVLink_sys_status_message:
    sensors = {
        S.MAV_SYS_STATUS_SENSOR_3D_GYRO: h.ahrs,
        S.MAV_SYS_STATUS_SENSOR_3D_MAG: h.ahrs,
        S.MAV_SYS_STATUS_AHRS: h.ahrs,
        S.MAV_SYS_STATUS_SENSOR_VISION_POSITION: h.dvl,  # the DVL's velocity aiding
        S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS: h.escs,
        S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL: h.ahrs and h.control,
        S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION: h.ahrs and h.control,
        S.MAV_SYS_STATUS_SENSOR_YAW_POSITION: h.ahrs and h.control,
        S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL: h.ahrs and h.dvl and h.control,
    }
    if h.battery is not None:
        sensors[S.MAV_SYS_STATUS_SENSOR_BATTERY] = not h.battery.low
    if h.sonar is not None:  # the scanning sonar, as ArduPilot's rangefinders
        sensors[S.MAV_SYS_STATUS_SENSOR_PROXIMITY] = h.sonar
    present = 0
    healthy = 0
    for bit, ok in sensors.items():
        present |= bit
        healthy |= bit if ok else 0
    # No geofence here, and so no breach: like ArduPilot, report the fence bit healthy (ground
    # stations such as MAVProxy announce a "fence breach" otherwise).
    healthy |= S.MAV_SYS_STATUS_GEOFENCE
    enabled = present if h.armed else present & ~S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    load = min(1000, round(load_fraction * 1000))
    # No battery heard: voltage UINT16_MAX, current and remaining -1 ("not sent"), never a made-up value.
    b = h.battery
    mv = UNKNOWN_U16 if b is None else min(UNKNOWN_U16 - 1, round(b.voltage_v * 1000))
    ca = -1 if b is None or b.current_a is None else max(-1, min(32767, round(b.current_a * 100)))
    pct = -1 if b is None or b.remaining_pct is None else b.remaining_pct
    return mavlink.MAVLink_sys_status_message(
        present, enabled, healthy, load, mv, ca, pct, drop_rate_comm, errors_comm, 0, 0, 0, 0
    )


def attitude(own: OwnShip, time_boot_ms: int) -> mavlink.MAVLink_attitude_message:
    return mavlink.MAVLink_attitude_message(
        time_boot_ms, 0.0, 0.0, own.heading_rad, 0.0, 0.0, own.yaw_rate_radps
    )


def local_position(own: OwnShip, time_boot_ms: int) -> mavlink.MAVLink_local_position_ned_message:
    return mavlink.MAVLink_local_position_ned_message(
        time_boot_ms, own.north_m, own.east_m, 0.0, own.v_north_mps, own.v_east_mps, 0.0
    )


def global_position(
    own: OwnShip, origin: Origin, time_boot_ms: int
) -> mavlink.MAVLink_global_position_int_message:
    lat, lon = origin.to_global(own.north_m, own.east_m)
    return mavlink.MAVLink_global_position_int_message(
        time_boot_ms,
        round(lat * 1e7),
        round(lon * 1e7),
        0,
        0,
        round(own.v_north_mps * 100),
        round(own.v_east_mps * 100),
        0,
        round(heading_deg(own) * 100) % 36000,
    )


def home_position(origin: Origin) -> mavlink.MAVLink_home_position_message:
    return mavlink.MAVLink_home_position_message(
        round(origin.lat_deg * 1e7),
        round(origin.lon_deg * 1e7),
        0,
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
    )


def vfr_hud(own: OwnShip, cycle: CycleOutput | None, max_thrust_n: float) -> mavlink.MAVLink_vfr_hud_message:
    throttle = 0
    if cycle is not None:
        throttle = min(100, round(100 * float(abs(cycle.allocation.thrust_n).mean()) / max_thrust_n))
    return mavlink.MAVLink_vfr_hud_message(
        own.speed_mps, own.speed_mps, round(heading_deg(own)) % 360, throttle, 0.0, 0.0
    )


def nav_controller_output(
    own: OwnShip, cycle: CycleOutput | None, target: tuple[float, float] | None
) -> mavlink.MAVLink_nav_controller_output_message:
    bearing = round(heading_deg(own))
    target_bearing, dist = bearing, 0
    if cycle is not None and cycle.setpoint is not None and cycle.setpoint.heading_rad is not None:
        bearing = round(math.degrees(cycle.setpoint.heading_rad))
    if target is not None:
        target_bearing = round(math.degrees(math.atan2(target[1] - own.east_m, target[0] - own.north_m)))
        dist = min(65535, round(math.hypot(target[0] - own.north_m, target[1] - own.east_m)))
    xtrack = 0.0 if cycle is None or cycle.cross_track_m is None else cycle.cross_track_m
    return mavlink.MAVLink_nav_controller_output_message(
        0.0, 0.0, bearing, target_bearing, dist, 0.0, 0.0, xtrack
    )


def position_target(
    cycle: CycleOutput | None, time_boot_ms: int
) -> mavlink.MAVLink_position_target_local_ned_message:
    from autopilot.setpoint import IGNORE_ACCEL, IGNORE_POSITION, IGNORE_VZ, IGNORE_YAW, IGNORE_YAW_RATE

    sp = cycle.setpoint if cycle is not None else None
    d = cycle.demand if cycle is not None else None
    mask = IGNORE_POSITION | IGNORE_VZ | IGNORE_ACCEL
    heading = sp.heading_rad if sp is not None else (d.heading_rad if d is not None else None)
    rate = sp.yaw_rate_radps if sp is not None else (d.yaw_rate_radps if d is not None else None)
    mask |= IGNORE_YAW if heading is None else 0
    mask |= IGNORE_YAW_RATE if rate is None else 0
    vx = d.surge_mps if d is not None else 0.0
    vy = d.sway_mps if d is not None else 0.0
    return mavlink.MAVLink_position_target_local_ned_message(
        time_boot_ms,
        mavlink.MAV_FRAME_BODY_NED,
        mask,
        0.0,
        0.0,
        0.0,
        vx,
        vy,
        0.0,
        0.0,
        0.0,
        0.0,
        heading or 0.0,
        rate or 0.0,
    )


def servo_output(cycle: CycleOutput | None, time_usec: int) -> mavlink.MAVLink_servo_output_raw_message:
    """ESC commands as PWM the way ArduSub reports its motors: 1100..1900 us around 1500."""
    cmds = cycle.esc_commands if cycle is not None else [0] * ESC_COUNT
    pwm = [1500 + round(400 * c / RAW_COMMAND_MAX) for c in cmds] + [0] * (8 - len(cmds))
    return mavlink.MAVLink_servo_output_raw_message(time_usec & 0xFFFFFFFF, 0, *pwm[:8])


def esc_telemetry(
    status: dict[int, EscStatusSample], first: int
) -> mavlink.MAVLink_esc_telemetry_1_to_4_message | mavlink.MAVLink_esc_telemetry_5_to_8_message:
    temps, volts, amps, totals, rpms, counts = [], [], [], [], [], []
    for i in range(first, first + 4):
        s = status.get(i)
        temps.append(0 if s is None else max(0, min(255, round(s.temperature_k - 273.15))))
        volts.append(0 if s is None else min(65535, round(s.voltage_v * 100)))
        amps.append(0 if s is None else min(65535, round(abs(s.current_a) * 100)))
        totals.append(0)
        rpms.append(0 if s is None else min(65535, abs(s.rpm)))
        counts.append(0 if s is None else min(65535, s.error_count))
    cls = (
        mavlink.MAVLink_esc_telemetry_1_to_4_message
        if first == 0
        else mavlink.MAVLink_esc_telemetry_5_to_8_message
    )
    return cls(temps, volts, amps, totals, rpms, counts)


def autopilot_version(system_id: int) -> mavlink.MAVLink_autopilot_version_message:
    major, minor, patch = VERSION
    sw = (major << 24) | (minor << 16) | (patch << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x554B5749414C0000 | system_id
    )


def ais_vessel(e: ContactEstimate, own: OwnShip, origin: Origin) -> mavlink.MAVLink_ais_vessel_message:
    """A sonar contact as an AIS target, so ground stations draw it: position from D and N, course and
    speed from psi and V. MMSI 970000000 + track id: the 970 range marks non-AIS stations (SART-like)."""
    n = own.north_m + e.distance_m * math.cos(e.bearing_rad)
    east = own.east_m + e.distance_m * math.sin(e.bearing_rad)
    lat, lon = origin.to_global(n, east)
    flags = mavlink.AIS_FLAGS_VALID_COG | mavlink.AIS_FLAGS_VALID_VELOCITY | mavlink.AIS_FLAGS_VALID_NAME
    return mavlink.MAVLink_ais_vessel_message(
        970_000_000 + e.track_id,
        round(lat * 1e7),
        round(lon * 1e7),
        round(math.degrees(e.course_rad) % 360 * 100),
        36000,
        min(65534, round(e.speed_mps * 100)),
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        b"",
        f"SONAR {e.track_id}".encode(),
        0,
        flags,
    )


def collision(
    e: ContactEstimate, alert_m: float, safe_m: float, avoiding: bool
) -> mavlink.MAVLink_collision_message | None:
    """COLLISION as ArduPilot's AP_Avoidance grades it: HIGH for a contact the vehicle avoids or whose
    predicted CPA is inside its safe circle ``safe_m`` (D_b inflated by the CPA's sigma), LOW for one
    only inside the alert distance; the action is MOVE_HORIZONTALLY while a manoeuvre is for it."""
    inside = e.tcpa_s > 0.0 and e.cpa_m < max(alert_m, safe_m)
    if not (avoiding or inside):
        return None
    high = avoiding or (e.tcpa_s > 0.0 and e.cpa_m < safe_m)
    return mavlink.MAVLink_collision_message(
        mavlink.MAV_COLLISION_SRC_MAVLINK_GPS_GLOBAL_INT,
        970_000_000 + e.track_id,
        mavlink.MAV_COLLISION_ACTION_MOVE_HORIZONTALLY if avoiding else mavlink.MAV_COLLISION_ACTION_REPORT,
        mavlink.MAV_COLLISION_THREAT_LEVEL_HIGH if high else mavlink.MAV_COLLISION_THREAT_LEVEL_LOW,
        e.tcpa_s,
        0.0,
        e.cpa_m,
    )


def collisions(
    contacts: list[ContactEstimate], cmd: Command | None, params: AvoidanceParams, alert_m: float
) -> list[mavlink.MAVLink_collision_message]:
    """COLLISION for each contact that is a threat or inside the alert distance, given the avoidance's
    last command ``cmd`` (the tracks a TURN or CLOSING is for are the ones avoided)."""
    avoided = set(cmd.threats) if cmd is not None and cmd.phase in (Phase.TURN, Phase.CLOSING) else set()
    return [
        m
        for e in contacts
        if (m := collision(e, alert_m, inflated_m(params, e.sigma["cpa_m"]), e.track_id in avoided))
    ]


def _collisions(s: Snapshot) -> list[mavlink.MAVLink_collision_message]:
    cmd = s.cycle.avoidance if s.cycle is not None else None
    return collisions(s.contacts, cmd, s.core.params.avoidance, s.alert_distance_m)


def statustext(severity: int, text: str) -> mavlink.MAVLink_statustext_message:
    return mavlink.MAVLink_statustext_message(severity, text.encode()[:50])


def heading_deg(own: OwnShip) -> float:
    return math.degrees(own.heading_rad) % 360.0


@dataclass(frozen=True)
class Snapshot:
    """What the stream builders read, taken once per stream that is due."""

    own: OwnShip | None
    time_boot_ms: int
    origin: Origin
    cycle: CycleOutput | None
    core: VehicleCore
    system_id: int
    max_thrust_n: float
    alert_distance_m: float
    esc_status: dict[int, EscStatusSample]
    contacts: list[ContactEstimate]
    mission_current: Callable[[], Any]
    health: Callable[[], Health]
    load_fraction: float
    signing: Any = None  # drivers.mavlink_signing.Signing of the link
    drop_rate_comm: int = 0  # packets lost on the way to us, in 0.01 %
    errors_comm: int = 0  # frames that arrived damaged


def signing_status(signing: Any, time_boot_ms: int) -> list[Any]:
    """The link's signing health as NAMED_VALUE_INT: on (1/0) and the good / bad / rejected /
    unsigned packet counts."""
    c = signing.counters
    values = (("SIG_ON", int(signing.active)), ("SIG_GOOD", c.good), ("SIG_BAD", c.bad))
    values += (("SIG_REJ", c.rejected), ("SIG_UNSGN", c.unsigned))
    return [
        mavlink.MAVLink_named_value_int_message(time_boot_ms, name.encode(), min(v, 2**31 - 1))
        for name, v in values
    ]


def _nav_controller(s: Snapshot) -> Any:
    idx = s.core.active_index
    assert s.own is not None
    return nav_controller_output(s.own, s.cycle, s.core.track[idx] if idx is not None else None)


# Each stream by its message name: a builder of its message, its messages (one per contact), or None
# when there is nothing to report. Those marked ``True`` need a navigation solution.
STREAMS: dict[str, tuple[bool, Callable[[Snapshot], Any]]] = {
    "HEARTBEAT": (False, lambda s: heartbeat(s.core.mode, s.core.armed, failing(s.health()))),
    "SYS_STATUS": (
        False,
        lambda s: sys_status(s.health(), s.load_fraction, s.drop_rate_comm, s.errors_comm),
    ),
    "BATTERY_STATUS": (False, lambda s: battery_status(s.health().battery)),
    "AUTOPILOT_VERSION": (False, lambda s: autopilot_version(s.system_id)),
    "HOME_POSITION": (False, lambda s: home_position(s.origin)),
    "MISSION_CURRENT": (False, lambda s: s.mission_current()),
    "SERVO_OUTPUT_RAW": (False, lambda s: servo_output(s.cycle, s.time_boot_ms * 1000)),
    "ESC_TELEMETRY_1_TO_4": (False, lambda s: esc_telemetry(s.esc_status, 0)),
    "ESC_TELEMETRY_5_TO_8": (False, lambda s: esc_telemetry(s.esc_status, 4)),
    "POSITION_TARGET_LOCAL_NED": (False, lambda s: position_target(s.cycle, s.time_boot_ms)),
    "AIS_VESSEL": (True, lambda s: [ais_vessel(e, s.own, s.origin) for e in s.contacts]),
    "COLLISION": (False, _collisions),
    "ATTITUDE": (True, lambda s: attitude(s.own, s.time_boot_ms)),
    "LOCAL_POSITION_NED": (True, lambda s: local_position(s.own, s.time_boot_ms)),
    "GLOBAL_POSITION_INT": (True, lambda s: global_position(s.own, s.origin, s.time_boot_ms)),
    "VFR_HUD": (True, lambda s: vfr_hud(s.own, s.cycle, s.max_thrust_n)),
    "NAV_CONTROLLER_OUTPUT": (True, _nav_controller),
    "NAMED_VALUE_INT": (False, lambda s: signing_status(s.signing, s.time_boot_ms) if s.signing else None),
}


def build(name: str, s: Snapshot) -> Any:
    """The message(s) of stream ``name`` now, or None."""
    entry = STREAMS.get(name)
    if entry is None:
        return None
    needs_own, builder = entry
    if needs_own and s.own is None:
        return None
    return builder(s)
