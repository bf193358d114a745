"""MAVLink parameters: one table mapping names to config fields, typed and range-checked, persisted.

Names follow ArduPilot's style (upper case, at most 16 characters). Values are SI, as in the TOML
config, and each maps onto one field of :class:`autopilot.config.AutopilotConfig`, so a parameter set
over MAVLink and a key in the file are the same thing. Persisted values live in a TOML file (one
``[params]`` table) and are applied over the config at start.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.avoidance.registry import METHODS
from drivers.errors import ConfigError
from drivers.storage import durable_write

log = logging.getLogger(__name__)

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class ParamSpec:
    name: str
    section: str  # config section
    key: str  # field in that section
    kind: int
    minimum: float
    maximum: float
    summary: str
    choices: tuple[str, ...] = ()  # an INT32 that indexes these strings (a string-valued config key)


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("SYSID_THISMAV", "vehicle", "system_id", INT32, 1, 255, "MAVLink system id (after restart)"),
    ParamSpec(
        "WPNAV_SPEED", "guidance", "cruise_speed_mps", REAL32, 0.05, 1.5, "cruise speed on the track, m/s"
    ),
    ParamSpec("WPNAV_LOOKAHEAD", "guidance", "lookahead_m", REAL32, 1, 50, "LOS lookahead distance, m"),
    ParamSpec("WPNAV_RADIUS", "guidance", "acceptance_radius_m", REAL32, 0.5, 20, "turn point acceptance, m"),
    ParamSpec(
        "WPNAV_SLOWDOWN", "guidance", "slowdown_distance_m", REAL32, 0, 50, "slow-down before turns, m"
    ),
    ParamSpec("ATC_HDG_P", "control", "heading_kp", REAL32, 0.05, 5, "heading error to yaw rate, 1/s"),
    ParamSpec("ATC_RATE_Y_MAX", "control", "yaw_rate_limit_dps", REAL32, 1, 60, "yaw-rate limit, deg/s"),
    ParamSpec(
        "ATC_ACCEL_Y_MAX", "control", "yaw_accel_limit_dps2", REAL32, 1, 180, "yaw accel limit, deg/s/s"
    ),
    ParamSpec(
        "ATC_RAT_YAW_BW", "control", "yaw_rate_bandwidth", REAL32, 0.1, 20, "yaw-rate loop bandwidth, 1/s"
    ),
    ParamSpec("ATC_RAT_YAW_I", "control", "yaw_rate_ki", REAL32, 0, 20, "yaw-rate integral gain, 1/s/s"),
    ParamSpec("ATC_SURGE_BW", "control", "surge_bandwidth", REAL32, 0.1, 20, "surge loop bandwidth, 1/s"),
    ParamSpec("ATC_SURGE_I", "control", "surge_ki", REAL32, 0, 10, "surge integral gain"),
    ParamSpec("ATC_SWAY_BW", "control", "sway_bandwidth", REAL32, 0.1, 20, "sway loop bandwidth, 1/s"),
    ParamSpec("ATC_SWAY_I", "control", "sway_ki", REAL32, 0, 10, "sway integral gain"),
    ParamSpec("ATC_ACCEL_MAX", "control", "accel_limit_mps2", REAL32, 0.01, 2, "speed ramp limit, m/s/s"),
    ParamSpec("ATC_SPEED_MAX", "control", "max_speed_mps", REAL32, 0.1, 1.5, "speed limit, m/s"),
    ParamSpec("PSC_POS_P", "control", "position_kp", REAL32, 0.01, 5, "position hold gain, 1/s"),
    ParamSpec("PSC_SPEED_MAX", "control", "hold_speed_limit_mps", REAL32, 0.05, 1.5, "hold speed limit, m/s"),
    ParamSpec(
        "FS_GUID_VEL_TO",
        "failsafe",
        "velocity_setpoint_timeout_s",
        REAL32,
        0.1,
        60,
        "GUIDED velocity timeout, s",
    ),
    ParamSpec(
        "FS_GUID_ATT_TO",
        "failsafe",
        "attitude_setpoint_timeout_s",
        REAL32,
        0.1,
        60,
        "GUIDED attitude timeout, s",
    ),
    ParamSpec(
        "FS_ALTH_ATT_TO",
        "failsafe",
        "althold_attitude_timeout_s",
        REAL32,
        0.1,
        60,
        "ALT_HOLD attitude target timeout, s",
    ),
    ParamSpec(
        "FS_PILOT_TIMEOUT", "failsafe", "pilot_input_timeout_s", REAL32, 0.1, 60, "pilot input timeout, s"
    ),
    ParamSpec(
        "FS_PILOT_INPUT", "pilot_failsafe", "enable", INT32, 0, 2, "pilot lost: 0 off, 1 warn, 2 disarm"
    ),
    ParamSpec(
        "FS_GCS_ENABLE", "gcs_failsafe", "enable", INT32, 0, 3, "GCS lost: 0 off, 1 warn, 2 disarm, 3 hold"
    ),
    ParamSpec("FS_GCS_TIMEOUT", "gcs_failsafe", "timeout_s", REAL32, 1, 120, "GCS heartbeat timeout, s"),
    ParamSpec(
        "FS_SONAR_ENABLE",
        "sonar_failsafe",
        "enable",
        INT32,
        0,
        3,
        "sonar lost: 0 off, 1 warn, 2 stop, 3 hold",
    ),
    ParamSpec("FS_SONAR_TIMEOUT", "sonar_failsafe", "timeout_s", REAL32, 1, 120, "no sonar echo timeout, s"),
    ParamSpec("FS_SONAR_COAST", "sonar_failsafe", "coast_s", REAL32, 1, 600, "no echo: contacts dropped, s"),
    ParamSpec("FS_SONAR_SPEED", "sonar_failsafe", "slow_speed_mps", REAL32, 0, 1.5, "sonar lost: speed, m/s"),
    ParamSpec(
        "BATT_LOW_VOLT", "battery_failsafe", "low_volt", REAL32, 0, 100, "battery low below, V (0: off)"
    ),
    ParamSpec("BATT_LOW_TIMER", "battery_failsafe", "low_timer_s", REAL32, 0, 120, "battery low after, s"),
    ParamSpec(
        "BATT_FS_LOW_ACT",
        "battery_failsafe",
        "fs_low_act",
        INT32,
        0,
        2,
        "batt low: 0 none, 1 warn, 2 disarm",
    ),
    ParamSpec(
        "BATT_CAPACITY", "battery_failsafe", "capacity_mah", REAL32, 0, 1e6, "pack capacity, mAh (0: unknown)"
    ),
    ParamSpec(
        "BATT_LOW_MAH", "battery_failsafe", "low_mah", REAL32, 0, 1e6, "battery low below, mAh left (0: off)"
    ),
    ParamSpec(
        "BATT_CRT_VOLT", "battery_failsafe", "crt_volt", REAL32, 0, 100, "battery critical below, V (0: off)"
    ),
    ParamSpec(
        "BATT_CRT_MAH", "battery_failsafe", "crt_mah", REAL32, 0, 1e6, "batt critical below, mAh (0: off)"
    ),
    ParamSpec(
        "BATT_FS_CRT_ACT",
        "battery_failsafe",
        "fs_crt_act",
        INT32,
        0,
        2,
        "batt critical: 0 none, 1 warn, 2 disarm",
    ),
    ParamSpec("FS_AHRS_TIMEOUT", "can", "ahrs_timeout_s", REAL32, 0.05, 10, "no AHRS: stop thrusters, s"),
    ParamSpec(
        "NAV_DVL_TIMEOUT", "navigation", "max_dvl_age_s", REAL32, 0.1, 30, "no DVL: position unhealthy, s"
    ),
    ParamSpec("AVD_ENABLE", "avoidance", "enabled", INT32, 0, 1, "collision avoidance on (1) or off (0)"),
    ParamSpec("AVD_DB", "avoidance", "safe_distance_m", REAL32, 2, 200, "safe distance D_b, m"),
    ParamSpec(
        "AVD_PASSING",
        "avoidance",
        "passing",
        INT32,
        0,
        2,
        "0 astern, 1 ahead, 2 fastest",
        ("astern", "ahead", "fastest"),
    ),
    ParamSpec(
        "AVD_METHOD",
        "avoidance",
        "method",
        INT32,
        0,
        len(METHODS) - 1,
        ", ".join(f"{i} {name}" for i, name in enumerate(METHODS)),
        tuple(METHODS),  # the registry's order: a method added later takes the next number
    ),
    ParamSpec("AVD_SIGMA_K", "avoidance", "sigma_k", REAL32, 0, 5, "D_b inflation, sigmas of the CPA"),
    ParamSpec("AVD_ALERT_DIST", "sonar", "alert_distance_m", REAL32, 5, 500, "COLLISION alert distance, m"),
)
BY_NAME = {p.name: p for p in PARAMS}
assert all(len(p.name) <= 16 for p in PARAMS)


class ParamError(ValueError):
    """A parameter that does not exist or a value outside its range."""


def get(config: Any, spec: ParamSpec) -> float:
    value = getattr(getattr(config, spec.section), spec.key)
    if spec.choices:
        return float(spec.choices.index(value))
    return float(value)


def check(spec: ParamSpec, value: float) -> float | int:
    if not math.isfinite(value):
        raise ParamError(f"{spec.name}: not a finite number")
    if spec.kind == INT32:
        if value != int(value):
            raise ParamError(f"{spec.name}: must be an integer")
        value = int(value)
    if not spec.minimum <= value <= spec.maximum:
        raise ParamError(f"{spec.name}: {value:g} outside [{spec.minimum:g}, {spec.maximum:g}]")
    return value


def with_value(config: Any, spec: ParamSpec, value: float) -> Any:
    """A copy of ``config`` with the parameter set (validated by the sections' own checks too)."""
    v: Any = check(spec, value)
    section = getattr(config, spec.section)
    current = getattr(section, spec.key)
    if spec.choices:
        v = spec.choices[int(v)]
    elif isinstance(current, bool):
        v = bool(v)
    try:
        new_section = dataclasses.replace(section, **{spec.key: v})
        check_section = getattr(new_section, "validate", None)
        if check_section is not None:
            check_section()
        new_config = dataclasses.replace(config, **{spec.section: new_section})
        check_config = getattr(new_config, "validate", None)
        if check_config is not None:
            check_config()  # the checks a config file meets, so the two paths cannot disagree
    except (ValueError, TypeError) as err:
        raise ParamError(f"{spec.name}: {err}") from err
    return new_config


def load_overrides(path: Path) -> dict[str, float]:
    """The stored parameters; an empty file is damage too (a durable write leaves it old or new)."""
    if not path.exists():
        return {}
    try:
        raw = path.read_bytes()
        data = tomllib.loads(raw.decode("utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: stored parameters unreadable: {err}") from err
    if not raw.strip():
        raise ConfigError(f"{path}: stored parameters empty")
    table = data.get("params", {})
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: [params] must be a table")
    return {str(k): v for k, v in table.items()}


def apply_overrides(config: Any, overrides: dict[str, Any], where: str) -> Any:
    for name, value in overrides.items():
        spec = BY_NAME.get(name)
        if spec is None:
            log.warning("%s: unknown stored parameter %s ignored", where, name)
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: {name} must be a number")
        try:
            config = with_value(config, spec, float(value))
        except ParamError as err:
            raise ConfigError(f"{where}: {err}") from err
    return config


def save_overrides(path: Path, config: Any, defaults: Any) -> None:
    """Write every parameter that differs from ``defaults`` (durably: a power cut leaves it old or new)."""
    lines = ["# Parameters set over MAVLink; applied over the config file at start.", "[params]"]
    for spec in PARAMS:
        value = get(config, spec)
        if value != get(defaults, spec):
            lines.append(f"{spec.name} = {int(value) if spec.kind == INT32 else repr(float(value))}")
    durable_write(path, "\n".join(lines) + "\n")


def param_value(config: Any, index: int) -> mavlink.MAVLink_param_value_message:
    spec = PARAMS[index]
    # ArduPilot sends integers as their float value (C cast), as AUTOPILOT_VERSION's
    # MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST says.
    return mavlink.MAVLink_param_value_message(
        spec.name.encode(), get(config, spec), spec.kind, len(PARAMS), index
    )
