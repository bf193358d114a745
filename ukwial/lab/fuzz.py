"""``ukwial bench fuzz``: structure-aware hostile MAVLink and CAN through the autopilot's decode and
dispatch, with the SITL flying it in one process (lockstep, python-can's virtual bus).

The autopilot is armed in AUTO on a track, then each simulation tick gets a batch of MAVLink frames
(every message of the dialect, valid CRC, random fields; ``ukwial.lab.fuzz_frames``) in datagrams
from a ground station on 127.0.0.1, and a batch of random DroneCAN-shaped CAN frames on the bus.
Counted as failures, each with the frame batch that caused it:

- an exception out of ``spin_once``, or one the app's own guards caught (a handler's ``failed_*``
  rejection, a control fault, an error logged): input must be refused, never raise;
- a state that no validated command could have made (:func:`violations`): a parameter outside its
  range, a track point beyond the mission fence or not a number, a cruise speed or setpoint not
  finite or beyond the vehicle's limits, a stream faster than the cap, an ESC command out of range.

Writes ``DIR/fuzz.json``.
"""

from __future__ import annotations

import logging
import math
import socket
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.app import AutopilotApp
from autopilot.commands import arm_then_auto
from autopilot.config import AutopilotConfig, validated
from autopilot.link import MAX_STREAM_HZ
from autopilot.modes import Mode
from drivers import strict_json
from drivers.errors import ConfigError
from drivers.mavlink_framing import make_codec
from sitl.devices import ESC_NODE_ID_BASE
from sitl.scenario import Scenario, SimSpec, TrackSpec
from ukwial.demo import InProcessLoop
from ukwial.lab.fuzz_frames import CanFrames, MavlinkFrames

TRACK = [(0.0, 0.0), (60.0, 0.0), (60.0, 60.0), (0.0, 60.0)]
MAX_ESC_COMMAND = 8191
VEHICLE_MAX_MPS = 1.5  # UKWIAL's top speed, ATC_SPEED_MAX's upper bound


def violations(app: AutopilotApp) -> list[str]:
    """What no validated command could have left behind; empty when the state is one of the valid ones."""
    out: list[str] = []
    try:
        validated(app.config, "parameters")
    except ConfigError as err:
        out.append(str(err))
    core, fence = app.core, app.config.mission.max_distance_m
    for north, east in core.track:
        if not (math.isfinite(north) and math.isfinite(east)) or math.hypot(north, east) > fence:
            out.append(f"track point ({north}, {east}) beyond the {fence:g} m fence")
    # The cruise speed was checked against ATC_SPEED_MAX when set; a lower limit set later leaves it
    # above, which the controller's clamp makes harmless: its references are what is checked.
    if not (math.isfinite(core.cruise_speed_mps) and 0.0 <= core.cruise_speed_mps <= VEHICLE_MAX_MPS):
        out.append(f"cruise speed {core.cruise_speed_mps}")
    c = core.controller
    refs = (c.u_ref, c.v_ref, c.r_ref)
    if not all(math.isfinite(v) for v in refs) or max(abs(c.u_ref), abs(c.v_ref)) > 1.1 * VEHICLE_MAX_MPS:
        out.append(f"controller references u, v, r = {refs}")
    if not isinstance(core.mode, Mode):
        out.append(f"mode {core.mode!r}")
    sp = core.external
    if sp is not None:
        for name in ("vx_mps", "vy_mps", "heading_rad", "yaw_rate_radps"):
            value = getattr(sp, name)
            if value is not None and not math.isfinite(value):
                out.append(f"setpoint {name} = {value}")
    if core.hold is not None and not all(
        math.isfinite(v) for v in (core.hold.north_m, core.hold.east_m, core.hold.heading_rad)
    ):
        out.append(f"hold target {core.hold}")
    if core.yaw_target_rad is not None and not math.isfinite(core.yaw_target_rad):
        out.append(f"yaw target {core.yaw_target_rad}")
    for name, rate in app.streams.rates_hz.items():
        if not (math.isfinite(rate) and 0 < rate <= MAX_STREAM_HZ):
            out.append(f"stream {name} at {rate} Hz")
    if app.last_cycle is not None:
        cmds = app.last_cycle.esc_commands
        if len(cmds) != 6 or any(not -MAX_ESC_COMMAND <= int(c) <= MAX_ESC_COMMAND for c in cmds):
            out.append(f"ESC commands {cmds}")
    return out


class _Errors(logging.Handler):
    """Counts what the autopilot logs as an error: a guard that caught something it should not see."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.records: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        where = ""
        if record.exc_info and record.exc_info[1] is not None:
            err, tb = record.exc_info[1], record.exc_info[2]
            while tb is not None and tb.tb_next is not None:
                tb = tb.tb_next
            place = f"{tb.tb_frame.f_code.co_filename}:{tb.tb_lineno}" if tb is not None else ""
            where = f" ({type(err).__name__}: {err} at {place})"
        self.records.append(f"{record.name}: {record.getMessage()}{where}")


class FuzzSession:
    """The vehicle under fuzz: the SITL and the autopilot in one process, armed in AUTO on a box,
    a ground station socket on 127.0.0.1 and a node on the CAN bus to send from. ``feed`` delivers
    one batch of frames, runs one simulation tick, and returns what went wrong in it."""

    def __init__(
        self, seed: int = 1, rearm_every: int = 50, scenario: Scenario | None = None, record: bool = True
    ) -> None:
        self.config = config = AutopilotConfig()
        if scenario is None:
            scenario = Scenario(
                name="fuzz", track=TrackSpec(points=TRACK), sim=SimSpec(duration_s=1e6, seed=seed)
            )
        self.port = _free_udp_port()
        self.loop = InProcessLoop(scenario, config, mavlink=[f"udpin:127.0.0.1:{self.port}"], record=record)
        self.errors = _Errors()
        logging.getLogger().addHandler(self.errors)
        self.gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs.bind(("127.0.0.1", 0))
        self.gcs.setblocking(False)
        self.injector = can.Bus(interface="virtual", channel=self.loop.channel)
        self.nodes = (
            config.vehicle.node_id,
            config.can.ahrs_node_id,
            *range(ESC_NODE_ID_BASE, ESC_NODE_ID_BASE + 6),
        )
        self.codec = make_codec(0, 0)
        self.counts: Counter[str] = Counter()
        self.rearm_every = rearm_every  # ticks: a vehicle a frame disarmed is armed in AUTO again
        self.ticks = 0
        self.loop.start_auto()

    def feed(self, batch_mav: list[bytes], batch_can: list[can.Message]) -> list[tuple[str, str]]:
        """(kind, what) for each failure of this tick: "uncaught" or "violation"."""
        for datagram in _datagrams(batch_mav):
            self.gcs.sendto(datagram, ("127.0.0.1", self.port))
        for msg in batch_can:
            self.injector.send(msg)
        out = self._tick()
        _drain(self.gcs, self.codec, self.counts)
        while self.injector.recv(0.0) is not None:
            pass  # a virtual bus queues every frame of the channel for each of its buses
        self.ticks += 1
        if self.ticks % self.rearm_every == 0 and not self.loop.app.core.armed:
            for msg in arm_then_auto(self.config.vehicle.system_id):
                self.loop.send(msg)  # as a ground station would, refused or not
            self.counts["rearmed"] += self.loop.app.core.armed
        return out

    def _tick(self) -> list[tuple[str, str]]:
        app, out = self.loop.app, []
        before_faults = sum(app.faults.values())
        try:
            self.loop.tick()
        except Exception as err:  # the finding itself: reported, and the session goes on
            tb = err.__traceback__
            while tb is not None and tb.tb_next is not None:
                tb = tb.tb_next
            place = f" at {tb.tb_frame.f_code.co_filename}:{tb.tb_lineno}" if tb is not None else ""
            out.append(("uncaught", f"{type(err).__name__}: {err}{place}"))
        caught = [k for k in app.rejected if k.startswith("failed_")]
        if caught:
            out.append(("uncaught", f"handler raised: {caught}"))
            for k in caught:
                self.counts[f"handler_{k}"] += app.rejected.pop(k)
        if sum(app.faults.values()) != before_faults:
            out.append(("uncaught", f"control fault: {dict(app.faults)}"))
        if self.errors.records:
            out.append(("uncaught", "; ".join(self.errors.records[:3])))
            self.errors.records.clear()
        if bad := violations(app):
            out.append(("violation", "; ".join(bad)))
        return out

    def tally(self) -> dict[str, int]:
        app = self.loop.app
        ep = app.router.endpoints[0]
        return {
            **self.counts,
            "mavlink_received": ep.received,
            **{f"mavlink_dropped_{k}": v for k, v in ep.dropped.items()},
            **{f"can_dropped_{k}": v for k, v in app.can_port.dropped.items()},
            **{f"rejected_{k}": v for k, v in app.rejected.items()},
            "control_cycles": app.cycles,
        }

    def close(self) -> None:
        logging.getLogger().removeHandler(self.errors)
        self.injector.shutdown()
        self.gcs.close()
        self.loop.close()


@dataclass
class FuzzRun:
    """A campaign of random batches from ``MavlinkFrames`` and ``CanFrames`` through one session."""

    mavlink_frames: int
    can_frames: int
    seed: int = 1
    mavlink_per_tick: int = 40  # a few datagrams of about 1 KB each
    can_per_tick: int = 40
    failures: list[dict[str, Any]] = field(default_factory=list)

    def run(self) -> dict[str, Any]:
        rng = np.random.default_rng(self.seed)
        start = time.perf_counter()
        session = FuzzSession(self.seed)
        config = session.config
        mav = MavlinkFrames(rng, config.vehicle.system_id, config.mavlink.gcs_system_id)
        cans = CanFrames(rng, session.nodes)
        sent_mav = sent_can = 0
        try:
            while sent_mav < self.mavlink_frames or sent_can < self.can_frames:
                batch_mav = [
                    mav.frame() for _ in range(min(self.mavlink_per_tick, self.mavlink_frames - sent_mav))
                ]
                batch_can = [cans.frame() for _ in range(min(self.can_per_tick, self.can_frames - sent_can))]
                sent_mav += len(batch_mav)
                sent_can += len(batch_can)
                for kind, what in session.feed(batch_mav, batch_can):
                    self._fail(kind, what, batch_mav, batch_can)
            # One more tick, so what arrived after the last cycle is read too.
            for kind, what in session.feed([], []):
                self._fail(kind, what, [], [])
            counts = {
                "mavlink_sent": sent_mav,
                "mavlink_sent_unknown_flags": mav.unknown_flags,
                "can_sent": sent_can,
                **session.tally(),
            }
        finally:
            session.close()
        return {
            "seed": self.seed,
            "mavlink_frames": self.mavlink_frames,
            "can_frames": self.can_frames,
            "wall_s": round(time.perf_counter() - start, 1),
            "uncaught": sum(1 for f in self.failures if f["kind"] == "uncaught"),
            "violations": sum(1 for f in self.failures if f["kind"] == "violation"),
            "failures": self.failures[:20],
            "counts": dict(sorted(counts.items())),
        }

    def _fail(self, kind: str, what: str, batch_mav: list[bytes], batch_can: list[Any]) -> None:
        self.failures.append(
            {
                "kind": kind,
                "what": what,
                "mavlink": [f.hex() for f in batch_mav],
                "can": [f"{m.arbitration_id:08x}#{bytes(m.data).hex()}" for m in batch_can],
            }
        )


def _datagrams(frames: list[bytes], size: int = 1024) -> list[bytes]:
    out, current = [], b""
    for f in frames:
        if current and len(current) + len(f) > size:
            out.append(current)
            current = b""
        current += f
    return [*out, current] if current else out


def _drain(sock: socket.socket, codec: Any, counts: Counter[str]) -> None:
    """The vehicle's answers, counted by kind (and COMMAND_ACK by result): how far the frames got."""
    while True:
        try:
            data = sock.recv(65535)
        except (BlockingIOError, InterruptedError):
            return
        for msg in codec.parse_buffer(data) or []:
            kind = msg.get_type()
            if kind == "COMMAND_ACK":
                kind = f"COMMAND_ACK_{mavlink.enums['MAV_RESULT'][msg.result].name}"
            elif kind == "MISSION_ACK":
                kind = f"MISSION_ACK_{mavlink.enums['MAV_MISSION_RESULT'][msg.type].name}"
            if kind.startswith(("COMMAND_ACK", "MISSION_", "PARAM_VALUE")):
                counts[f"answer_{kind}"] += 1


def _free_udp_port() -> int:
    from ukwial.stack import free_port

    return free_port()


def run_fuzz(out: Path, frames: int, seed: int) -> dict[str, Any]:
    result = FuzzRun(mavlink_frames=frames, can_frames=frames, seed=seed).run()
    out.mkdir(parents=True, exist_ok=True)
    (out / "fuzz.json").write_text(strict_json.dumps(result, indent=1) + "\n")
    return result
