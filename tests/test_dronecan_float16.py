"""The struct-based float16 codec gives dronecan's own bits: every half decoded, every rounding tie
and boundary encoded, and a message packed the same either way."""

import itertools
import math
import struct

import dronecan
import pytest
from dronecan import transport

from drivers import dronecan_float16 as fast

ORIGINAL = fast.DRONECANS  # dronecan's own, as imported: whatever a test before this one installed
assert all(f.__module__ == "dronecan.transport" for f in ORIGINAL)


def _halves() -> list[float]:
    out = []
    for h in range(0x7C00):  # every finite positive half
        out.append(struct.unpack("<e", struct.pack("<H", h))[0])
    return out


def test_every_half_decodes_to_dronecans_value():
    for h in range(65536):
        a, b = ORIGINAL[1](h), fast.f32_from_f16(h)
        assert a == b or (math.isnan(a) and math.isnan(b)), h


def test_every_tie_and_neighbour_encodes_to_dronecans_bits():
    halves = _halves()
    values = [0.0, -0.0, 65504.0, 65519.0, 65520.0, 1e6, -1e6, math.inf, -math.inf]
    for lo, hi in itertools.pairwise(halves):
        mid = (lo + hi) / 2
        values += [lo, mid, math.nextafter(mid, 0.0), math.nextafter(mid, math.inf), -mid]
    for v in values:
        f32 = struct.unpack("<f", struct.pack("<f", v))[0] if abs(v) < 3e38 else v
        assert fast.f16_from_f32(f32) == ORIGINAL[0](f32), v
    assert fast.f16_from_f32(math.nan) == ORIGINAL[0](math.nan)


def test_a_message_packs_the_same_with_either_codec():
    def packed() -> bytes:
        msg = dronecan.uavcan.equipment.esc.Status(
            voltage=48.3, current=-2.71, temperature=301.2, esc_index=2
        )
        return transport.bytes_from_bits(msg._pack())

    fast.install(fast=False)
    before = packed()
    fast.install()
    assert transport.f16_from_f32 is fast.f16_from_f32 and packed() == before


@pytest.fixture(autouse=True)
def _restore():
    was = (transport.f16_from_f32, transport.f32_from_f16)
    yield
    transport.f16_from_f32, transport.f32_from_f16 = was


def test_random_values_of_every_magnitude_encode_to_dronecans_bits():
    rng = __import__("random").Random(7)
    for _ in range(20_000):
        v = rng.choice((-1, 1)) * 10 ** rng.uniform(-9, 6)
        f32 = struct.unpack("<f", struct.pack("<f", v))[0]
        assert fast.f16_from_f32(f32) == ORIGINAL[0](f32), v
