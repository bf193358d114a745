"""dronecan's float16 conversions done by the struct module's IEEE half codec (``"e"``, in C).

dronecan's own are pure Python: in a profile of the lockstep loop (issue 31) they took a fifth of the
time. These give dronecan's bits for every value: struct rounds a tie to even, dronecan away from
zero, so a tie is moved one step out; a NaN is dronecan's 0x7FFF. :func:`install` is called once by
each process's entry point, before any message is built.
"""

from __future__ import annotations

import math
import struct

import dronecan.transport

DRONECANS = (dronecan.transport.f16_from_f32, dronecan.transport.f32_from_f16)  # as imported
_HALF = struct.Struct("<e")
_U16 = struct.Struct("<H")
INF, NEG_INF, NAN = 0x7C00, 0xFC00, 0x7FFF  # NAN: dronecan's


def f16_from_f32(value: float) -> int:
    """The float16 bits of ``value``, rounded to nearest (a tie away from zero); past the range, infinity."""
    if value != value:
        return NAN
    try:
        bits: int = _U16.unpack(_HALF.pack(value))[0]
    except OverflowError:
        return INF if value > 0 else NEG_INF
    near = _HALF.unpack(_U16.pack(bits))[0]
    if near != value and math.isfinite(value):
        out = _HALF.unpack(_U16.pack(bits + 1))[0]  # one step further from zero, same sign
        if abs(out - value) == abs(value - near):
            return bits + 1
    return bits


def f32_from_f16(bits: int) -> float:
    return _HALF.unpack(_U16.pack(bits & 0xFFFF))[0]


def install(fast: bool = True) -> None:
    """dronecan's serialisation uses these from now on (idempotent); ``fast=False``: its own again."""
    dronecan.transport.f16_from_f32, dronecan.transport.f32_from_f16 = (
        (f16_from_f32, f32_from_f16) if fast else DRONECANS
    )
