"""Telemetry logs (.tlog): each MAVLink packet prefixed by its time as a big-endian uint64 of
microseconds since the Unix epoch, the format ground stations and pymavlink's ``mavlogdump.py`` read.
Rotated by size: ``name.tlog`` -> ``name.1.tlog`` -> ... up to ``keep`` files."""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO


@dataclass
class TlogWriter:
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

    def write(self, packet: bytes, stamp_s: float | None = None) -> None:
        if self._file is None:
            return
        if self.written + len(packet) + 8 > self.max_bytes and self.written > 0:
            self._rotate()
        t_us = int((time.time() if stamp_s is None else stamp_s) * 1e6)
        self._file.write(struct.pack(">Q", t_us) + packet)
        self.written += len(packet) + 8

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
