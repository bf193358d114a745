"""The vehicle's logs, rotated by size (``name.tlog`` -> ``name.1.tlog`` -> ... up to ``keep`` files).

Telemetry logs (.tlog): each MAVLink packet prefixed by its time as a big-endian uint64 of
microseconds since the Unix epoch, the format ground stations and pymavlink's ``mavlogdump.py`` read.
JSON-lines logs: one JSON object per line (the contact log: every sweep's confirmed contacts with their
sigmas, which MAVLink's AIS_VESSEL has no field for)."""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO


@dataclass
class RotatingLog:
    path: Path
    max_bytes: int = 64 * 1024 * 1024
    keep: int = 5
    written: int = 0
    _file: BinaryIO | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._open()

    def _open(self) -> None:
        self._file = open(self.path, "ab")  # noqa: SIM115 (held open for the log's lifetime)
        self.written = self._file.tell()

    def _rotated(self, i: int) -> Path:
        return self.path.with_suffix(f".{i}{self.path.suffix}")

    def _rotate(self) -> None:
        assert self._file is not None
        self._file.close()
        for i in range(self.keep - 1, 0, -1):
            src = self.path if i == 1 else self._rotated(i - 1)
            if src.exists():
                src.replace(self._rotated(i))
        self._open()

    def _append(self, data: bytes) -> None:
        if self._file is None:
            return
        if self.written + len(data) > self.max_bytes and self.written > 0:
            self._rotate()
        assert self._file is not None
        self._file.write(data)
        self.written += len(data)

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class TlogWriter(RotatingLog):
    def write(self, packet: bytes, stamp_s: float | None = None) -> None:
        t_us = int((time.time() if stamp_s is None else stamp_s) * 1e6)
        self._append(struct.pack(">Q", t_us) + packet)


@dataclass
class JsonLinesWriter(RotatingLog):
    dropped: int = 0  # records that are not strict JSON (a NaN upstream): counted, never written

    def write(self, record: dict[str, Any]) -> bool:
        try:
            line = json.dumps(record, allow_nan=False, separators=(",", ":"))
        except (TypeError, ValueError):
            self.dropped += 1
            return False
        self._append((line + "\n").encode())
        return True
