"""The MAVLink parameter protocol (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET) on the config.

Pure: a message and the config in force give the replies and the config after it; the app sends the
replies, applies the new config and stores the overrides.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from autopilot import params as parameters
from autopilot.config import AutopilotConfig


@dataclass
class ParamOutcome:
    config: AutopilotConfig  # in force after the message (the same object when nothing changed)
    to_sender: list[Any] = field(default_factory=list)
    to_all: list[Any] = field(default_factory=list)  # a PARAM_SET's PARAM_VALUE goes to every link
    rejected: str | None = None  # the counter to add one to
    warning: str | None = None  # for the operator, as a STATUSTEXT


def param_name(raw: Any) -> str:
    """A param_id as MAVLink carries it (16 bytes, NUL-padded) as text."""
    text = raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\x00")[0].strip()


def handle_param(msg: Any, config: AutopilotConfig) -> ParamOutcome:
    out = ParamOutcome(config)
    kind = msg.get_type()
    if getattr(msg, "target_system", config.vehicle.system_id) != config.vehicle.system_id:
        return out
    if getattr(msg, "target_component", 0) not in (0, config.vehicle.component_id):
        return out  # another component of our system's (a companion's), forwarded to it
    if kind == "PARAM_REQUEST_LIST":
        out.to_sender = [parameters.param_value(config, i) for i in range(len(parameters.PARAMS))]
    elif kind == "PARAM_REQUEST_READ":
        index = int(msg.param_index)
        if index < 0:
            name = param_name(msg.param_id)
            index = next((i for i, p in enumerate(parameters.PARAMS) if p.name == name), -1)
        if 0 <= index < len(parameters.PARAMS):
            out.to_sender = [parameters.param_value(config, index)]
        else:
            out.rejected = "param_unknown"
    elif kind == "PARAM_SET":
        name = param_name(msg.param_id)
        spec = parameters.BY_NAME.get(name)
        if spec is None:
            out.rejected, out.warning = "param_unknown", f"Param {name} unknown"
            return out
        try:
            out.config = parameters.with_value(config, spec, float(msg.param_value))
        except parameters.ParamError as err:
            out.rejected, out.warning = "param_range", str(err)
        # The reply carries the value now in force: the new one, or the old one if refused.
        out.to_all = [parameters.param_value(out.config, parameters.PARAMS.index(spec))]
    return out
