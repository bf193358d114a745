"""SAFETY-CASES B6: what we send is checked against its wire types before pymavlink packs it."""

from __future__ import annotations

import inspect
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.companion.takeover import Stage, Takeover
from autopilot.link import Router
from autopilot.setpoint import Setpoint, SetpointError, from_mavlink, outgoing_velocity
from drivers.mavlink_wire import wire_fault
from tests.test_companion import TURN, ack, view

HOSTILE = (math.nan, math.inf, -math.inf, 1e39, -1e39, 2**64, -1, 1.5, 300)


def zero_message(cls):
    """An instance of a dialect message with every field zero (empty strings, zero arrays)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    args = {}
    for name in list(inspect.signature(cls.__init__).parameters)[1:]:
        if types[name] == "char":
            args[name] = b""
        else:
            args[name] = [0] * lengths[name] if lengths[name] else 0
    return cls(**args)


def test_every_field_of_every_message_refused_before_pack_or_packed():
    """For each of the dialect's messages and fields, each hostile value either packs or is refused by
    the check, never by pack() failing: the check is complete for what pack() rejects."""
    router = Router(endpoints=[], system_id=1, component_id=1)
    tried = refused = 0
    for cls in set(mavlink.mavlink_map.values()):
        base = zero_message(cls)
        assert wire_fault(base) is None, cls.__name__
        for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
            if ftype == "char":
                continue
            for value in HOSTILE:
                msg = zero_message(cls)
                old = getattr(msg, name)
                setattr(msg, name, [value] * len(old) if isinstance(old, list) else value)
                router.send(msg)
                tried += 1
                refused += wire_fault(msg) is not None
    assert router.dropped["encode_error"] == 0  # pack() never raised: the check saw it first
    assert router.dropped["encode_range"] == refused > 0
    assert tried > 10_000


@pytest.mark.parametrize(
    "field,value",
    [
        ("vx_mps", math.nan),
        ("vx_mps", math.inf),
        ("vx_mps", 1e39),
        ("heading_rad", math.nan),
        ("heading_rad", -math.inf),
        ("yaw_rate_radps", 1e39),
        ("yaw_rate_radps", math.nan),
    ],
)
def test_an_outgoing_setpoint_not_finite_or_out_of_range_is_refused_not_sent(field, value):
    good = Setpoint(stamp_s=0.0, kind="velocity", vx_mps=1.0, vy_mps=0.0, heading_rad=0.5)
    bad = Setpoint(**{**good.__dict__, field: value})
    with pytest.raises(SetpointError):
        outgoing_velocity(bad, time_boot_ms=0, target_system=1, target_component=1)
    # The takeover sends nothing for it, counts it, and sends the next good one.
    t, v = Takeover(setpoint_period_s=0.1), view()
    t.step(0.0, v, TURN, good, 2, True)
    t.on_ack(ack(), v)
    assert t.stage == Stage.AVOIDING
    assert t.step(0.2, v, TURN, bad, 2, True) == [] and t.setpoints_refused == 1
    (msg,) = t.step(0.4, v, TURN, good, 2, True)
    assert from_mavlink(msg, 0.0).heading_rad == pytest.approx(0.5)


def test_an_outgoing_setpoints_clock_wraps_rather_than_overflows():
    sp = Setpoint(stamp_s=0.0, kind="velocity", vx_mps=0.5, vy_mps=0.0, yaw_rate_radps=0.1)
    msg = outgoing_velocity(sp, time_boot_ms=2**32 + 7, target_system=1, target_component=1)
    assert msg.time_boot_ms == 7 and wire_fault(msg) is None


def test_a_refused_message_is_warned_once_per_type(caplog):
    router = Router(endpoints=[], system_id=1, component_id=1)
    for _ in range(3):
        router.send(mavlink.MAVLink_attitude_message(0, 1e39, 0, 0, 0, 0, 0))
    router.send(mavlink.MAVLink_vfr_hud_message(0, 0, 0, 70000, 0, 0))
    assert router.dropped["encode_range"] == 4
    assert [r.getMessage().split(":")[0] for r in caplog.records] == [
        "not sending ATTITUDE",
        "not sending VFR_HUD",
    ]


def test_a_command_is_still_sent_when_its_fields_fit():
    router = Router(endpoints=[], system_id=1, component_id=1)
    router.send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, math.nan, 0, 0, 0, 0, 0))
    assert router.dropped == {}
