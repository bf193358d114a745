"""Structure-aware hostile input for the fuzz campaign (``ukwial bench fuzz``): MAVLink frames of every
message of the ``ardupilotmega`` dialect with a valid CRC and random fields, and CAN frames laid out
as DroneCAN (priority, data type, node ids, tail byte) with random payloads, some as whole transfers
with a valid transfer CRC so that the random bytes reach the deserialiser and the handlers.

Field values are drawn from what breaks code rather than uniformly: NaN, the infinities, extremes
of each integer type, and, for the fields that steer dispatch (target ids, command numbers, parameter
names, mission sequence numbers), the values the vehicle answers to, so that most frames get past
the first ``if``.
"""

from __future__ import annotations

import math
import os
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass

import can
import dronecan
import numpy as np
from dronecan.dsdl.common import crc16_from_bytes
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.params import PARAMS

_TOKEN = re.compile(r"(\d*)([a-zA-Z?])")
_INT_RANGE = {
    "b": (-128, 127),
    "B": (0, 255),
    "h": (-(2**15), 2**15 - 1),
    "H": (0, 2**16 - 1),
    "i": (-(2**31), 2**31 - 1),
    "I": (0, 2**32 - 1),
    "q": (-(2**63), 2**63 - 1),
    "Q": (0, 2**64 - 1),
}
_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 1e-45, 3.4e38)
COMMANDS = tuple(sorted(mavlink.enums["MAV_CMD"]))
PARAM_NAMES = (*(p.name.encode() for p in PARAMS), b"", b"\xff" * 16, b"SYSID_THISMAV\0x")


@dataclass(frozen=True)
class _Field:
    index: int  # into the flat tuple the message's struct packs
    count: int  # array elements (a char array is one element)
    code: str


@dataclass(frozen=True)
class _Layout:
    msg_id: int
    crc_extra: int
    unpacker: struct.Struct
    codes: tuple[tuple[str, int], ...]  # (struct code, bytes of a char array) per flat element
    fields: dict[str, _Field]


def _layout(cls: type) -> _Layout:
    codes: list[tuple[str, int]] = []
    fields: dict[str, _Field] = {}
    tokens = _TOKEN.findall(cls.unpacker.format.lstrip("<"))
    for name, (count, code) in zip(cls.ordered_fieldnames, tokens, strict=True):
        n = 1 if code == "s" or not count else int(count)
        fields[name] = _Field(len(codes), n, code)
        codes += [(code, int(count or 1) if code == "s" else 0)] * n
    return _Layout(cls.id, cls.crc_extra, cls.unpacker, tuple(codes), fields)


LAYOUTS = tuple(_layout(cls) for _, cls in sorted(mavlink.mavlink_map.items()))


def mavlink_frame(
    layout: _Layout, payload: bytes, seq: int, source: int, component: int, incompat: int = 0
) -> bytes:
    """A MAVLink 2 frame of ``layout``'s message around ``payload``, with its valid CRC; with the
    signed flag (``incompat`` bit 0) 13 bytes of signature follow, random, as a forger's would."""
    msg_id = layout.msg_id
    header = struct.pack(
        "<BBBBBBBHB",
        0xFD,
        len(payload),
        incompat,
        0,
        seq & 0xFF,
        source,
        component,
        msg_id & 0xFFFF,
        msg_id >> 16,
    )
    crc = mavlink.x25crc(header[1:] + payload)
    crc.accumulate(struct.pack("B", layout.crc_extra))
    signature = os.urandom(13) if incompat & 1 else b""
    return header + payload + struct.pack("<H", crc.crc) + signature


def transfer_frames(
    can_id: int, payload: bytes, base_crc: int, transfer_id: int, crc_error: int = 0
) -> list[can.Message]:
    """``payload`` as one DroneCAN transfer: a single frame, or several with the transfer CRC
    (XORed with ``crc_error``) ahead and the toggle alternating, as dronecan's ``to_frames``."""
    body = payload
    if len(payload) > 7:
        crc = crc16_from_bytes(payload, initial=base_crc) ^ crc_error
        body = bytes([crc & 0xFF, crc >> 8]) + payload
    frames, toggle = [], 0
    chunks = [body[i : i + 7] for i in range(0, max(1, len(body)), 7)]
    for k, chunk in enumerate(chunks):
        tail = (0x80 if k == 0 else 0) | (0x40 if k == len(chunks) - 1 else 0) | toggle | transfer_id & 0x1F
        frames.append(can.Message(arbitration_id=can_id, data=chunk + bytes([tail])))
        toggle ^= 0x20
    return frames


class MavlinkFrames:
    """Frames as a ground station on ``gcs_system`` would send them to ``vehicle_system``, mostly."""

    def __init__(self, rng: np.random.Generator, vehicle_system: int, gcs_system: int) -> None:
        self.rng = rng
        self.vehicle_system = vehicle_system
        self.gcs_system = gcs_system
        self.seq = 0
        self.unknown_flags = 0  # frames sent with an incompatibility flag MAVLink 2 does not define

    def _value(self, code: str, size: int = 0) -> object:
        rng = self.rng
        if code == "s":
            return bytes(rng.integers(0, 256, size, dtype=np.uint8))
        if code in "fd":
            if rng.random() < 0.3:
                return _FLOATS[int(rng.integers(len(_FLOATS)))]
            return float(rng.normal(0.0, 10.0 ** int(rng.integers(0, 8))))
        lo, hi = _INT_RANGE[code]
        r = rng.random()
        if r < 0.3:
            return (lo, hi, 0, 1)[int(rng.integers(4))]
        if r < 0.6:
            return int(rng.integers(0, 16))
        return int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if code == "Q" else np.int64))

    def _steer(self, layout: _Layout, values: list[object]) -> None:
        """The fields dispatch looks at first, set to what the vehicle answers to most of the time."""
        rng, f = self.rng, layout.fields
        picks = {
            "target_system": lambda: self.vehicle_system if rng.random() < 0.85 else int(rng.integers(256)),
            "target_component": lambda: (0, 1, 1, int(rng.integers(256)))[int(rng.integers(4))],
            "command": lambda: COMMANDS[int(rng.integers(len(COMMANDS)))],
            "param_id": lambda: PARAM_NAMES[int(rng.integers(len(PARAM_NAMES)))],
            "seq": lambda: int(rng.integers(0, 8)),
            "count": lambda: int(rng.integers(0, 8)),
            "custom_mode": lambda: int(rng.integers(0, 24)),
        }
        for name, pick in picks.items():
            if name in f and rng.random() < 0.8:
                values[f[name].index] = pick()

    def frame(self) -> bytes:
        rng = self.rng
        layout = LAYOUTS[int(rng.integers(len(LAYOUTS)))]
        values = [self._value(code, size) for code, size in layout.codes]
        self._steer(layout, values)
        payload = layout.unpacker.pack(*values)
        if rng.random() < 0.5:
            payload = payload.rstrip(b"\0") or b"\0"  # MAVLink 2 trims trailing zeros
        elif rng.random() < 0.2:
            payload = payload[: int(rng.integers(1, len(payload) + 1))]
        source = self.gcs_system if rng.random() < 0.8 else int(rng.integers(256))
        compid = (190, 0, 1, int(rng.integers(256)))[int(rng.integers(4))]
        self.seq = (self.seq + 1) & 0xFF
        incompat = (0, 0, 0, 0, 1, 2, 0x80)[int(rng.integers(7))]  # B2's flags: 0, signed, unknown
        self.unknown_flags += incompat > 1
        return mavlink_frame(layout, payload, self.seq, source, compid, incompat)

    def __iter__(self) -> Iterator[bytes]:
        while True:
            yield self.frame()


def dronecan_types() -> tuple[tuple[object, bool], ...]:
    """The data types the autopilot and its nodes handle, and whether each is a service."""
    u = dronecan.uavcan
    return (
        (u.equipment.ahrs.Solution, False),
        (u.equipment.esc.Status, False),
        (u.equipment.esc.RawCommand, False),
        (u.protocol.NodeStatus, False),
        (u.equipment.power.BatteryInfo, False),
        (u.protocol.dynamic_node_id.Allocation, False),
        (u.protocol.GetNodeInfo, True),
        (u.protocol.param.GetSet, True),
        (u.protocol.param.ExecuteOpcode, True),
        (u.protocol.RestartNode, True),
    )


class CanFrames:
    """CAN frames a bus could carry to the autopilot: DroneCAN-shaped most of the time, with error,
    remote, standard-id and empty frames among them."""

    def __init__(self, rng: np.random.Generator, nodes: tuple[int, ...]) -> None:
        self.rng = rng
        self.nodes = nodes  # the node ids the bus has (AHRS, ESCs, ours): sources and destinations
        self.types = tuple((t, s, t.default_dtid, t.base_crc) for t, s in dronecan_types())
        self.pending: list[can.Message] = []
        self.transfer_id = 0

    def _node(self) -> int:
        rng = self.rng
        return (
            self.nodes[int(rng.integers(len(self.nodes)))] if rng.random() < 0.7 else int(rng.integers(128))
        )

    def _odd(self) -> can.Message:
        rng = self.rng
        kind = int(rng.integers(4))
        data = bytes(rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8))
        if kind == 0:
            return can.Message(
                arbitration_id=int(rng.integers(1 << 9)),  # error classes, as python-can gives them
                data=data.ljust(8, b"\0"),
                is_error_frame=True,
            )
        if kind == 1:
            return can.Message(arbitration_id=int(rng.integers(1 << 29)), is_remote_frame=True, dlc=len(data))
        if kind == 2:
            return can.Message(arbitration_id=int(rng.integers(1 << 11)), data=data, is_extended_id=False)
        return can.Message(arbitration_id=int(rng.integers(1 << 29)), data=b"")

    def _transfer(self) -> list[can.Message]:
        rng = self.rng
        _, service, dtid, base_crc = self.types[int(rng.integers(len(self.types)))]
        if rng.random() < 0.1:
            dtid = int(rng.integers(1 << (8 if service else 16)))
        source = self._node()
        priority = int(rng.integers(32))
        if service:
            can_id = (
                priority << 24
                | (dtid & 0xFF) << 16
                | int(rng.integers(2)) << 15
                | self._node() << 8
                | 0x80
                | source
            )
        elif source == 0:
            can_id = priority << 24 | int(rng.integers(1 << 14)) << 10 | (dtid & 0x3) << 8
        else:
            can_id = priority << 24 | dtid << 8 | source
        payload = bytes(rng.integers(0, 256, int(rng.integers(0, 90)), dtype=np.uint8))
        self.transfer_id = (self.transfer_id + 1) & 0x1F
        crc_error = 1 << int(rng.integers(16)) if rng.random() < 0.1 else 0
        frames = transfer_frames(can_id, payload, base_crc, self.transfer_id, crc_error)
        for k in range(len(frames)):
            if rng.random() < 0.02:  # a broken tail: a lost start, a repeated toggle
                frames[k].data[-1] = int(rng.integers(256))
        if rng.random() < 0.05 and len(frames) > 1:
            del frames[int(rng.integers(len(frames)))]  # a frame lost on the way
        return frames

    def frame(self) -> can.Message:
        if not self.pending:
            self.pending = [self._odd()] if self.rng.random() < 0.1 else self._transfer()
        return self.pending.pop(0)

    def __iter__(self) -> Iterator[can.Message]:
        while True:
            yield self.frame()
