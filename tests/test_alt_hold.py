"""ALT_HOLD as ArduSub flies it on a vehicle without depth control: the heading of a SET_ATTITUDE_TARGET
for 5 s, then the heading it has; surge and sway from MANUAL_CONTROL, neutral after the pilot timeout;
no position needed; GUIDED's velocity targets refused."""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.commands import PilotInput
from autopilot.control import ControlParams
from autopilot.modes import Mode
from autopilot.pilot_modes import pilot_demand
from autopilot.setpoint import Setpoint, attitude_setpoint, velocity_setpoint
from autopilot.vehicle import CoreParams, VehicleCore
from estimation.navigation import OwnShip


def own(t: float, heading: float = 0.0, healthy: bool = False) -> OwnShip:
    return OwnShip(t, 0.0, 0.0, 0.0, 0.0, heading, 0.0, 0.0, 0.0, 1000.0, healthy)


def manual(x: int, y: int = 0, r: int = 0) -> mavlink.MAVLink_manual_control_message:
    return mavlink.MAVLink_manual_control_message(1, x, y, 500, r, 0)


def althold_core() -> VehicleCore:
    core = VehicleCore(CoreParams())
    core.step(own(0.0, heading=0.3), 0.0)
    assert core.set_mode(Mode.ALT_HOLD) == (mavlink.MAV_RESULT_ACCEPTED, "")
    return core


def test_alt_hold_is_ardusubs_mode_2_and_needs_no_position():
    assert Mode.ALT_HOLD == 2 and mavlink.enums["SUB_MODE"][2].name == "SUB_MODE_ALT_HOLD"
    core = althold_core()  # the own ship is unhealthy: no position
    out = core.step(own(0.02, heading=0.3), 0.02)
    assert core.mode == Mode.ALT_HOLD and out.demand.heading_rad == pytest.approx(0.3)


def test_attitude_target_steers_for_five_seconds_then_the_heading_it_has_is_held():
    core = althold_core()
    core.handle(attitude_setpoint(1.2), 1.0)
    out = core.step(own(5.9, heading=1.1), 5.9)
    assert out.demand.heading_rad == pytest.approx(1.2)
    out = core.step(own(6.1, heading=1.1), 6.1)
    assert out.demand.heading_rad == pytest.approx(1.1) and core.external is None
    assert any("attitude target timeout" in t for _, t in core.take_events())
    out = core.step(own(7.0, heading=1.15), 7.0)
    assert out.demand.heading_rad == pytest.approx(1.1)  # held, not drifting with the vehicle


def test_pilot_surge_and_sway_apply_under_an_attitude_target_and_stop_after_the_pilot_timeout():
    core = althold_core()
    core.handle(attitude_setpoint(-0.5), 0.0)
    core.handle(manual(600, -200, 900), 0.0)
    out = core.step(own(0.5), 0.5)
    c = core.params.control
    assert out.demand.surge_mps == pytest.approx(0.6 * c.max_speed_mps)
    assert out.demand.sway_mps == pytest.approx(-0.2 * c.max_speed_mps)
    assert out.demand.heading_rad == pytest.approx(-0.5)  # the pilot's yaw waits for the target to end
    out = core.step(own(1.5), 1.5)  # FS_PILOT_TIMEOUT (1 s) passed: neutral
    assert out.demand.surge_mps == 0.0 and out.demand.heading_rad == pytest.approx(-0.5)


def test_alt_hold_refuses_velocity_targets_and_yaw_rate_only_attitudes():
    core = althold_core()
    core.handle(velocity_setpoint(surge_mps=0.8, heading_rad=1.0), 0.0)
    assert core.external is None and core.rejected["setpoint_not_guided"] == 1
    rate_only = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 128 | 64, [1, 0, 0, 0], 0, 0, 0.3, 0)
    core.handle(rate_only, 0.0)
    assert core.external is None and core.rejected["bad_setpoint"] == 1
    nan = attitude_setpoint(0.0)
    nan.q = [math.nan, 0, 0, 0]
    core.handle(nan, 0.0)
    assert core.external is None and core.rejected["bad_setpoint"] == 2


def test_stabilize_ignores_attitude_targets():
    core = VehicleCore(CoreParams())
    core.step(own(0.0, heading=0.3), 0.0)
    core.set_mode(Mode.STABILIZE)
    core.handle(attitude_setpoint(1.2), 0.0)
    assert core.external is None and core.rejected["setpoint_not_guided"] == 1


def test_pilot_demand_yaw_turns_and_the_heading_it_leaves_is_held():
    c = ControlParams()
    turning = pilot_demand(PilotInput(0.0, 0.0, 0.0, 0.5), 0.0, 0.4, c)
    assert turning.demand.heading_rad is None and turning.demand.yaw_rate_radps > 0
    assert turning.hold_heading_rad == pytest.approx(0.4)
    held = pilot_demand(PilotInput(0.0, 0.0, 0.0, 0.0), 0.4, 0.45, c)
    assert held.demand.heading_rad == pytest.approx(0.4)
    target = Setpoint(stamp_s=0.0, kind="attitude", heading_rad=2.0)
    steered = pilot_demand(PilotInput(0.0, 0.0, 0.0, 0.5), 0.4, 0.45, c, target=target, now_s=4.0)
    assert steered.demand.heading_rad == pytest.approx(2.0) and not steered.target_expired
