"""The autopilot's configuration file (TOML), one dataclass per section; see ``deploy/vehicle.toml``."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.avoidance.params import AvoidanceParams
from autopilot.battery_failsafe import BatteryFailsafeParams
from autopilot.control import ControlParams
from autopilot.gcs_failsafe import GcsFailsafeParams
from autopilot.guidance import GuidanceParams
from autopilot.link_policy import Commanders, parse_component
from autopilot.params import PARAMS, ParamError, check, get
from autopilot.pilot_failsafe import PilotFailsafeParams
from autopilot.sonar_failsafe import SonarFailsafeParams
from autopilot.sonar_schedule import SCHEDULES, SweepSchedule, schedule
from autopilot.sonar_steering import DEFAULT_STEERING, STEERING
from autopilot.vehicle import CoreParams, FailsafeParams
from drivers.config import CanSpec, from_mapping, load_toml, parse_host_port
from drivers.errors import ConfigError
from drivers.ping360 import SonarProfile
from estimation.navigation import NavigationParams
from estimation.params import TrackerParams


@dataclass(frozen=True)
class VehicleIds:
    system_id: int = 1
    component_id: int = 1
    node_id: int = 10  # our DroneCAN node id

    def validate(self) -> None:
        if not 1 <= self.system_id <= 255 or not 1 <= self.component_id <= 255:
            raise ValueError("MAVLink ids must be 1..255")
        if not 1 <= self.node_id <= 125:
            raise ValueError("DroneCAN node id must be 1..125")


@dataclass(frozen=True)
class CanSection:
    bus: str = "socketcan:vcan0"
    ahrs_node_id: int = 30
    ahrs_timeout_s: float = 0.5  # wall time without an AHRS frame before thrust is cut
    # The ESC nodes found on the bus must match the layout before arming (esc_index 0-5 once each).
    esc_check: bool = True
    esc_index_param: str = "esc_index"
    esc_direction_param: str = "ctl_dir"
    esc_direction: list[int] = field(default_factory=list)  # ctl_dir per ESC index; empty: all 0
    esc_discovery_s: float = 5.0  # after start, a failing check asks to wait, not refuses
    # The dynamic node id allocator (dronecan's CentralizedServer), its table in STATE_DIR/dna.sqlite.
    allocator: bool = True
    allocation_range: list[int] = field(default_factory=lambda: [20, 125])
    node_name: str = "io.ukwial.autopilot"

    def validate(self) -> None:
        CanSpec.parse(self.bus)
        if self.esc_direction and (
            len(self.esc_direction) != 6 or any(d not in (0, 1) for d in self.esc_direction)
        ):
            raise ValueError("can.esc_direction needs six values of 0 or 1")
        lo_hi = self.allocation_range
        if len(lo_hi) != 2 or not 1 <= lo_hi[0] < lo_hi[1] <= 125:
            raise ValueError("can.allocation_range is [first, last] within 1..125")
        if not 0 <= self.esc_discovery_s <= 120:
            raise ValueError("can.esc_discovery_s must be 0..120 s")
        if not self.node_name or len(self.node_name) > 80:
            raise ValueError("can.node_name must be 1..80 characters")

    @property
    def expected_direction(self) -> tuple[int, ...]:
        return tuple(self.esc_direction) if self.esc_direction else (0,) * 6


@dataclass(frozen=True)
class DvlSection:
    address: str = "127.0.0.1:16171"

    def validate(self) -> None:
        parse_host_port(self.address, "dvl.address")


@dataclass(frozen=True)
class MavlinkSection:
    endpoints: list[str] = field(default_factory=lambda: ["udpout:127.0.0.1:14550"])
    # Message name -> rate in Hz, over the defaults in autopilot/link.py (0 disables a stream).
    rates_hz: dict[str, float] = field(default_factory=dict)
    tlog: bool = True
    tlog_max_mb: float = 64.0
    tlog_keep: int = 5
    # MAVLink 2 signing: a file with the 32-byte key (raw, or 64 hex digits); empty: signing off.
    signing_key: str = ""
    # Endpoints (as in ``endpoints``) between which messages for other systems are forwarded.
    forward: list[str] = field(default_factory=list)
    # Who may command (ArduPilot's MAV_GCS_SYSID, and _HI for a range; 0: no range) and trusted SYS:COMP.
    gcs_system_id: int = 255
    gcs_system_id_hi: int = 0
    trusted: list[str] = field(default_factory=list)
    max_peers: int = 8  # per udpin endpoint (senders) or tcpin endpoint (clients)
    peer_timeout_s: float = 30.0  # a silent udpin sender is forgotten after this

    def commanders(self) -> Commanders:
        hi = max(self.gcs_system_id, self.gcs_system_id_hi)
        return Commanders(self.gcs_system_id, hi, frozenset(parse_component(t) for t in self.trusted))

    def validate(self) -> None:
        from autopilot.link import DEFAULT_RATES_HZ

        if not 1 <= self.gcs_system_id <= 255 or not 0 <= self.gcs_system_id_hi <= 255:
            raise ValueError("gcs_system_id is 1-255 (gcs_system_id_hi 0-255)")
        if not 1 <= self.max_peers <= 64:
            raise ValueError("max_peers is 1-64")
        if not 1.0 <= self.peer_timeout_s <= 3600.0:
            raise ValueError("peer_timeout_s is 1-3600 s")
        for t in self.trusted:
            parse_component(t)

        for spec in self.forward:
            if spec not in self.endpoints:
                raise ValueError(f"forward: {spec!r} is not one of the endpoints")

        for name, rate in self.rates_hz.items():
            if name not in DEFAULT_RATES_HZ:
                raise ValueError(f"rates_hz: unknown stream {name} (known: {', '.join(DEFAULT_RATES_HZ)})")
            if not isinstance(rate, int | float) or isinstance(rate, bool) or not 0 <= rate <= 50:
                raise ValueError(f"rates_hz.{name}: a rate in Hz from 0 to 50")
        if self.tlog_max_mb <= 0 or self.tlog_keep < 1:
            raise ValueError("tlog_max_mb must be positive and tlog_keep at least 1")


@dataclass(frozen=True)
class OriginSection:
    """The local NED frame's origin; also the HOME_POSITION (Gulf of Gdansk by default)."""

    lat_deg: float = 54.52
    lon_deg: float = 18.60

    def validate(self) -> None:
        if not -89 < self.lat_deg < 89 or not -180 <= self.lon_deg <= 180:
            raise ValueError("origin out of range")


@dataclass(frozen=True)
class CompanionSection:
    """``ukwial companion``: the flight controller it steers over MAVLink, and as whom."""

    fc: str = "udpin:127.0.0.1:14551"  # where the FC (or the router beside it) sends to us
    fc_system_id: int = 1
    fc_component_id: int = 1
    component_id: int = 196  # MAV_COMP_ID_OBSTACLE_AVOIDANCE
    setpoint_rate_hz: float = 10.0  # ArduSub drops a GUIDED velocity target after 3 s
    position_timeout_s: float = 1.0  # LOCAL_POSITION_NED older than this: no position to steer by
    gcs: list[str] = field(default_factory=list)  # endpoints of ground stations heard directly

    def validate(self) -> None:
        if not all(1 <= i <= 255 for i in (self.fc_system_id, self.fc_component_id, self.component_id)):
            raise ValueError("companion MAVLink ids must be 1..255")
        if not 1.0 <= self.setpoint_rate_hz <= 50.0 or not 0.1 <= self.position_timeout_s <= 10.0:
            raise ValueError("companion setpoint_rate_hz is 1-50, position_timeout_s 0.1-10 s")


@dataclass(frozen=True)
class StorageSection:
    """Where the mission, the parameters set over MAVLink and the .tlogs live."""

    state_dir: str = "~/.local/state/ukwial"


@dataclass(frozen=True)
class SonarSection:
    """The scanning sonar (Ping360 protocol over UDP) and how its detections are weighted."""

    enabled: bool = True
    address: str = "127.0.0.1:12345"
    profile: str = "long-range"  # or "ping360"
    # Overrides of the profile's scan; 0 (or -1 for the gain) keeps the profile's value.
    range_m: float = 0.0
    half_sector_deg: float = 0.0
    step_grad: int = 0
    samples: int = 0
    gain_setting: int = -1  # 0 low, 1 normal, 2 high
    range_sigma_m: float = 0.3
    bearing_sigma_deg: float = 1.0
    heading_sigma_deg: float = 0.2
    alert_distance_m: float = 50.0  # COLLISION for contacts whose predicted CPA is inside this
    # "bow": the sector always ahead. "track": in AUTO it is centred on the leg's course, so a vehicle
    # turned away from its track to avoid one contact still sees others coming along it. "watch": the
    # bow kept inside the sector, which turns towards the confirmed contacts that close (a contact
    # that made the vehicle turn stays in view instead of coasting unseen while the return heads
    # back to it); docs/decisions.md has the figures.
    steer: str = DEFAULT_STEERING
    # "survey": the whole circle after every survey_sectors sectors, so that a contact on a constant
    # bearing abeam or astern is seen; "sector": sectors only (autopilot.sonar_schedule). The default
    # stays "sector" until the survey keeps D_b on P2 over vcan0 (docs/decisions.md).
    schedule: str = "sector"
    survey_sectors: int = 2
    survey_keep_bow: bool = True  # every sector keeps the bow in view; False: they turn to threats astern
    # "sector": every look_back_every-th sweep may leave the bow for a confirmed contact a sector
    # keeping it cannot reach (0: never); docs/decisions.md has the figures.
    look_back_every: int = 2
    # Every sweep's confirmed contacts, with their sigmas, in STATE_DIR/logs/contacts.jsonl (rotated
    # like the .tlog): what the ground station's AIS_VESSEL cannot carry, for post-dive analysis.
    contact_log: bool = True
    contact_log_max_mb: float = 64.0
    # The tracker's sweep step in a process of its own (autopilot.sweep_worker), its result used from
    # sweep_latency_s after the sweep's end; sweep_wait: waited for then if not ready (lockstep runs
    # stay deterministic), else used when ready and counted late.
    sweep_worker: bool = False
    sweep_latency_s: float = 0.1
    sweep_wait: bool = True

    @property
    def sweeps(self) -> SweepSchedule:
        return schedule(self.schedule, self.survey_sectors, self.survey_keep_bow, self.look_back_every)

    def validate(self) -> None:
        parse_host_port(self.address, "sonar.address")
        if self.steer not in STEERING:
            raise ValueError("sonar.steer must be bow, track or watch")
        if self.schedule not in SCHEDULES or not 0 <= self.survey_sectors <= 20:
            raise ValueError(f"sonar.schedule must be one of {', '.join(SCHEDULES)}; survey_sectors 0-20")
        if not 0 <= self.look_back_every <= 20:
            raise ValueError("sonar.look_back_every must be 0 (never) to 20 sweeps")
        if self.profile not in ("long-range", "ping360"):
            raise ValueError("sonar.profile must be long-range or ping360")
        if (
            min(self.range_sigma_m, self.bearing_sigma_deg, self.alert_distance_m) <= 0
            or self.heading_sigma_deg < 0
        ):
            raise ValueError("sonar sigmas and the alert distance must be positive")
        if self.contact_log_max_mb <= 0:
            raise ValueError("sonar.contact_log_max_mb must be positive")
        if not 0 <= self.sweep_latency_s <= 5:
            raise ValueError("sonar.sweep_latency_s must be 0-5 s")
        if (
            not 0 <= self.range_m <= 300
            or not 0 <= self.half_sector_deg <= 180
            or not 0 <= self.step_grad <= 40
        ):
            raise ValueError(
                "sonar range 0-300 m, half sector 0-180 deg, step 0-40 gradians (0: the profile's)"
            )
        if not (self.samples == 0 or 10 <= self.samples <= 1200) or not -1 <= self.gain_setting <= 2:
            raise ValueError("sonar samples 10-1200 (0: the profile's), gain_setting -1..2")

    def scan_profile(self) -> SonarProfile:
        """The named profile with the overrides applied."""
        p = SonarProfile.named(self.profile)
        pairs = (
            ("range_m", self.range_m),
            ("half_sector_deg", self.half_sector_deg),
            ("step_grad", self.step_grad),
            ("samples", self.samples),
        )
        changes: dict[str, float | int] = {k: v for k, v in pairs if v}
        if self.gain_setting >= 0:
            changes["gain_setting"] = self.gain_setting
        return dataclasses.replace(p, **changes)


@dataclass(frozen=True)
class MissionSection:
    track: list[tuple[float, float]] = field(default_factory=list)  # turn points (north, east) m
    # The fence on what a mission may ask: no waypoint farther from home (a slip of the ground station
    # puts one at (0, 0), thousands of km off, and the vehicle would set out for it).
    max_distance_m: float = 10_000.0

    def validate(self) -> None:
        if not (math.isfinite(self.max_distance_m) and self.max_distance_m > 0):
            raise ValueError("mission.max_distance_m must be a positive distance")
        for north, east in self.track:
            if not math.hypot(north, east) <= self.max_distance_m:
                raise ValueError(f"mission.track point ({north}, {east}) is beyond max_distance_m")


@dataclass(frozen=True)
class AutopilotConfig:
    vehicle: VehicleIds = field(default_factory=VehicleIds)
    can: CanSection = field(default_factory=CanSection)
    dvl: DvlSection = field(default_factory=DvlSection)
    mavlink: MavlinkSection = field(default_factory=MavlinkSection)
    navigation: NavigationParams = field(default_factory=NavigationParams)
    control: ControlParams = field(default_factory=ControlParams)
    guidance: GuidanceParams = field(default_factory=GuidanceParams)
    failsafe: FailsafeParams = field(default_factory=FailsafeParams)
    gcs_failsafe: GcsFailsafeParams = field(default_factory=GcsFailsafeParams)
    pilot_failsafe: PilotFailsafeParams = field(default_factory=PilotFailsafeParams)
    sonar_failsafe: SonarFailsafeParams = field(default_factory=SonarFailsafeParams)
    battery_failsafe: BatteryFailsafeParams = field(default_factory=BatteryFailsafeParams)
    mission: MissionSection = field(default_factory=MissionSection)
    origin: OriginSection = field(default_factory=OriginSection)
    sonar: SonarSection = field(default_factory=SonarSection)
    tracker: TrackerParams = field(default_factory=TrackerParams)
    avoidance: AvoidanceParams = field(default_factory=AvoidanceParams)
    storage: StorageSection = field(default_factory=StorageSection)
    companion: CompanionSection = field(default_factory=CompanionSection)

    @classmethod
    def load(cls, path: str | Path) -> AutopilotConfig:
        return from_mapping(cls, load_toml(path), str(path))

    def validate(self) -> None:
        """Every value a parameter names within that parameter's range, as PARAM_SET would check it."""
        for spec in PARAMS:
            try:
                check(spec, get(self, spec))
            except ParamError as err:
                raise ValueError(f"{spec.section}.{spec.key}: {err}") from None

    def core_params(self) -> CoreParams:
        return CoreParams(
            system_id=self.vehicle.system_id,
            component_id=self.vehicle.component_id,
            control=self.control,
            guidance=self.guidance,
            failsafe=self.failsafe,
            avoidance=self.avoidance,
        )


def validated(config: AutopilotConfig, where: str) -> AutopilotConfig:
    """``config`` after overrides, with the checks its file met run again (a section's, then the ranges)."""
    try:
        for f in dataclasses.fields(config):
            section_check = getattr(getattr(config, f.name), "validate", None)
            if section_check is not None:
                section_check()
        config.validate()
    except ValueError as err:
        raise ConfigError(f"{where}: {err}") from err
    return config
