"""Setpoints are real pymavlink messages: they survive the wire and are consumed by control."""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.setpoint import (
    SetpointError,
    attitude_setpoint,
    body_velocity,
    from_mavlink,
    velocity_setpoint,
)


def over_the_wire(msg):
    tx = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    rx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    (out,) = rx.parse_buffer(msg.pack(tx))
    return out


def test_velocity_and_heading():
    sp = from_mavlink(over_the_wire(velocity_setpoint(surge_mps=0.8, heading_rad=1.2)), 5.0)
    assert sp.kind == "velocity" and sp.body_frame
    assert sp.vx_mps == pytest.approx(0.8) and sp.vy_mps == 0.0
    assert sp.heading_rad == pytest.approx(1.2) and sp.yaw_rate_radps is None
    assert sp.source_system == 255 and sp.stamp_s == 5.0


def test_velocity_and_yaw_rate():
    sp = from_mavlink(over_the_wire(velocity_setpoint(surge_mps=0.5, yaw_rate_radps=-0.1)), 0.0)
    assert sp.heading_rad is None and sp.yaw_rate_radps == pytest.approx(-0.1)


def test_local_ned_velocity():
    msg = mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b1001_1110_0111, 0, 0, 0, 0.3, 0.4, 0, 0, 0, 0, 0.5, 0
    )
    sp = from_mavlink(over_the_wire(msg), 0.0)
    assert not sp.body_frame and sp.vx_mps == pytest.approx(0.3) and sp.vy_mps == pytest.approx(0.4)
    assert sp.heading_rad == pytest.approx(0.5)


def test_attitude_quaternion_heading():
    for heading in (-3.0, -0.5, 0.0, 1.0, 3.1):
        sp = from_mavlink(over_the_wire(attitude_setpoint(heading)), 0.0)
        assert sp.kind == "attitude"
        assert math.remainder(sp.heading_rad - heading, 2 * math.pi) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize(
    "msg",
    [
        velocity_setpoint(surge_mps=float("nan"), heading_rad=0.0),
        velocity_setpoint(surge_mps=0.5, heading_rad=float("inf")),
        velocity_setpoint(surge_mps=50.0, heading_rad=0.0),
        velocity_setpoint(surge_mps=0.5, yaw_rate_radps=9.0),
        mavlink.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0, 5, 5, 0, 0, 0, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, 6, 0b110111000111, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0
        ),
        mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 0b0000_0111, [0, 0, 0, 0], 0, 0, 0, 0),
        mavlink.MAVLink_heartbeat_message(12, 3, 0, 0, 0, 3),
    ],
    ids=[
        "nan-speed",
        "inf-yaw",
        "speed-range",
        "rate-range",
        "position",
        "global-frame",
        "zero-quat",
        "not-sp",
    ],
)
def test_unusable_setpoints_raise(msg):
    with pytest.raises(SetpointError):
        from_mavlink(msg, 0.0)


@pytest.mark.parametrize(
    "surge,heading,rate", [(1.0, 0.3, None), (0.5, None, -0.17), (1.3, -3.0, None), (0.0, 1.2345678901, None)]
)
def test_the_onboard_setpoint_is_what_control_reads_from_the_message(surge, heading, rate):
    """AUTO hands control its setpoint directly: the same Setpoint, to the bit, as decoding the message."""
    msg = velocity_setpoint(surge_mps=surge, heading_rad=heading, yaw_rate_radps=rate)
    assert body_velocity(7.5, surge_mps=surge, heading_rad=heading, yaw_rate_radps=rate) == from_mavlink(
        msg, 7.5
    )


def test_the_onboard_setpoint_is_checked_as_a_received_one():
    with pytest.raises(SetpointError):
        body_velocity(0.0, surge_mps=math.nan, heading_rad=0.0)
    with pytest.raises(SetpointError):
        body_velocity(0.0, surge_mps=1.0, yaw_rate_radps=3.0)
