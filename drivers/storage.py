"""State files on the vehicle's own disk, written so that a power cut leaves each one old or new."""

from __future__ import annotations

import os
from pathlib import Path


def durable_write(path: Path, text: str) -> None:
    """Write a temporary file, fsync it, rename it into place, fsync the directory."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def set_aside(path: Path) -> Path:
    """Rename a damaged state file out of the way (``NAME.corrupt``, ``NAME.corrupt.1``, ...), kept for
    a look; returns its new path."""
    aside = path.with_name(path.name + ".corrupt")
    n = 0
    while aside.exists():
        n += 1
        aside = path.with_name(f"{path.name}.corrupt.{n}")
    os.replace(path, aside)
    return aside
