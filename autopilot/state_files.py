"""The vehicle's stored state read at start, a damaged file set aside rather than stopping the process.

Prevents a vehicle that cannot start because its own state is damaged (a power cut on a disk
without the write barrier, a hand edit, a bad sector): with no process there is no MAVLink link to
repair it from. A parameter or mission file that does not read (not UTF-8, not TOML or QGC WPL,
empty, a value out of range) is renamed ``NAME.corrupt`` and the vehicle starts disarmed on the
defaults (or with no mission), saying which file it set aside, CRITICAL, as its first STATUSTEXT.
The configuration file the operator wrote is not state: a broken one stays a clear error at start.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from autopilot import mission as missions
from autopilot import params as parameters
from drivers.errors import ConfigError
from drivers.storage import set_aside

log = logging.getLogger(__name__)


def stored_params(config: Any, state_dir: Path | None) -> tuple[Any, list[str]]:
    """The config with the stored parameters applied, and what to announce about damage."""
    if state_dir is None:
        return config, []
    path = state_dir / "params.toml"
    try:
        return parameters.apply_overrides(config, parameters.load_overrides(path), str(path)), []
    except ConfigError as err:
        aside = set_aside(path)
        log.error("%s: set aside as %s, starting on the defaults", err, aside.name)
        return config, [f"{path.name} damaged: set aside, defaults in use"]


def stored_mission(path: Path | None) -> tuple[list[missions.MissionItem], list[str]]:
    """The stored mission's items, and what to announce about damage."""
    if path is None or not path.exists():
        return [], []
    try:
        return missions.read(path), []
    except missions.MissionError as err:
        aside = set_aside(path)
        log.error("stored mission %s unusable (%s): set aside as %s", path, err, aside.name)
        return [], [f"{path.name} damaged: set aside, no mission"]
