"""The vehicle core: ArduSub mode numbers, arming, command acks, other-system commands, GUIDED timeouts."""

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Mode
from autopilot.setpoint import velocity_setpoint
from autopilot.vehicle import CoreParams, VehicleCore
from estimation.navigation import OwnShip

ACC, DEN, UNS, TMP = (
    mavlink.MAV_RESULT_ACCEPTED,
    mavlink.MAV_RESULT_DENIED,
    mavlink.MAV_RESULT_UNSUPPORTED,
    mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
)


def own(t: float = 0.0, healthy: bool = True, heading: float = 0.0) -> OwnShip:
    return OwnShip(t, 0.0, 0.0, 0.0, 0.0, heading, 0.0, 0.0, 0.0, 0.1, healthy)


def cmd(command: int, *p: float, target: int = 1) -> mavlink.MAVLink_command_long_message:
    p = (*p, 0, 0, 0, 0, 0, 0, 0)[:7]
    return mavlink.MAVLink_command_long_message(target, 1, command, 0, *p)


def result(core: VehicleCore, msg) -> int:
    replies = core.handle(msg, 0.0)
    assert len(replies) == 1 and replies[0].get_type() == "COMMAND_ACK"
    return replies[0].result


def test_mode_numbers_are_ardusubs():
    assert (Mode.STABILIZE, Mode.AUTO, Mode.GUIDED, Mode.POSHOLD, Mode.MANUAL) == (0, 3, 4, 16, 19)
    assert mavlink.enums["SUB_MODE"][19].name == "SUB_MODE_MANUAL"
    assert mavlink.enums["SUB_MODE"][3].name == "SUB_MODE_AUTO"
    assert mavlink.enums["SUB_MODE"][4].name == "SUB_MODE_GUIDED"
    assert mavlink.enums["SUB_MODE"][16].name == "SUB_MODE_POSHOLD"


def test_no_thrust_before_arming():
    core = VehicleCore(CoreParams(), [(10.0, 0.0)])
    core.step(own(), 0.0)
    assert result(core, cmd(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.AUTO)) == ACC
    out = core.step(own(0.02), 0.02)
    assert out.esc_commands == [0] * 6 and out.setpoint is not None  # guidance runs, thrust does not
    assert result(core, cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == ACC
    out = core.step(own(0.04), 0.04)
    assert any(c != 0 for c in out.esc_commands)


def test_arming_needs_navigation():
    core = VehicleCore(CoreParams())
    assert result(core, cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == DEN
    assert not core.armed
    events = core.take_events()
    assert any("no AHRS" in t for _, t in events)


def test_command_results():
    core = VehicleCore(CoreParams())
    core.step(own(healthy=False), 0.0)
    assert result(core, cmd(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED)) == TMP  # no position yet
    assert result(core, cmd(mavlink.MAV_CMD_DO_SET_MODE, 1, 7)) == DEN  # CIRCLE: not offered
    assert result(core, cmd(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.AUTO)) in (DEN, TMP)
    assert result(core, cmd(mavlink.MAV_CMD_NAV_LAND)) == UNS
    assert result(core, cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.5)) == DEN
    assert result(core, cmd(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, float("nan"))) == DEN
    assert core.mode == Mode.MANUAL and not core.armed


def test_commands_for_another_system_are_dropped():
    core = VehicleCore(CoreParams())
    core.step(own(), 0.0)
    assert core.handle(cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=42), 0.0) == []
    assert not core.armed and core.rejected["other_target"] == 1


def test_guided_velocity_setpoint_times_out_into_hold():
    core = VehicleCore(CoreParams())
    core.step(own(), 0.0)
    assert result(core, cmd(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED)) == ACC
    core.handle(velocity_setpoint(surge_mps=0.8, yaw_rate_radps=0.05), 0.0)
    out = core.step(own(2.9), 2.9)
    assert out.demand.surge_mps == pytest.approx(0.8) and out.demand.yaw_rate_radps == pytest.approx(0.05)
    out = core.step(own(3.1), 3.1)
    assert out.setpoint is None and out.demand.surge_mps == pytest.approx(0.0)
    assert out.demand.heading_rad == pytest.approx(0.0)
    assert any("timeout" in t for _, t in core.take_events())


def test_setpoints_outside_guided_are_ignored():
    core = VehicleCore(CoreParams())
    core.step(own(), 0.0)
    core.handle(velocity_setpoint(surge_mps=0.8, heading_rad=1.0), 0.0)
    assert core.external is None and core.rejected["setpoint_not_guided"] == 1


def test_navigation_loss_drops_auto_to_stabilize():
    core = VehicleCore(CoreParams(), [(50.0, 0.0)])
    core.step(own(), 0.0)
    result(core, cmd(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.AUTO))
    core.step(own(0.1, healthy=False), 0.1)
    assert core.mode == Mode.STABILIZE


def test_apply_params_keeps_mission_and_avoidance_state():
    core = VehicleCore(CoreParams(), [(10.0, 0.0), (20.0, 0.0)])
    core.step(own(), 0.0)
    core.set_current(1)
    core.contacts = ["sentinel"]  # type: ignore[list-item]
    core._avoiding = (3,)
    core.apply_params(CoreParams())
    assert core.start_index == 1 and core.contacts == ["sentinel"] and core._avoiding == (3,)


def test_mission_set_current_to_the_active_item_keeps_the_leg_and_the_manoeuvre():
    """Repeated, it would otherwise reset avoidance each time and keep the vehicle re-planning."""
    core = VehicleCore(CoreParams(), [(100.0, 0.0), (200.0, 0.0)])
    core.step(own(), 0.0)
    assert result(core, cmd(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.AUTO)) == ACC
    resets: list[int] = []
    core.avoidance.reset = lambda: resets.append(1)  # type: ignore[method-assign]
    guidance = core.guidance
    assert all(core.set_current(0) for _ in range(10))
    assert core.guidance is guidance and not resets
    assert core.set_current(1) and core.active_index == 1 and resets == [1]


def test_every_default_stream_has_a_telemetry_builder():
    """A stream in the default rates with no builder would be scheduled and never sent."""
    from autopilot import telemetry
    from autopilot.link import DEFAULT_RATES_HZ

    assert set(DEFAULT_RATES_HZ) <= set(telemetry.STREAMS)
    assert "AUTOPILOT_VERSION" in telemetry.STREAMS  # sent on request only
