"""Water Linked DVL-A50 JSON protocol over TCP (port 16171): velocity and dead-reckoning reports.

One JSON object per line. Velocity (``"type": "velocity"``) gives vx, vy, vz in the DVL's frame
(x forward, y starboard, z down, mounted aligned with the body here), a figure of merit ``fom``
(m/s), ``velocity_valid``, a covariance, per-beam data and ``time_of_validity`` in microseconds.
Dead reckoning (``"type": "position_local"``) gives x, y, z in metres, ``std`` and roll/pitch/yaw in
degrees.
"""

from __future__ import annotations

import errno
import json
import logging
import math
import socket
from collections import Counter
from dataclasses import dataclass, field

from drivers import strict_json

log = logging.getLogger(__name__)

DEFAULT_PORT = 16171
FORMAT = "json_v3.1"


@dataclass(frozen=True)
class DvlVelocity:
    stamp_s: float  # time_of_validity
    vx_mps: float
    vy_mps: float
    vz_mps: float
    fom_mps: float
    valid: bool
    altitude_m: float


@dataclass(frozen=True)
class DvlDeadReckoning:
    stamp_s: float
    x_m: float
    y_m: float
    z_m: float
    std_m: float
    yaw_rad: float


class DvlParseError(ValueError):
    """A line that is not a usable DVL report; ``reason`` names the counter it goes to."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def _number(obj: dict, key: str) -> float:
    value = obj.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DvlParseError("missing_field", key)
    if not math.isfinite(value):
        raise DvlParseError("non_finite", key)
    return float(value)


def parse_report(line: bytes | str) -> DvlVelocity | DvlDeadReckoning | None:
    """Parse one line. Reports of other types (e.g. command responses) give None."""
    try:
        obj = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DvlParseError("bad_json", str(err)) from err
    if not isinstance(obj, dict):
        raise DvlParseError("bad_json", "not an object")
    kind = obj.get("type")
    if kind == "velocity":
        vx, vy, vz = (_number(obj, k) for k in ("vx", "vy", "vz"))
        valid = obj.get("velocity_valid")
        if not isinstance(valid, bool):
            raise DvlParseError("missing_field", "velocity_valid")
        if valid and max(abs(vx), abs(vy), abs(vz)) > 10.0:
            raise DvlParseError("out_of_range", f"velocity {vx:.1f}, {vy:.1f}, {vz:.1f}")
        return DvlVelocity(
            stamp_s=_number(obj, "time_of_validity") * 1e-6,
            vx_mps=vx,
            vy_mps=vy,
            vz_mps=vz,
            fom_mps=_number(obj, "fom"),
            valid=valid,
            altitude_m=_number(obj, "altitude"),
        )
    if kind == "position_local":
        return DvlDeadReckoning(
            stamp_s=_number(obj, "ts"),
            x_m=_number(obj, "x"),
            y_m=_number(obj, "y"),
            z_m=_number(obj, "z"),
            std_m=_number(obj, "std"),
            yaw_rad=math.radians(_number(obj, "yaw")),
        )
    return None


def velocity_report(v: DvlVelocity, *, transmit_s: float, sigma_mps: float) -> bytes:
    """Encode a velocity report as the DVL-A50 sends it (four beams in a Janus X at 22.5 deg)."""
    c = sigma_mps * sigma_mps
    beams = []
    for i in range(4):
        beams.append(
            {
                "id": i,
                "velocity": round(v.vx_mps * 0.38 * (1 if i < 2 else -1), 6),
                "distance": round(v.altitude_m / math.cos(math.radians(22.5)), 3),
                "rssi": -30.0,
                "nsd": -90.0,
                "beam_valid": v.valid,
            }
        )
    obj = {
        "time": 100.0,
        "vx": v.vx_mps,
        "vy": v.vy_mps,
        "vz": v.vz_mps,
        "fom": v.fom_mps,
        "covariance": [[c, 0.0, 0.0], [0.0, c, 0.0], [0.0, 0.0, c]],
        "altitude": v.altitude_m,
        "transducers": beams,
        "velocity_valid": v.valid,
        "status": 0,
        "time_of_validity": round(v.stamp_s * 1e6),
        "time_of_transmission": round(transmit_s * 1e6),
        "format": FORMAT,
        "type": "velocity",
    }
    return (strict_json.dumps(obj) + "\n").encode()


def dead_reckoning_report(d: DvlDeadReckoning) -> bytes:
    obj = {
        "ts": d.stamp_s,
        "x": d.x_m,
        "y": d.y_m,
        "z": d.z_m,
        "std": d.std_m,
        "roll": 0.0,
        "pitch": 0.0,
        "yaw": math.degrees(d.yaw_rad) % 360.0,
        "type": "position_local",
        "status": 0,
        "format": FORMAT,
    }
    return (strict_json.dumps(obj) + "\n").encode()


@dataclass
class DvlClient:
    """Non-blocking TCP client: ``poll()`` returns the reports that have arrived, reconnecting as needed.

    A poll reads at most ``max_poll_bytes`` (the rest waits in the socket, and TCP slows the sender), and
    a line over ``max_line`` is dropped and counted as it streams past, never assembled: a flood costs
    the control thread the same small slice each poll, whatever its size."""

    host: str
    port: int = DEFAULT_PORT
    reconnect_s: float = 1.0
    max_line: int = 65536
    max_poll_bytes: int = 262144
    rejected: Counter[str] = field(default_factory=Counter)
    received: int = 0
    last_poll_bytes: int = 0  # what the last poll read
    _sock: socket.socket | None = None
    _buffer: bytearray = field(default_factory=bytearray)
    _discarding: bool = False  # inside a line already counted too long: skipped up to its newline
    _next_try_s: float = 0.0
    _connecting: bool = False

    @property
    def connected(self) -> bool:
        return self._sock is not None and not self._connecting

    def _open(self, now_s: float) -> None:
        if now_s < self._next_try_s:
            return
        self._next_try_s = now_s + self.reconnect_s
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setblocking(False)
        code = sock.connect_ex((self.host, self.port))
        if code not in (0, errno.EINPROGRESS):
            sock.close()
            return
        self._sock, self._connecting = sock, code != 0
        self._buffer.clear()
        self._discarding = False

    def _drop(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock, self._connecting = None, False

    def poll(self, now_s: float) -> list[DvlVelocity | DvlDeadReckoning]:
        if self._sock is None:
            self._open(now_s)
            if self._sock is None:
                return []
        if self._connecting:
            code = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
            if code == 0:
                try:
                    self._sock.getpeername()
                except OSError:
                    return []  # still in progress
                self._connecting = False
                log.info("DVL connected to %s:%d", self.host, self.port)
            else:
                self._drop()
                return []
        out: list[DvlVelocity | DvlDeadReckoning] = []
        budget = self.max_poll_bytes
        self.last_poll_bytes = 0
        while budget > 0:
            try:
                chunk = self._sock.recv(min(65536, budget))
            except BlockingIOError:
                break
            except OSError:
                self._drop()
                break
            if not chunk:
                log.warning("DVL closed the connection")
                self._drop()
                break
            budget -= len(chunk)
            self.last_poll_bytes += len(chunk)
            for line in self._lines(chunk):
                self._parse(line, out)
        return out

    def _lines(self, chunk: bytes) -> list[bytes]:
        """The complete lines ``chunk`` ends; linear in its length, whatever the buffer holds."""
        lines: list[bytes] = []
        start = 0
        while (end := chunk.find(b"\n", start)) >= 0:
            piece = chunk[start:end]
            if self._discarding:
                self._discarding = False
            elif len(self._buffer) + len(piece) > self.max_line:
                self.rejected["line_too_long"] += 1
            else:
                self._buffer += piece
                lines.append(bytes(self._buffer))
            self._buffer.clear()
            start = end + 1
        rest = chunk[start:]
        if not self._discarding:
            if len(self._buffer) + len(rest) > self.max_line:
                self.rejected["line_too_long"] += 1
                self._buffer.clear()
                self._discarding = True
            else:
                self._buffer += rest
        return lines

    def _parse(self, line: bytes, out: list[DvlVelocity | DvlDeadReckoning]) -> None:
        if not line.strip():
            return
        try:
            report = parse_report(line)
        except DvlParseError as err:
            self.rejected[err.reason] += 1
            return
        if report is not None:
            self.received += 1
            out.append(report)

    def close(self) -> None:
        self._drop()
