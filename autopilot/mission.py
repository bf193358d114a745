"""The MAVLink mission protocol (upload, download, clear, set current) and the mission store.

Follows the protocol as specified (mavlink.io, "Mission Protocol"): the vehicle drives an upload with
MISSION_REQUEST_INT, re-requesting after a timeout up to a retry limit, and ends it with MISSION_ACK.
As in ArduPilot, item 0 is the home position and items 1..N are the mission; NAV_WAYPOINT items form
the preset track. Global coordinates map to the local NED frame through the configured origin
(flat-earth, adequate over the few kilometres a survey covers). The mission persists in QGC WPL 110.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.storage import durable_write

log = logging.getLogger(__name__)

EARTH_RADIUS_M = 6378137.0
TIMEOUT_S = 1.5  # the protocol's default item timeout
RETRIES = 5
MAX_ITEMS = 500
GLOBAL_FRAMES = (
    mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
)
LOCAL_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED,)
SUPPORTED_COMMANDS = (mavlink.MAV_CMD_NAV_WAYPOINT,)


@dataclass(frozen=True)
class Origin:
    lat_deg: float
    lon_deg: float

    def to_ned(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        north = math.radians(lat_deg - self.lat_deg) * EARTH_RADIUS_M
        east = math.radians(lon_deg - self.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg))
        return north, east

    def to_global(self, north_m: float, east_m: float) -> tuple[float, float]:
        lat = self.lat_deg + math.degrees(north_m / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg))))
        return lat, lon


@dataclass(frozen=True)
class MissionItem:
    """One item as MISSION_ITEM_INT carries it (x, y: degE7 in global frames, metres*1e4 in local)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @classmethod
    def from_message(cls, m: Any) -> MissionItem:
        return cls(
            int(m.seq),
            int(m.frame),
            int(m.command),
            int(m.current),
            int(m.autocontinue),
            float(m.param1),
            float(m.param2),
            float(m.param3),
            float(m.param4),
            int(m.x),
            int(m.y),
            float(m.z),
        )

    def to_message(
        self, target_system: int, target_component: int
    ) -> mavlink.MAVLink_mission_item_int_message:
        return mavlink.MAVLink_mission_item_int_message(
            target_system,
            target_component,
            self.seq,
            self.frame,
            self.command,
            self.current,
            self.autocontinue,
            self.param1,
            self.param2,
            self.param3,
            self.param4,
            self.x,
            self.y,
            self.z,
            mavlink.MAV_MISSION_TYPE_MISSION,
        )

    def position_ned(self, origin: Origin) -> tuple[float, float]:
        if self.frame in LOCAL_FRAMES:
            return self.x / 1e4, self.y / 1e4
        return origin.to_ned(self.x / 1e7, self.y / 1e7)


class MissionError(ValueError):
    def __init__(self, result: int, text: str) -> None:
        super().__init__(text)
        self.result = result


def validate(item: MissionItem, origin: Origin | None = None, max_distance_m: float = math.inf) -> None:
    # NaN in param1-4 means "use the default / keep the current value" (the mission protocol's rule;
    # MAVSDK sends it for an unset yaw). Infinities, and a non-finite position, are errors.
    if any(math.isinf(v) for v in (item.param1, item.param2, item.param3, item.param4)):
        raise MissionError(mavlink.MAV_MISSION_INVALID, f"item {item.seq}: infinite parameter")
    if not math.isfinite(item.z):
        raise MissionError(mavlink.MAV_MISSION_INVALID_PARAM7, f"item {item.seq}: non-finite z")
    if item.frame not in GLOBAL_FRAMES + LOCAL_FRAMES:
        raise MissionError(mavlink.MAV_MISSION_UNSUPPORTED_FRAME, f"item {item.seq}: frame {item.frame}")
    if item.command not in SUPPORTED_COMMANDS:
        raise MissionError(mavlink.MAV_MISSION_UNSUPPORTED, f"item {item.seq}: command {item.command}")
    if item.frame in GLOBAL_FRAMES and (abs(item.x) > 90e7 or abs(item.y) > 180e7):
        raise MissionError(mavlink.MAV_MISSION_INVALID_PARAM5_X, f"item {item.seq}: latitude/longitude")
    if origin is not None and item.command == mavlink.MAV_CMD_NAV_WAYPOINT:
        distance = math.hypot(*item.position_ned(origin))
        if not distance <= max_distance_m:
            raise MissionError(
                mavlink.MAV_MISSION_INVALID_PARAM5_X,
                f"item {item.seq}: {distance / 1000:.1f} km from home, fence {max_distance_m / 1000:.1f} km",
            )


def home_item(origin: Origin) -> MissionItem:
    return MissionItem(
        0,
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_CMD_NAV_WAYPOINT,
        0,
        1,
        0,
        0,
        0,
        0,
        round(origin.lat_deg * 1e7),
        round(origin.lon_deg * 1e7),
        0.0,
    )


def track_of(items: list[MissionItem], origin: Origin) -> list[tuple[float, float]]:
    """The preset track: NAV_WAYPOINTs after item 0 (home), in order."""
    return [i.position_ned(origin) for i in items[1:] if i.command == mavlink.MAV_CMD_NAV_WAYPOINT]


def track_items(points: list[tuple[float, float]], origin: Origin) -> list[MissionItem]:
    """A mission (home plus one NAV_WAYPOINT per turn point) for a track given in NED metres."""
    out = [home_item(origin)]
    for i, (n, e) in enumerate(points, start=1):
        lat, lon = origin.to_global(n, e)
        out.append(
            MissionItem(
                i,
                mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                mavlink.MAV_CMD_NAV_WAYPOINT,
                0,
                1,
                0,
                0,
                0,
                0,
                round(lat * 1e7),
                round(lon * 1e7),
                0.0,
            )
        )
    return out


# ---- persistence: QGC WPL 110 --------------------------------------------------------------------
def save(path: Path, items: list[MissionItem]) -> None:
    lines = ["QGC WPL 110"]
    for it in items:
        x, y = (it.x / 1e4, it.y / 1e4) if it.frame in LOCAL_FRAMES else (it.x / 1e7, it.y / 1e7)
        head = (it.seq, it.current, it.frame, it.command, it.param1, it.param2, it.param3, it.param4)
        lines.append("\t".join(str(v) for v in (*head, f"{x:.7f}", f"{y:.7f}", it.z, it.autocontinue)))
    durable_write(path, "\n".join(lines) + "\n")


def read(path: Path) -> list[MissionItem]:
    """Items from a QGC WPL 110 file; raises :class:`MissionError` for one that is damaged."""
    try:
        lines = path.read_text().splitlines()
        if not lines or not lines[0].startswith("QGC WPL 110"):
            raise ValueError("not a QGC WPL 110 file")
        items = []
        for line in lines[1:]:
            if not line.strip():
                continue
            f = line.split("\t")
            frame = int(f[2])
            scale = 1e4 if frame in LOCAL_FRAMES else 1e7
            item = MissionItem(
                int(f[0]),
                frame,
                int(f[3]),
                int(f[1]),
                int(f[11]),
                float(f[4]),
                float(f[5]),
                float(f[6]),
                float(f[7]),
                round(float(f[8]) * scale),
                round(float(f[9]) * scale),
                float(f[10]),
            )
            if item.seq != 0:
                validate(item)
            items.append(item)
        if [i.seq for i in items] != list(range(len(items))):
            raise ValueError("sequence numbers are not 0..N-1")
        return items
    except (ValueError, IndexError) as err:  # a bad number, a short line, not UTF-8, a bad item
        raise MissionError(mavlink.MAV_MISSION_INVALID, str(err)) from err


def load(path: Path) -> list[MissionItem]:
    """Items from a QGC WPL 110 file; an unreadable file is logged and gives an empty mission."""
    if not path.exists():
        return []
    try:
        return read(path)
    except MissionError as err:
        log.error("stored mission %s unusable (%s): starting with none", path, err)
        return []


# ---- the protocol --------------------------------------------------------------------------------
@dataclass
class Transfer:
    peer: Any
    system: int
    component: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    deadline_s: float = 0.0
    retries: int = 0

    def owned_by(self, m: Any, peer: Any) -> bool:
        return (peer, m.get_srcSystem(), m.get_srcComponent()) == (self.peer, self.system, self.component)


@dataclass
class MissionServer:
    """Pure protocol state: ``handle`` and ``tick`` return (reply, peer) pairs; ``items`` is the mission."""

    origin: Origin
    system_id: int = 1
    component_id: int = 1
    max_distance_m: float = math.inf  # the fence: no waypoint farther from the origin (home)
    items: list[MissionItem] = field(default_factory=list)
    current_seq: int = 1
    upload: Transfer | None = None
    changed: bool = False  # set when a new mission was accepted (the owner persists and applies it)

    def _ack(self, t: Any, result: int) -> mavlink.MAVLink_mission_ack_message:
        return mavlink.MAVLink_mission_ack_message(
            t.get_srcSystem(), t.get_srcComponent(), result, mavlink.MAV_MISSION_TYPE_MISSION
        )

    def _request(self, tr: Transfer) -> mavlink.MAVLink_mission_request_int_message:
        return mavlink.MAVLink_mission_request_int_message(
            tr.system, tr.component, len(tr.items), mavlink.MAV_MISSION_TYPE_MISSION
        )

    def handle(self, m: Any, peer: Any, now_s: float) -> list[tuple[Any, Any]]:
        kind = m.get_type()
        mission_type = getattr(m, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION)
        if mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            return [
                (
                    mavlink.MAVLink_mission_ack_message(
                        m.get_srcSystem(), m.get_srcComponent(), mavlink.MAV_MISSION_UNSUPPORTED, mission_type
                    ),
                    peer,
                )
            ]
        if kind == "MISSION_COUNT":
            tr = self.upload
            if tr is not None and not tr.owned_by(m, peer):  # one at a time, until done or timed out
                return [(self._ack(m, mavlink.MAV_MISSION_DENIED), peer)]
            count = int(m.count)
            if count > MAX_ITEMS:
                return [(self._ack(m, mavlink.MAV_MISSION_NO_SPACE), peer)]
            if count == 0:
                self._accept([])
                return [(self._ack(m, mavlink.MAV_MISSION_ACCEPTED), peer)]
            self.upload = Transfer(
                peer, m.get_srcSystem(), m.get_srcComponent(), count, deadline_s=now_s + TIMEOUT_S
            )
            return [(self._request(self.upload), peer)]
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            tr = self.upload
            if tr is None or not tr.owned_by(m, peer):
                return [(self._ack(m, mavlink.MAV_MISSION_DENIED), peer)] if tr is not None else []
            if kind == "MISSION_ITEM":
                return [(self._ack(m, mavlink.MAV_MISSION_UNSUPPORTED), peer)]  # float items: use *_INT
            if int(m.seq) != len(tr.items):
                return [(self._request(tr), peer)]  # a duplicate or out of order: ask again for ours
            item = MissionItem.from_message(m)
            if item.seq > 0:
                try:
                    validate(item, self.origin, self.max_distance_m)
                except MissionError as err:
                    log.warning("mission upload rejected: %s", err)
                    self.upload = None
                    return [(self._ack(m, err.result), peer)]
            tr.items.append(item)
            tr.retries, tr.deadline_s = 0, now_s + TIMEOUT_S
            if len(tr.items) < tr.count:
                return [(self._request(tr), peer)]
            self.upload = None
            self._accept(tr.items)
            return [(self._ack(m, mavlink.MAV_MISSION_ACCEPTED), peer)]
        if kind == "MISSION_REQUEST_LIST":
            return [
                (
                    mavlink.MAVLink_mission_count_message(
                        m.get_srcSystem(),
                        m.get_srcComponent(),
                        len(self.items),
                        mavlink.MAV_MISSION_TYPE_MISSION,
                    ),
                    peer,
                )
            ]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(m.seq)
            if not 0 <= seq < len(self.items):
                return [(self._ack(m, mavlink.MAV_MISSION_INVALID_SEQUENCE), peer)]
            item = replace(self.items[seq], current=int(seq == self.current_seq))
            return [(item.to_message(m.get_srcSystem(), m.get_srcComponent()), peer)]
        if kind == "MISSION_CLEAR_ALL":
            self._accept([])
            return [(self._ack(m, mavlink.MAV_MISSION_ACCEPTED), peer)]
        if kind == "MISSION_SET_CURRENT":
            seq = int(m.seq)
            if not 1 <= seq < len(self.items):
                return [(self._ack(m, mavlink.MAV_MISSION_INVALID_SEQUENCE), peer)]
            self.current_seq = seq
            return [(self.current_message(), peer)]
        return []  # MISSION_ACK from a downloading GCS ends its download: nothing to do

    def tick(self, now_s: float) -> list[tuple[Any, Any]]:
        """Re-request the pending item after a timeout; give up after the retries."""
        tr = self.upload
        if tr is None or now_s < tr.deadline_s:
            return []
        if tr.retries >= RETRIES:
            log.warning("mission upload timed out at item %d of %d", len(tr.items), tr.count)
            self.upload = None
            return [
                (
                    mavlink.MAVLink_mission_ack_message(
                        tr.system,
                        tr.component,
                        mavlink.MAV_MISSION_OPERATION_CANCELLED,
                        mavlink.MAV_MISSION_TYPE_MISSION,
                    ),
                    tr.peer,
                )
            ]
        tr.retries += 1
        tr.deadline_s = now_s + TIMEOUT_S
        return [(self._request(tr), tr.peer)]

    def _accept(self, items: list[MissionItem]) -> None:
        self.items = list(items)
        self.current_seq = 1
        self.changed = True

    def current_message(self) -> mavlink.MAVLink_mission_current_message:
        # total: the items after home (the last seq), as ArduPilot; a companion re-downloads on a change.
        total = len(self.items) - 1 if self.items else 0xFFFF
        return mavlink.MAVLink_mission_current_message(self.current_seq if self.items else 0, total)

    def track(self) -> list[tuple[float, float]]:
        return track_of(self.items, self.origin)
