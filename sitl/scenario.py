"""Scenario files (TOML): vehicle start, the preset track, simulation and sensor settings, contacts.

Example::

    name = "box"
    [vehicle]
    north_m = 0.0
    east_m = 0.0
    heading_deg = 0.0
    [track]
    points = [[60.0, 0.0], [110.0, 50.0], [110.0, 120.0], [40.0, 150.0]]
    [sim]
    duration_s = 420.0
    seed = 7
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.config import from_mapping, load_toml
from drivers.errors import ConfigError


@dataclass(frozen=True)
class VehicleStart:
    north_m: float = 0.0
    east_m: float = 0.0
    heading_deg: float = 0.0
    speed_mps: float = 0.0


@dataclass(frozen=True)
class TrackSpec:
    """Turn points (north, east) in metres; the first leg runs from the vehicle's start."""

    points: list[tuple[float, float]] = field(default_factory=list)


@dataclass(frozen=True)
class SimSpec:
    duration_s: float = 600.0
    seed: int = 1
    tick_hz: float = 50.0  # AHRS rate and the lockstep step
    physics_dt_s: float = 0.01
    truth_rate_hz: float = 10.0
    model: str = ""  # vehicle model TOML; empty for the packaged UKWIAL parameters
    lockstep_timeout_s: float = 0.25  # how long a lockstep step waits for the autopilot's command

    def validate(self) -> None:
        if self.duration_s <= 0 or self.tick_hz <= 0 or self.physics_dt_s <= 0 or self.truth_rate_hz <= 0:
            raise ValueError("durations and rates must be positive")
        if self.physics_dt_s > 1.0 / self.tick_hz:
            raise ValueError("physics_dt_s must not exceed one tick")


@dataclass(frozen=True)
class AhrsSpec:
    heading_noise_deg: float = 0.1
    heading_bias_deg: float = 0.05
    gyro_noise_dps: float = 0.05
    gyro_bias_dps: float = 0.02
    node_id: int = 30


@dataclass(frozen=True)
class DvlSpec:
    host: str = "127.0.0.1"
    port: int = 16171
    rate_hz: float = 10.0
    dead_reckoning_rate_hz: float = 5.0
    noise_mps: float = 0.003
    altitude_m: float = 8.0
    dropout_probability: float = 0.0


@dataclass(frozen=True)
class SensorsSpec:
    ahrs: AhrsSpec = field(default_factory=AhrsSpec)
    dvl: DvlSpec = field(default_factory=DvlSpec)


@dataclass(frozen=True)
class Scenario:
    name: str = "unnamed"
    description: str = ""
    vehicle: VehicleStart = field(default_factory=VehicleStart)
    track: TrackSpec = field(default_factory=TrackSpec)
    sim: SimSpec = field(default_factory=SimSpec)
    sensors: SensorsSpec = field(default_factory=SensorsSpec)
    contacts: list[dict[str, Any]] = field(default_factory=list)  # filled in by the estimation issue

    def validate(self) -> None:
        for n, e in self.track.points:
            if not (math.isfinite(n) and math.isfinite(e)):
                raise ValueError("track points must be finite")
        if self.contacts:
            raise ValueError("contacts are not simulated yet (they arrive with the sonar)")

    @classmethod
    def load(cls, path: str | Path) -> Scenario:
        return from_mapping(cls, load_toml(path), str(path))


def packaged_scenario(name: str) -> Path:
    """Path of a scenario shipped with the package, e.g. ``box``."""
    path = Path(__file__).with_name("scenarios") / f"{name}.toml"
    if not path.exists():
        raise ConfigError(f"no packaged scenario {name!r}")
    return path
