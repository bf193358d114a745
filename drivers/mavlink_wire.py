"""Each field of an outgoing MAVLink message checked against its wire type before pymavlink packs it.

pymavlink's ``pack`` raises ``struct.error`` or ``OverflowError`` half-way through a send for an integer
outside its type or a float beyond float32; checked first, such a message is refused whole and counted.
NaN stays allowed: MAVLink uses it for "unknown" in many float fields.
"""

from __future__ import annotations

import math
import operator
from typing import Any

FLOAT32_MAX = 3.4028234663852886e38
INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "uint8_t_mavlink_version": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}


def _value_fault(name: str, ftype: str, value: Any) -> str | None:
    if ftype in ("float", "double"):
        if isinstance(value, bool) or not isinstance(value, int | float):
            try:
                value = float(value)
            except (TypeError, ValueError):
                return f"{name}: {value!r} is not a number"
        if ftype == "float" and math.isfinite(value) and abs(value) > FLOAT32_MAX:
            return f"{name}: {value!r} beyond float32"
        return None
    try:
        number = operator.index(value)
    except TypeError:
        return f"{name}: {value!r} is not an integer"
    lo, hi = INT_RANGES.get(ftype, (-math.inf, math.inf))
    if not lo <= number <= hi:
        return f"{name}: {number} outside {ftype}"
    return None


def wire_fault(msg: Any) -> str | None:
    """What pack() would refuse in ``msg`` (the first such field), or None if every field fits."""
    lengths = dict(zip(msg.ordered_fieldnames, msg.array_lengths, strict=True))  # wire order
    for name, ftype in zip(msg.fieldnames, msg.fieldtypes, strict=True):
        length = lengths[name]
        if ftype == "char":
            continue  # strings: pymavlink pads or cuts them to their length
        value = getattr(msg, name)
        if length:
            try:
                values = list(value)
            except TypeError:
                return f"{name}: {value!r} is not an array"
            if len(values) != length:
                return f"{name}: {len(values)} values where {length} go"
        else:
            values = [value]
        for v in values:
            fault = _value_fault(name, ftype, v)
            if fault is not None:
                return fault
    return None
