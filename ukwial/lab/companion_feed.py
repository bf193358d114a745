"""The fast runner's companion feed: the avoidance off board, as ``ukwial companion`` flies an FC,
over a modelled MAVLink path.

The FC is a :class:`VehicleCore` with its own avoidance off, flying the mission in AUTO. The companion
is a :class:`CompanionCore`, the process's own decisions, given the FC's telemetry at the rates it asks
for (HEARTBEAT 1 Hz, ATTITUDE 20 Hz, LOCAL_POSITION_NED 10 Hz, MISSION_CURRENT 1 Hz) and the tracked
contacts, which it tracks on the own ship that telemetry tells it. Its mode requests, mission item and
setpoints reach the FC's command handling (``VehicleCore.handle``) and the FC's replies come back,
each way after ``latency_s`` and each message lost with probability ``loss``. Every message is packed
and parsed by pymavlink on the way. What the path leaves out: the mission download (the companion is
given the track) and the routing policy, both tested with the process.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import telemetry
from autopilot.avoidance.types import Command
from autopilot.companion.core import SHADOW_PERIOD_S, STREAMS_HZ, CompanionCore
from autopilot.companion.fc_view import FcView
from autopilot.companion.takeover import Takeover
from autopilot.config import CompanionSection
from autopilot.vehicle import CoreParams, CycleOutput, VehicleCore
from estimation.navigation import OwnShip

# The FC's streams to the companion (period, s): its heartbeat and what the companion asks for (the
# home position aside: the runner gives the companion the track in the FC's frame).
FC_STREAMS_S = {"HEARTBEAT": 1.0} | {k: 1.0 / hz for k, hz in STREAMS_HZ.items() if k != "HOME_POSITION"}


@dataclass(frozen=True)
class LinkModel:
    """The MAVLink path between the companion and the FC."""

    setpoint_rate_hz: float = CompanionSection().setpoint_rate_hz  # the process's default
    latency_s: float = 0.1  # each way
    loss: float = 0.0  # the probability a message is lost, each way

    def __post_init__(self) -> None:
        if not (self.setpoint_rate_hz > 0 and self.latency_s >= 0 and 0 <= self.loss < 1):
            raise ValueError("link: setpoint rate > 0, latency >= 0, 0 <= loss < 1")


@dataclass
class DelayLine:
    """One direction of the link: each message packed as ``src`` sends it, parsed on arrival."""

    latency_s: float
    loss: float
    rng: np.random.Generator
    src: tuple[int, int]
    sent: int = 0
    lost: int = 0
    _queue: list[tuple[float, int, bytes]] = field(default_factory=list)
    _mav: Any = None
    _parser: Any = None

    def __post_init__(self) -> None:
        self._mav = mavlink.MAVLink(None, srcSystem=self.src[0], srcComponent=self.src[1])
        self._parser = mavlink.MAVLink(None)

    def send(self, msg: Any, now_s: float) -> None:
        self.sent += 1
        if self.loss > 0 and self.rng.random() < self.loss:
            self.lost += 1
            return
        heapq.heappush(self._queue, (now_s + self.latency_s, self.sent, bytes(msg.pack(self._mav))))

    def due(self, now_s: float) -> list[Any]:
        out = []
        while self._queue and self._queue[0][0] <= now_s + 1e-9:
            out.append(self._parser.decode(bytearray(heapq.heappop(self._queue)[2])))
        return out


@dataclass
class OffBoard:
    """The FC flown by the companion over the link; the runner's sim obeys the FC's thrusters."""

    vehicle: VehicleCore  # the FC
    companion: CompanionCore
    up: DelayLine  # companion -> FC
    down: DelayLine  # FC -> companion
    _next_s: dict[str, float] = field(default_factory=dict)
    _next_cycle_s: float = 0.0

    @classmethod
    def build(
        cls, params: CoreParams, track: list[tuple[float, float]], link: LinkModel, rng: np.random.Generator
    ) -> OffBoard:
        fc = VehicleCore(replace_avoidance(params, enabled=False), track)
        view = FcView(params.system_id, params.component_id)
        comp = CompanionCore(params, view, Takeover(setpoint_period_s=1.0 / link.setpoint_rate_hz))
        comp.set_mission(list(track), list(range(1, len(track) + 1)))
        ids = (params.system_id, params.component_id)
        up = DelayLine(link.latency_s, link.loss, rng, (params.system_id, comp.component_id))
        return cls(fc, comp, up, DelayLine(link.latency_s, link.loss, rng, ids))

    @property
    def brain(self) -> VehicleCore:
        """The core whose avoidance decides, its contacts fed by the tracker."""
        return self.companion.shadow

    def own_estimate(self, own: OwnShip, t: float) -> OwnShip | None:
        """The own ship as the companion knows it: the FC's telemetry, carried on to ``t``."""
        return self.companion.view.own_ship(t)

    def step(self, own: OwnShip, t: float) -> tuple[CycleOutput, Command | None]:
        """One tick: the FC's telemetry of ``t`` out, what is due delivered to the companion, its cycle,
        what is due delivered to the FC, and the FC's step; the FC's output and the shadow's command.
        With no latency the companion steers on the state of ``t``, as the onboard core does."""
        self._telemetry(own, t)
        for msg in self.down.due(t):
            self.companion.take(msg, t)
        if t >= self._next_cycle_s - 1e-9:
            self._next_cycle_s = t + SHADOW_PERIOD_S
            seen = self.own_estimate(own, t)
            if seen is not None:
                for msg in self.companion.cycle(seen, t):
                    self.up.send(msg, t)
        for msg in self.up.due(t):
            self._to_fc(msg, t)
        out = self.vehicle.step(own, t)
        last = self.companion.last_cycle
        return out, None if last is None else last.avoidance

    def _to_fc(self, msg: Any, t: float) -> None:
        if msg.get_type() == "MISSION_SET_CURRENT":
            # As ``ukwial autopilot`` does: item k is turn point k - 1.
            if self.vehicle.set_current(int(msg.seq) - 1):
                self.down.send(self._mission_current(), t)
            return
        for reply in self.vehicle.handle(msg, t):
            self.down.send(reply, t)

    def _mission_current(self) -> Any:
        fc = self.vehicle
        g = fc.guidance
        seq = g.index + 1 if g is not None and not g.complete else max(fc.start_index + 1, 1)
        return mavlink.MAVLink_mission_current_message(seq, len(fc.track))

    def _telemetry(self, own: OwnShip, t: float) -> None:
        ms = round(t * 1000) & 0xFFFFFFFF
        for name, period in FC_STREAMS_S.items():
            if t < self._next_s.get(name, 0.0) - 1e-9:
                continue
            self._next_s[name] = t + period
            if name == "HEARTBEAT":
                msg = telemetry.heartbeat(self.vehicle.mode, self.vehicle.armed)
            elif name == "ATTITUDE":
                msg = telemetry.attitude(own, ms)
            elif name == "LOCAL_POSITION_NED":
                msg = telemetry.local_position(own, ms)
            else:
                msg = self._mission_current()
            self.down.send(msg, t)


def replace_avoidance(params: CoreParams, **changes: Any) -> CoreParams:
    return replace(params, avoidance=replace(params.avoidance, **changes))
