"""When the companion flies the FC, as ArduSub accepts it: the mode switch, the setpoint stream and the
hand-back, and standing down the moment anyone else takes the vehicle.

A pure state machine: ``step`` is given what the FC reports (:class:`FcView`), what the shadow
avoidance made of the situation (its :class:`Command` and setpoint) and returns the messages to send
the FC. With a position estimate the manoeuvre flies in GUIDED on SET_POSITION_TARGET_LOCAL_NED
(velocity plus yaw or yaw rate, well inside ArduSub's 3 s velocity timeout); after the return to the
track the active mission item is set again and AUTO resumes the mission where it was.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.avoidance.types import Command, Phase
from autopilot.companion.fc_view import FcView
from autopilot.modes import Mode
from autopilot.setpoint import Setpoint, SetpointError, outgoing_velocity


class Stage(StrEnum):
    WATCHING = "watching"  # the FC flies its mission; the shadow avoidance runs beside it
    TAKING = "taking"  # GUIDED asked for
    AVOIDING = "avoiding"  # the FC in GUIDED on our setpoints
    HANDING_BACK = "handing_back"  # the mission item set again and AUTO asked for
    STOOD_DOWN = "stood_down"  # someone else took the vehicle: nothing is sent until re-enabled


FLYING = frozenset({Stage.TAKING, Stage.AVOIDING, Stage.HANDING_BACK})  # the companion has the FC


def mode_command(view: FcView, mode: Mode) -> mavlink.MAVLink_command_long_message:
    """DO_SET_MODE for the FC, in ArduSub's custom modes."""
    flag = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return mavlink.MAVLink_command_long_message(
        view.system_id, view.component_id, mavlink.MAV_CMD_DO_SET_MODE, 0, flag, int(mode), 0, 0, 0, 0, 0
    )


@dataclass
class Takeover:
    setpoint_period_s: float = 0.1
    mode_retry_s: float = 1.0
    max_mode_requests: int = 3
    stage: Stage = Stage.WATCHING
    events: list[tuple[int, str]] = field(default_factory=list)
    setpoints_sent: int = 0
    setpoints_refused: int = 0  # non-finite or out of range: not sent, ArduSub's timeout then holds
    stand_down: bool = False  # set with STOOD_DOWN: the owner turns its AVD_ENABLE off
    _asked_s: float = 0.0  # FC time (its clock, when it has told us one)
    _requests: int = 0
    _sent_s: float = -1e9
    _resume_seq: int = 1
    _asked_mode: Mode | None = None
    _holding: bool = False

    def _announce(self, text: str, severity: int = mavlink.MAV_SEVERITY_NOTICE) -> None:
        self.events.append((severity, text[:50]))

    def _mode(self, view: FcView, mode: Mode, now_s: float) -> Any:
        self._asked_s, self._requests, self._asked_mode = view.fc_time(now_s), self._requests + 1, mode
        return mode_command(view, mode)

    def _ask_again(self, view: FcView, mode: Mode, now_s: float) -> list[Any]:
        """The mode asked for, again after ``mode_retry_s`` of the FC's time (a busy FC, or a slowed
        lockstep simulation, answers on its own clock); standing down after the last try."""
        if view.fc_time(now_s) - self._asked_s < self.mode_retry_s:
            return []
        if self._requests >= self.max_mode_requests:
            out = self._release(view, now_s) if mode == Mode.GUIDED else []
            self._give_up(f"{mode.name} not confirmed")
            return out
        return [self._mode(view, mode, now_s)]

    def _release(self, view: FcView, now_s: float) -> list[Any]:
        """AUTO at the item it flew, asked for after the unanswered GUIDED requests: delivered in order
        behind them, it undoes a late acceptance that would leave the FC holding in GUIDED with no
        setpoints, and changes nothing for an FC still in AUTO."""
        fc = (view.system_id, view.component_id)
        return [
            mavlink.MAVLink_mission_set_current_message(*fc, self._resume_seq),
            self._mode(view, Mode.AUTO, now_s),
        ]

    def on_ack(self, msg: Any, view: FcView) -> None:
        """A COMMAND_ACK of the FC for one of our mode requests. Accepted, the FC is in that mode now:
        its next HEARTBEAT will say so, and one that says otherwise is the operator's doing."""
        if int(msg.command) != mavlink.MAV_CMD_DO_SET_MODE:
            return
        accepted = int(msg.result) == mavlink.MAV_RESULT_ACCEPTED
        if accepted and self._asked_mode is not None:
            view.mode = int(self._asked_mode)
        if self.stage == Stage.TAKING:
            if accepted:
                self.stage = Stage.AVOIDING
            elif self._requests >= self.max_mode_requests:
                self._give_up("GUIDED refused")
        elif self.stage == Stage.HANDING_BACK and accepted:
            self.stage = Stage.WATCHING
            self._requests = 0
            self._announce("Avoidance: handed back, mission resumes")

    def _give_up(self, why: str) -> None:
        self.stage, self.stand_down = Stage.STOOD_DOWN, True
        self._announce(f"Avoidance off: {why}", mavlink.MAV_SEVERITY_WARNING)

    def operator_override(self, why: str) -> None:
        """Someone else commands the vehicle (a mode change, disarm, MANUAL_CONTROL): hand it over."""
        if self.flying:
            self._give_up(why)

    @property
    def flying(self) -> bool:
        return self.stage in FLYING

    def position_lost(self) -> None:
        """No position mid-takeover: nothing is sent, so the FC's setpoint timeout holds the vehicle;
        handing back to AUTO would steer for the track, across the contact."""
        if not self._holding:
            self._holding = True
            self._announce("Avoidance: no position, FC left to hold", mavlink.MAV_SEVERITY_WARNING)

    def suspend(self, why: str) -> None:
        """Another rule of ours takes the FC (the sonar-loss failsafe): no more setpoints, and its
        mode change is not taken for the operator's; watching again, not stood down."""
        self._asked_mode = None  # the FC's next acknowledgement answers the other rule's request
        if self.flying:
            self.stage, self._requests = Stage.WATCHING, 0
            self._announce(f"Avoidance: {why}", mavlink.MAV_SEVERITY_WARNING)

    def re_enable(self) -> None:
        if self.stage == Stage.STOOD_DOWN:
            self.stage, self.stand_down, self._requests = Stage.WATCHING, False, 0
            self._announce("Avoidance on: watching")

    def step(
        self,
        now_s: float,
        view: FcView,
        cmd: Command | None,
        setpoint: Setpoint | None,
        resume_seq: int | None,
        position: bool,
    ) -> list[Any]:
        """The messages for the FC this cycle. ``resume_seq``: the mission item to resume at."""
        out: list[Any] = []
        self._holding = False
        manoeuvring = cmd is not None and cmd.phase != Phase.TRACK
        if self.stage == Stage.WATCHING:
            if manoeuvring and view.mode == Mode.AUTO and view.armed and position:
                self._resume_seq = resume_seq or 1
                self._requests = 0
                self.stage = Stage.TAKING
                self._announce("Avoidance: taking over in GUIDED")
                out.append(self._mode(view, Mode.GUIDED, now_s))
            return out
        if self.stage == Stage.STOOD_DOWN:
            return out
        if not view.armed:
            self._give_up("disarmed")
            return out
        if self.stage == Stage.TAKING:
            if view.mode not in (Mode.AUTO, Mode.GUIDED):
                self._give_up(f"mode {view.mode} set by the operator")
                return out
            if view.mode != Mode.GUIDED:
                return self._ask_again(view, Mode.GUIDED, now_s)
            self.stage = Stage.AVOIDING  # the ACK was lost; the heartbeat says GUIDED
        if self.stage == Stage.AVOIDING and view.mode != Mode.GUIDED:
            self._give_up(f"mode {view.mode} set by the operator")
            return out
        if self.stage == Stage.HANDING_BACK and view.mode not in (Mode.GUIDED, Mode.AUTO):
            self._give_up(f"mode {view.mode} set by the operator")
            return out
        if self.stage == Stage.AVOIDING and not manoeuvring:
            self._resume_seq = resume_seq or self._resume_seq
            self.stage = Stage.HANDING_BACK
            self._requests = 0
            self._announce(f"Avoidance: back on track, AUTO at item {self._resume_seq}")
            fc = (view.system_id, view.component_id)
            out.append(mavlink.MAVLink_mission_set_current_message(*fc, self._resume_seq))
            out.append(self._mode(view, Mode.AUTO, now_s))
            return out  # AUTO asked for: a setpoint now would only be refused outside GUIDED
        elif self.stage == Stage.HANDING_BACK:
            if view.mode == Mode.AUTO:
                self.stage = Stage.WATCHING  # the ACK was lost; the heartbeat says AUTO
                return out
            return self._ask_again(view, Mode.AUTO, now_s)
        # Within a tenth of the period: a send due on a cycle boundary is not put off a whole cycle.
        if setpoint is not None and now_s - self._sent_s >= 0.9 * self.setpoint_period_s:
            self._sent_s = now_s
            try:
                msg = outgoing_velocity(
                    setpoint,
                    time_boot_ms=int(now_s * 1000),
                    target_system=view.system_id,
                    target_component=view.component_id,
                )
            except SetpointError:
                self.setpoints_refused += 1
                return out
            self.setpoints_sent += 1
            out.append(msg)
        return out
