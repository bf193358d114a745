"""Building the SITL runner and the autopilot app from their configuration files."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from autopilot.app import AutopilotApp
from autopilot.companion.app import CompanionApp
from autopilot.config import AutopilotConfig, validated
from autopilot.link import Router
from drivers.canbus import DroneCANPort, open_bus
from drivers.config import CanSpec, parse_host_port
from drivers.dvl import DvlClient
from drivers.mavlink_port import open_endpoint
from drivers.mavlink_signing import Signing, load_key
from drivers.ping360 import Ping360Client
from drivers.tlog import JsonLinesWriter, TlogWriter
from sitl.devices import DvlServer
from sitl.model import VehicleModel
from sitl.scenario import Scenario
from sitl.simulator import Simulator, SitlRunner, open_truth_log
from sitl.sonar import SonarServer


def build_sitl(
    scenario: Scenario,
    can: CanSpec,
    *,
    truth_log: str | Path | None = None,
    dvl_port: int | None = None,
    with_dvl: bool = True,
    sonar_port: int | None = None,
) -> SitlRunner:
    model = VehicleModel.load(scenario.sim.model or None)
    sim = Simulator(scenario, model)
    dvl = None
    if with_dvl:
        spec = scenario.sensors.dvl
        dvl = DvlServer(spec.host, spec.port if dvl_port is None else dvl_port)
        dvl.open()
    sonar = None
    if scenario.sensors.sonar.enabled:
        spec = scenario.sensors.sonar
        if sonar_port is not None:
            spec = dataclasses.replace(spec, port=sonar_port)
        sonar = SonarServer(spec, np.random.default_rng(scenario.sim.seed + 1000))
        sonar.open()
    port = DroneCANPort(open_bus(can), None)  # a listener; the devices are nodes of their own
    return SitlRunner(sim, port, dvl, open_truth_log(truth_log), sonar)


def build_autopilot(
    config: AutopilotConfig,
    can: CanSpec | None = None,
    *,
    state_dir: Path | None = None,
    track_forced: bool = False,
) -> AutopilotApp:
    """The autopilot from its config. ``state_dir`` (mission, parameters, .tlog) defaults to the config's."""
    can = can or CanSpec.parse(config.can.bus)
    host, port = parse_host_port(config.dvl.address, "dvl.address")
    state = Path(os.path.expanduser(config.storage.state_dir)) if state_dir is None else state_dir
    state.mkdir(parents=True, exist_ok=True)
    m = config.mavlink
    endpoints = [
        open_endpoint(e, max_peers=m.max_peers, peer_timeout_s=m.peer_timeout_s) for e in m.endpoints
    ]
    tlog = (
        TlogWriter(state / "logs" / "ukwial.tlog", int(m.tlog_max_mb * 1e6), m.tlog_keep) if m.tlog else None
    )
    key = load_key(os.path.expanduser(m.signing_key)) if m.signing_key else None
    signing = Signing(key, store=state / "signing_timestamp")
    router = Router(
        endpoints,
        config.vehicle.system_id,
        config.vehicle.component_id,
        tlog,
        signing=signing,
        forwarding=frozenset(m.forward),
    )
    port_can = DroneCANPort(open_bus(can), config.vehicle.node_id)
    sonar, contact_log = _sonar(config, state)
    return AutopilotApp(
        config,
        port_can,
        DvlClient(host, port),
        router,
        state,
        sonar=sonar,
        track_forced=track_forced,
        contact_log=contact_log,
    )


def _sonar(config: AutopilotConfig, state: Path) -> tuple[Ping360Client | None, JsonLinesWriter | None]:
    """The Ping360 client of ``[sonar]`` (None when it is off) and the contact log beside it."""
    if not config.sonar.enabled:
        return None, None
    host, port = parse_host_port(config.sonar.address, "sonar.address")
    sonar = Ping360Client(host, port, config.sonar.scan_profile())
    if not config.sonar.contact_log:
        return sonar, None
    size = int(config.sonar.contact_log_max_mb * 1e6)
    return sonar, JsonLinesWriter(state / "logs" / "contacts.jsonl", size, config.mavlink.tlog_keep)


def build_companion(config: AutopilotConfig, *, state_dir: Path | None = None) -> CompanionApp:
    """``ukwial companion``: the FC link first, then the ground stations heard directly; the sonar."""
    c, m = config.companion, config.mavlink
    specs = [c.fc, *c.gcs]
    endpoints = [open_endpoint(e, max_peers=m.max_peers, peer_timeout_s=m.peer_timeout_s) for e in specs]
    state = Path(os.path.expanduser(config.storage.state_dir)) if state_dir is None else state_dir
    state.mkdir(parents=True, exist_ok=True)
    key = load_key(os.path.expanduser(m.signing_key)) if m.signing_key else None
    signing = Signing(key, store=state / "companion_signing_timestamp")
    router = Router(endpoints, c.fc_system_id, c.component_id, signing=signing)
    sonar, contact_log = _sonar(config, state)
    return CompanionApp(config, router, sonar=sonar, contact_log=contact_log)


def with_overrides(
    config: AutopilotConfig,
    *,
    mavlink: list[str] | None = None,
    forward: list[str] | None = None,
    signing_key: str | None = None,
    dvl: str | None = None,
    track: list[tuple[float, float]] | None = None,
    sonar: str | None = None,
) -> AutopilotConfig:
    if mavlink is not None:
        # Endpoints named on the command line forward between themselves only when asked to.
        config = dataclasses.replace(
            config, mavlink=dataclasses.replace(config.mavlink, endpoints=mavlink, forward=forward or [])
        )
    if signing_key is not None:
        config = dataclasses.replace(
            config, mavlink=dataclasses.replace(config.mavlink, signing_key=signing_key)
        )
    if dvl is not None:
        parse_host_port(dvl, "--dvl")
        config = dataclasses.replace(config, dvl=dataclasses.replace(config.dvl, address=dvl))
    if sonar is not None:
        parse_host_port(sonar, "--sonar")
        config = dataclasses.replace(config, sonar=dataclasses.replace(config.sonar, address=sonar))
    if track is not None:
        config = dataclasses.replace(config, mission=dataclasses.replace(config.mission, track=track))
    return validated(config, "command line")
