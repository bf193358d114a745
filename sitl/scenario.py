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

from drivers.config import from_mapping, load_toml
from drivers.errors import ConfigError
from sitl.battery import BatterySpec
from sitl.contacts import ContactSpec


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
    clock_reset_at_s: float = -1.0  # fault: the node's clock restarts from 0 here (a reboot); -1 never


@dataclass(frozen=True)
class DvlSpec:
    host: str = "127.0.0.1"
    port: int = 16171
    rate_hz: float = 10.0
    dead_reckoning_rate_hz: float = 5.0
    noise_mps: float = 0.003
    altitude_m: float = 8.0
    dropout_probability: float = 0.0
    future_stamp_at_s: float = -1.0  # fault: the first report from here is stamped 600 s on; -1 never


@dataclass(frozen=True)
class SonarSpec:
    """The scanning sonar, speaking the Ping360 protocol over UDP. It answers what it is asked (range,
    angle, samples come with each request, as a Ping360's do); the transducer sets the beam."""

    enabled: bool = True
    host: str = "127.0.0.1"
    port: int = 12345  # the Ethernet Ping360's UDP port
    beam_deg: float = 3.0  # two-way -3 dB beam width: 3 deg long-range class, 2 deg for a Ping360
    false_echo_rate_per_ping: float = 0.002  # about one false echo in ten long-range sweeps
    reverberation_level: float = 10.0  # mean background intensity in counts (0-255)
    contact_level: float = 120.0  # mean echo of a -10 dB target after the sonar's TVG, counts
    speed_of_sound_mps: float = 1500.0
    off_at_s: float = -1.0  # fault: the sonar stops answering here (its socket closed); -1 never
    off_for_s: float = 10.0  # and answers again, on the same port, this much later

    def validate(self) -> None:
        if not 0.5 <= self.beam_deg <= 20 or self.speed_of_sound_mps <= 0:
            raise ValueError("beam_deg in [0.5, 20] and a positive speed of sound")
        if self.off_for_s < 0:
            raise ValueError("sonar off_for_s must not be negative")

    def silent_at(self, t_s: float) -> bool:
        """Whether the fault has the sonar silent at simulated time ``t_s``."""
        return 0.0 <= self.off_at_s <= t_s < self.off_at_s + self.off_for_s


@dataclass(frozen=True)
class SensorsSpec:
    ahrs: AhrsSpec = field(default_factory=AhrsSpec)
    dvl: DvlSpec = field(default_factory=DvlSpec)
    sonar: SonarSpec = field(default_factory=SonarSpec)
    battery: BatterySpec = field(default_factory=BatterySpec)


@dataclass(frozen=True)
class EscSpec:
    """The six ESC nodes as they are set up, per physical slot (front_starboard, front_port,
    aft_starboard, aft_port, then the vertical pair): the ``esc_index`` and ``ctl_dir`` each one is
    configured with (empty: 0-5 and 0), whether they ask for a dynamic node id, and when one goes
    silent (sim seconds; empty or negative: never)."""

    dynamic_node_id: bool = False
    index: list[int] = field(default_factory=list)
    direction: list[int] = field(default_factory=list)
    stop_at_s: list[float] = field(default_factory=list)
    serial: str = "ukwial-sitl"  # with the slot, the seed of each ESC's unique id

    def validate(self) -> None:
        for name, values in (
            ("index", self.index),
            ("direction", self.direction),
            ("stop_at_s", self.stop_at_s),
        ):
            if values and len(values) != 6:
                raise ValueError(f"escs.{name} needs one value per ESC (6)")
        if any(not 0 <= i <= 31 for i in self.index):
            raise ValueError("escs.index values are 0-31")
        if any(d not in (0, 1) for d in self.direction):
            raise ValueError("escs.direction values are 0 (normal) or 1 (reversed)")


@dataclass(frozen=True)
class Scenario:
    name: str = "unnamed"
    description: str = ""
    # The safe distance D_b this encounter is judged by (``ukwial encounter``); 0: not given.
    safe_distance_m: float = 0.0
    vehicle: VehicleStart = field(default_factory=VehicleStart)
    track: TrackSpec = field(default_factory=TrackSpec)
    sim: SimSpec = field(default_factory=SimSpec)
    sensors: SensorsSpec = field(default_factory=SensorsSpec)
    contacts: list[ContactSpec] = field(default_factory=list)
    escs: EscSpec = field(default_factory=EscSpec)

    def validate(self) -> None:
        for n, e in self.track.points:
            if not (math.isfinite(n) and math.isfinite(e)):
                raise ValueError("track points must be finite")
        if not (math.isfinite(self.safe_distance_m) and self.safe_distance_m >= 0):
            raise ValueError("safe_distance_m must be a finite distance (0: not given)")
        ids = [c.id for c in self.contacts]
        if len(ids) != len(set(ids)):
            raise ValueError("contact ids must be unique")

    @classmethod
    def load(cls, path: str | Path) -> Scenario:
        return from_mapping(cls, load_toml(path), str(path))


def packaged_scenario(name: str) -> Path:
    """Path of a scenario shipped with the package, e.g. ``box``."""
    path = Path(__file__).with_name("scenarios") / f"{name}.toml"
    if not path.exists():
        raise ConfigError(f"no packaged scenario {name!r}")
    return path
