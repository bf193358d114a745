"""The mission protocol's download side (MISSION_REQUEST_LIST -> COUNT -> REQUEST_INT -> ITEM_INT -> ACK),
as a ground station runs it against the FC: a pure state machine, retried on a timeout."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mission import MissionItem

MISSION = mavlink.MAV_MISSION_TYPE_MISSION


@dataclass
class MissionDownload:
    target_system: int = 1
    target_component: int = 1
    timeout_s: float = 1.0
    max_retries: int = 5
    items: list[MissionItem] | None = None  # the last complete download
    failures: int = 0
    _count: int | None = None
    _got: list[MissionItem] = field(default_factory=list)
    _active: bool = False
    _deadline_s: float = 0.0
    _retries: int = 0

    @property
    def active(self) -> bool:
        return self._active

    def start(self, now_s: float) -> list[Any]:
        self._active, self._count, self._got, self._retries = True, None, [], 0
        self._deadline_s = now_s + self.timeout_s
        return [self._list()]

    def _list(self) -> Any:
        t = (self.target_system, self.target_component)
        return mavlink.MAVLink_mission_request_list_message(*t, MISSION)

    def _request(self) -> Any:
        return mavlink.MAVLink_mission_request_int_message(
            self.target_system, self.target_component, len(self._got), MISSION
        )

    def _ack(self, result: int) -> Any:
        return mavlink.MAVLink_mission_ack_message(self.target_system, self.target_component, result, MISSION)

    def handle(self, msg: Any, now_s: float) -> list[Any]:
        """One FC message of the download; returns what to send back."""
        if not self._active or getattr(msg, "mission_type", MISSION) != MISSION:
            return []
        kind = msg.get_type()
        if kind == "MISSION_COUNT" and self._count is None:
            self._count = int(msg.count)
            self._deadline_s, self._retries = now_s + self.timeout_s, 0
            if self._count == 0:
                return self._finish([], mavlink.MAV_MISSION_ACCEPTED)
            return [self._request()]
        if kind == "MISSION_ITEM_INT" and self._count is not None and int(msg.seq) == len(self._got):
            # Every item is kept: the track is made of the NAV_WAYPOINTs, the rest is the FC's business.
            self._got.append(MissionItem.from_message(msg))
            self._deadline_s, self._retries = now_s + self.timeout_s, 0
            if len(self._got) == self._count:
                return self._finish(self._got, mavlink.MAV_MISSION_ACCEPTED)
            return [self._request()]
        return []

    def _finish(self, items: list[MissionItem], result: int) -> list[Any]:
        self.items, self._active = list(items), False
        return [self._ack(result)]

    def tick(self, now_s: float) -> list[Any]:
        """Resend the pending request after a timeout; give up after ``max_retries``."""
        if not self._active or now_s < self._deadline_s:
            return []
        if self._retries >= self.max_retries:
            self._active = False
            self.failures += 1
            return []
        self._retries += 1
        self._deadline_s = now_s + self.timeout_s
        return [self._list() if self._count is None else self._request()]
