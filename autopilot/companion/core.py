"""The companion's decisions without its I/O: what the FC reports, the shadow avoidance on the FC's
mission, and the takeover's messages back. ``ukwial companion`` (``autopilot.companion.app``) wraps it
in sockets and a sonar; the fast encounter runner's companion feed wraps it in a modelled link, so
the campaign measures the same decisions the process makes.

The shadow is a :class:`VehicleCore` that never arms: it runs the same guidance, tracker feed and
avoidance as ``ukwial autopilot`` on the FC's mission, so both deployments decide alike; only its
setpoints leave, and only while the takeover flies the FC.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.companion.fc_view import FcView
from autopilot.companion.takeover import Takeover
from autopilot.modes import Mode
from autopilot.vehicle import CoreParams, CycleOutput, VehicleCore
from estimation.navigation import OwnShip

# What the companion asks the FC to stream (Hz), by MAV_CMD_SET_MESSAGE_INTERVAL.
STREAMS_HZ = {"ATTITUDE": 20.0, "LOCAL_POSITION_NED": 10.0, "MISSION_CURRENT": 1.0, "HOME_POSITION": 0.5}
SHADOW_PERIOD_S = 0.05  # the shadow's cycle, on the companion's clock


@dataclass
class CompanionCore:
    params: CoreParams  # the shadow's: our avoidance, the FC's ids are in ``view``
    view: FcView
    takeover: Takeover
    component_id: int = mavlink.MAV_COMP_ID_OBSTACLE_AVOIDANCE
    shadow: VehicleCore = field(init=False)
    waypoint_seqs: list[int] = field(default_factory=list)  # mission seq of each turn point
    last_cycle: CycleOutput | None = None
    _seq_synced: int | None = None

    def __post_init__(self) -> None:
        self.shadow = VehicleCore(self.params, [])

    def take(self, msg: Any, now_s: float) -> bool:
        """One message: the FC's telemetry into the view (True), an acknowledgement of one of our mode
        requests to the takeover."""
        if self.view.update(msg, now_s):
            return True
        if (
            self.view.is_fc(msg)
            and msg.get_type() == "COMMAND_ACK"
            and getattr(msg, "target_component", 0) == self.component_id
        ):
            self.takeover.on_ack(msg, self.view)
        return False

    def set_mission(self, track: list[tuple[float, float]], seqs: list[int]) -> bool:
        """The FC's turn points and their mission seqs; True when they changed."""
        if track == self.shadow.track and seqs == self.waypoint_seqs:
            return False
        self.waypoint_seqs = list(seqs)
        self.shadow.set_track(track)
        self._seq_synced = None
        return True

    def cycle(self, own: OwnShip, now_s: float, pump: Callable[[], None] = lambda: None) -> list[Any]:
        """One shadow cycle on the FC's own ship; the messages for the FC. ``pump`` serves a background
        planner before and after the step."""
        if not own.healthy:
            # The shadow waits, its state kept, for the position: a second's gap in LOCAL_POSITION_NED
            # would otherwise end its AUTO (and restart its avoidance) or its manoeuvre.
            if self.takeover.flying:
                self.takeover.position_lost()
            return []
        self._sync_shadow()
        pump()
        out = self.shadow.step(own, own.stamp_s)
        pump()
        self.last_cycle = out
        index = self.shadow.active_index
        seqs = self.waypoint_seqs
        resume = seqs[index] if index is not None and index < len(seqs) else None
        return self.takeover.step(now_s, self.view, out.avoidance, out.setpoint, resume, own.healthy)

    def _sync_shadow(self) -> None:
        """The shadow flies what the FC flies: AUTO on its mission at its current item while the FC is
        in AUTO, and stays in AUTO while the takeover flies the FC; otherwise it watches only."""
        if self.takeover.flying:
            return
        v = self.view
        want_auto = v.mode == Mode.AUTO and v.armed and bool(self.shadow.track)
        if not want_auto:
            if self.shadow.mode != Mode.MANUAL:
                self.shadow.set_mode(Mode.MANUAL)
            self._seq_synced = None
            return
        if self.shadow.own is None:
            return  # the first step gives it the own ship
        if self.shadow.mode != Mode.AUTO:
            self.shadow.set_mode(Mode.AUTO)
            self._seq_synced = None
        seq = v.current_seq
        if seq is not None and seq != self._seq_synced:
            later = [k for k, s in enumerate(self.waypoint_seqs) if s >= seq]
            if later:
                self.shadow.set_current(later[0])
            self._seq_synced = seq
