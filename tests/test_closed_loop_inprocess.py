"""The closed loop in one process (virtual bus, DVL over loopback TCP, lockstep): AUTO and GUIDED.

The same behaviours are asserted over vcan0 with two processes in tests/sitl/.
"""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.commands import command_long
from autopilot.config import AutopilotConfig
from autopilot.modes import Mode
from autopilot.setpoint import velocity_setpoint
from sitl.metrics import step_response, track_figures, unwrap_deg
from sitl.scenario import Scenario, SimSpec, TrackSpec, VehicleStart
from ukwial.demo import InProcessLoop


def make_loop(points, duration=200.0) -> InProcessLoop:
    scenario = Scenario(
        name="t",
        vehicle=VehicleStart(),
        track=TrackSpec(points=points),
        sim=SimSpec(duration_s=duration, seed=3),
    )
    return InProcessLoop(scenario, AutopilotConfig())


def test_auto_follows_a_two_leg_track():
    points = [(40.0, 0.0), (60.0, 30.0)]
    loop = make_loop(points)
    try:
        loop.start_auto()
        loop.run_until(110.0)
    finally:
        loop.close()
    figs = track_figures(loop.truth, points)
    assert loop.app.core.reached == [0, 1]
    assert max(figs.closest_m) < 3.0
    assert figs.cross_track_rms_m < 1.0
    assert loop.app.can_port.dropped == {}


def test_guided_heading_step_of_30_deg():
    loop = make_loop([(10.0, 0.0)])
    try:
        loop.run_until(2.0)
        for msg in (
            command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1),
            command_long(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED),
        ):
            assert loop.send(msg)[0].result == mavlink.MAV_RESULT_ACCEPTED
        t_step = loop.runner.sim.t_s
        while loop.runner.sim.t_s < t_step + 25.0:
            loop.send(velocity_setpoint(surge_mps=0.5, heading_rad=math.radians(30.0)))
            loop.run_until(loop.runner.sim.t_s + 0.5)
    finally:
        loop.close()
    times = [s["t_s"] for s in loop.truth]
    heading = unwrap_deg([s["own"]["heading_rad"] for s in loop.truth])
    r = step_response(times, heading, start=0.0, target=30.0, t_step=t_step)
    assert r.overshoot_fraction <= 0.10
    assert r.settling_time_s < 15.0
    assert r.final_error_fraction < 0.05


def test_guided_yaw_rate_is_followed_then_holds_after_timeout():
    loop = make_loop([(10.0, 0.0)])
    try:
        loop.run_until(2.0)
        loop.send(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        loop.send(command_long(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.GUIDED))
        t0 = loop.runner.sim.t_s
        while loop.runner.sim.t_s < t0 + 15.0:
            loop.send(velocity_setpoint(surge_mps=0.5, yaw_rate_radps=math.radians(5.0)))
            loop.run_until(loop.runner.sim.t_s + 0.5)
        t_last = loop.runner.sim.t_s
        loop.run_until(t_last + 15.0)
    finally:
        loop.close()
    rate = [math.degrees(s["own"]["r_radps"]) for s in loop.truth if t0 + 8 <= s["t_s"] <= t0 + 15]
    assert sum(rate) / len(rate) == pytest.approx(5.0, abs=0.3)
    late = [s["own"] for s in loop.truth if s["t_s"] >= t_last + 12.0]
    assert all(abs(o["u_mps"]) < 0.1 and abs(math.degrees(o["r_radps"])) < 0.5 for o in late)


def test_a_fault_in_the_control_cycle_stops_the_thrusters_disarms_and_says_so(caplog):
    """A bug that raises in the cycle (here injected into the core's step) must not end the process:
    the thrusters get neutral commands, the vehicle is disarmed and a ground station is told, and
    once the cycle runs again the operator can re-arm and go on."""
    loop = make_loop([(200.0, 0.0)])
    sys_bits = mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    try:
        loop.start_auto()
        loop.run_until(30.0)
        assert loop.truth[-1]["own"]["u_mps"] > 0.5
        assert loop.app._build("SYS_STATUS").onboard_control_sensors_health & sys_bits == sys_bits

        def broken(own, now_s):
            raise ZeroDivisionError("injected")

        loop.app.core.step = broken
        with caplog.at_level("INFO"):
            loop.run_until(40.0)
        assert not loop.app.core.armed
        assert loop.app.faults["ZeroDivisionError"] > 100  # every cycle, counted
        assert not loop.runner.sim.thrust_demand_n().any()
        assert loop.truth[-1]["own"]["u_mps"] < 0.3  # stopping
        assert loop.app._build("SYS_STATUS").onboard_control_sensors_health & sys_bits == 0
        said = [r.getMessage() for r in caplog.records]
        assert said.count("Control fault (ZeroDivisionError): disarmed") == 1  # once, not per cycle

        del loop.app.core.step  # the class's step again
        loop.run_until(42.0)
        assert loop.app._build("SYS_STATUS").onboard_control_sensors_health & sys_bits == sys_bits
        assert not loop.app.core.armed  # recovering does not re-arm by itself
        arm = command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert loop.send(arm)[0].result == mavlink.MAV_RESULT_ACCEPTED
        loop.run_until(60.0)
    finally:
        loop.close()
    assert loop.truth[-1]["own"]["u_mps"] > 0.5
