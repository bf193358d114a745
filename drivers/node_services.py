"""The services every DroneCAN node of ours answers beyond dronecan's own GetNodeInfo server:
``RestartNode`` and ``param.GetSet`` / ``param.ExecuteOpcode``, and the client side of GetSet.

Each is a handler registered on a dronecan ``Node``; the state they serve is a plain dataclass.
"""

from __future__ import annotations

import hashlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import dronecan

log = logging.getLogger(__name__)

GetSet = dronecan.uavcan.protocol.param.GetSet
ExecuteOpcode = dronecan.uavcan.protocol.param.ExecuteOpcode
RestartNode = dronecan.uavcan.protocol.RestartNode
RESTART_MAGIC = 0xACCE551B1E


def stable_unique_id(*parts: str) -> bytes:
    """A 16-byte unique id that is the same on every start of the same device (name and serial)."""
    return hashlib.sha256("/".join(parts).encode()).digest()[:16]


@dataclass
class Param:
    """One integer, real or boolean node parameter with its default and bounds."""

    name: str
    value: int | float | bool
    default: int | float | bool
    minimum: float | None = None
    maximum: float | None = None

    def accepts(self, new: int | float | bool) -> bool:
        if type(new) is not type(self.default):
            return False
        if isinstance(new, float) and not math.isfinite(new):
            return False
        if self.minimum is not None and new < self.minimum:
            return False
        return self.maximum is None or new <= self.maximum


def _value(v: int | float | bool | None) -> Any:
    cls = dronecan.uavcan.protocol.param.Value
    if v is None:
        return cls()
    if isinstance(v, bool):
        return cls(boolean_value=v)
    if isinstance(v, int):
        return cls(integer_value=v)
    return cls(real_value=float(v))


def _numeric(v: float | None, integer: bool) -> Any:
    cls = dronecan.uavcan.protocol.param.NumericValue
    if v is None:
        return cls()
    return cls(integer_value=int(v)) if integer else cls(real_value=float(v))


def value_of(union: Any) -> int | float | bool | None:
    """The Python value of a ``param.Value`` (None when empty or a string)."""
    kind = dronecan.get_active_union_field(union)
    if kind == "integer_value":
        return int(union.integer_value)
    if kind == "real_value":
        return float(union.real_value)
    if kind == "boolean_value":
        return bool(union.boolean_value)
    return None


@dataclass
class ParamTable:
    """A node's parameters, served over ``param.GetSet`` by index or by name. ``save`` persists the
    current values (``ExecuteOpcode`` SAVE); ``on_change`` sees every accepted set."""

    params: list[Param]
    save: Callable[[dict[str, int | float | bool]], bool] | None = None
    on_change: Callable[[Param], None] | None = None
    rejected: int = 0

    def get(self, name: str) -> Param | None:
        return next((p for p in self.params if p.name == name), None)

    def values(self) -> dict[str, int | float | bool]:
        return {p.name: p.value for p in self.params}

    def _at(self, index: int) -> Param | None:
        return self.params[index] if 0 <= index < len(self.params) else None

    def on_getset(self, event: Any) -> Any:
        req = event.request
        name = bytes(req.name).decode(errors="replace")
        p = self.get(name) if name else self._at(int(req.index))
        if p is None:
            return GetSet.Response()  # an empty name says "no such parameter"
        new = value_of(req.value)
        if new is not None:
            if isinstance(p.default, float) and isinstance(new, int) and not isinstance(new, bool):
                new = float(new)
            if p.accepts(new):
                p.value = new
                if self.on_change is not None:
                    self.on_change(p)
            else:
                self.rejected += 1
                log.info("param %s: %r refused", p.name, new)
        integer = isinstance(p.default, int) and not isinstance(p.default, bool)
        numeric = not isinstance(p.default, bool)
        return GetSet.Response(
            value=_value(p.value),
            default_value=_value(p.default),
            max_value=_numeric(p.maximum if numeric else None, integer),
            min_value=_numeric(p.minimum if numeric else None, integer),
            name=p.name.encode(),
        )

    def on_opcode(self, event: Any) -> Any:
        req = event.request
        if req.opcode == ExecuteOpcode.Request().OPCODE_ERASE:
            for p in self.params:
                p.value = p.default
                if self.on_change is not None:
                    self.on_change(p)
        ok = self.save(self.values()) if self.save is not None else True
        return ExecuteOpcode.Response(ok=ok)

    def serve(self, node: Any) -> None:
        node.add_handler(GetSet, self.on_getset)
        node.add_handler(ExecuteOpcode, self.on_opcode)


def serve_restart(node: Any, restart: Callable[[], bool]) -> None:
    """Answer ``RestartNode``: the magic number checked, then ``restart`` says whether it will."""

    def on_restart(event: Any) -> Any:
        if int(event.request.magic_number) != RESTART_MAGIC:
            return RestartNode.Response(ok=False)
        return RestartNode.Response(ok=bool(restart()))

    node.add_handler(RestartNode, on_restart)


@dataclass
class ParamRead:
    """The answer to one GetSet read: the value, or None when the node has no such parameter."""

    node_id: int
    name: str
    value: int | float | bool | None
    answered: bool


def read_param(
    node: Any, dest: int, name: str, done: Callable[[ParamRead], None], timeout_s: float = 1.0
) -> None:
    """Ask node ``dest`` for parameter ``name``; ``done`` gets the answer, or ``answered=False``."""

    def on_response(event: Any) -> None:
        if event is None:
            done(ParamRead(dest, name, None, False))
            return
        resp = event.response
        got = bytes(resp.name).decode(errors="replace")
        done(ParamRead(dest, name, value_of(resp.value) if got == name else None, True))

    node.request(GetSet.Request(name=name.encode()), dest, on_response, timeout=timeout_s)
