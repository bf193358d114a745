"""The battery (issue 28, SAFETY-CASES C7): the SITL's pack published as DroneCAN BatteryInfo, read
into SYS_STATUS (unknown when none is heard), and ArduSub's low-battery failsafe (BATT_LOW_VOLT,
BATT_LOW_TIMER, BATT_FS_LOW_ACT) on the in-process autopilot."""

from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import telemetry
from autopilot.battery_failsafe import BatteryFailsafeParams, BatteryMonitor, battery_status
from autopilot.commands import command_long
from autopilot.config import AutopilotConfig
from autopilot.params import PARAMS
from sitl.battery import Battery, BatterySpec
from sitl.scenario import Scenario, SensorsSpec, SimSpec, TrackSpec
from ukwial.demo import InProcessLoop

from .test_can_errors import _heard
from .test_gcs_failsafe import in_auto, texts

UNKNOWN_MV = 0xFFFF


def info(voltage: float, current: float = 10.0, soc: int = 50) -> SimpleNamespace:
    return SimpleNamespace(voltage=voltage, current=current, state_of_charge_pct=soc)


def test_the_pack_falls_with_the_energy_drawn_and_sags_with_the_current():
    b = Battery(BatterySpec(capacity_wh=100.0))
    assert b.voltage() == pytest.approx(54.6)
    b.step(np.full(4, 100.0), 1.0)  # 40 W hotel + 4 x 100^1.5 W
    assert b.current_a == pytest.approx(4040.0 / 54.6, rel=1e-3)
    assert b.voltage() < b.open_circuit_v() < 54.6
    for _ in range(90):
        b.step(np.full(4, 100.0), 1.0)  # about 101 Wh: empty
    assert b.soc == 0.0 and b.open_circuit_v() == pytest.approx(39.0)
    msg = b.info()
    assert msg.state_of_charge_pct == 0 and msg.full_charge_capacity_wh == 100.0


def test_a_reading_below_the_voltage_for_the_timer_is_low_once_and_act_2_disarms():
    core, mon = in_auto(), BatteryMonitor()
    p = BatteryFailsafeParams(low_volt=45.0, low_timer_s=10.0, fs_low_act=2)

    def at(t: float, volts: float) -> None:  # a BatteryInfo at 1 Hz, checked as it comes
        mon.on_info(info(volts), t)
        mon.check(t, core, p)

    at(100.0, 44.0)
    at(105.0, 46.0)  # back above: the timer starts again
    for t in range(106, 116):
        at(float(t), 44.5)
    assert not mon.low and core.armed  # 9 s below
    at(116.0, 44.5)
    assert mon.low and not core.armed
    assert texts(core)[-2:] == ["Battery 1 is low 44.50V used 44 mAh", "Disarmed"]  # 16 s at 10 A
    at(130.0, 44.0)
    assert texts(core) == []  # said once; the failsafe does not clear, as ArduPilot's


def test_off_by_default_warn_only_keeps_flying_and_bad_readings_are_dropped():
    core, mon = in_auto(), BatteryMonitor()
    mon.on_info(info(10.0), 0.0)
    mon.check(100.0, core, BatteryFailsafeParams())  # BATT_LOW_VOLT 0: off, as ArduSub's default
    assert not mon.low
    for bad in (math.nan, -1.0, 0.0, math.inf):
        mon.on_info(info(bad), 1.0)
    assert mon.rejected == 4 and mon.reading.voltage_v == 10.0
    mon = BatteryMonitor()
    mon.on_info(info(40.0), 0.0)
    mon.check(0.0, core, BatteryFailsafeParams(low_volt=45.0, low_timer_s=0.0, fs_low_act=1))
    assert mon.low and core.armed and texts(core)[-1] == "Battery 1 is low 40.00V used 0 mAh"


def test_sys_status_says_the_battery_or_unknown_never_a_made_up_value():
    mon = BatteryMonitor()
    health = telemetry.Health(ahrs=True, dvl=True, escs=True, armed=True, battery=mon.fresh(0.0))
    status = telemetry.sys_status(health, 0.0)
    assert (status.voltage_battery, status.current_battery, status.battery_remaining) == (UNKNOWN_MV, -1, -1)
    assert not status.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    mon.on_info(info(48.25, current=12.5, soc=61), 10.0)
    health = telemetry.Health(ahrs=True, dvl=True, escs=True, armed=True, battery=mon.fresh(12.0))
    status = telemetry.sys_status(health, 0.0)
    assert (status.voltage_battery, status.current_battery, status.battery_remaining) == (48250, 1250, 61)
    assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    assert mon.fresh(15.1) is None  # stale after 5 s: unknown again


def test_the_parameters_have_ardupilots_names_and_surface_mode_is_refused():
    names = {p.name for p in PARAMS}
    assert {"BATT_LOW_VOLT", "BATT_LOW_TIMER", "BATT_FS_LOW_ACT"} <= names
    with pytest.raises(ValueError, match="surface"):
        BatteryFailsafeParams(fs_low_act=3).validate()
    assert AutopilotConfig().battery_failsafe == BatteryFailsafeParams(0.0, 10.0, 0)


def test_in_process_the_sitl_pack_runs_low_and_the_autopilot_disarms_within_the_timer(tmp_path):
    scenario = Scenario(
        name="battery",
        track=TrackSpec(points=[[300.0, 0.0]]),
        sim=SimSpec(duration_s=120, seed=2),
        sensors=SensorsSpec(battery=BatterySpec(capacity_wh=3.0)),
    )
    p = BatteryFailsafeParams(low_volt=45.0, low_timer_s=2.0, fs_low_act=2)
    loop = InProcessLoop(scenario, replace(AutopilotConfig(), battery_failsafe=p), state_dir=tmp_path)
    heard = _heard(loop)
    try:
        loop.start_auto()
        loop.run_until(3.0)
        seen = loop.app._health().battery
        assert seen is not None and 39.0 < seen.voltage_v < 54.7 and seen.remaining_pct is not None
        crossed = None
        while not any(t.startswith("Battery 1 is low") for _, t in heard):
            loop.tick()
            t, v = loop.runner.sim.t_s, loop.runner.sim.battery.voltage()
            if crossed is None and v < p.low_volt:
                crossed = t
            assert t < 60.0, "never said"
        said = loop.runner.sim.t_s
        print(f"pack below {p.low_volt} V at {crossed:.2f} s; said at {said:.2f} s")
        # C7: within BATT_LOW_TIMER + 1 s (the reading comes at 1 Hz), and no further manoeuvres.
        assert crossed is not None and said - crossed <= p.low_timer_s + 1.0 + 1e-6
        assert not loop.app.core.armed
        status = telemetry.sys_status(loop.app._health(), 0.0)
        assert status.voltage_battery < 45000
        assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        # BATTERY_STATUS, the stream a ground station reads: the charge used, and the state low.
        report = loop.app._build("BATTERY_STATUS")
        assert report.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_LOW and report.current_consumed > 0
        assert report.voltages[0] == round(loop.app._health().battery.voltage_v * 1000)
    finally:
        loop.close()


def test_arming_is_refused_once_the_battery_is_low():
    core, mon = in_auto(), BatteryMonitor()
    p = BatteryFailsafeParams(low_volt=45.0, low_timer_s=2.0, fs_low_act=2)
    core.arming_check = lambda: mon.arming_block(p)
    for t in range(100, 104):
        mon.on_info(info(44.0), float(t))
        mon.check(float(t), core, p)
    assert mon.low and not core.armed
    (ack,) = core.handle(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 104.0)
    assert ack.result == mavlink.MAV_RESULT_DENIED and not core.armed
    assert "Arm: battery low" in texts(core)
    assert mon.arming_block(BatteryFailsafeParams(low_volt=45.0, fs_low_act=0)) is None  # no action


def test_the_charge_used_is_the_current_integrated_between_readings():
    mon = BatteryMonitor()
    mon.on_info(info(50.0, current=float("nan")), 0.0)
    assert mon.consumed_mah is None  # no current measured: unknown, not zero
    for t in range(1, 11):  # 36 A for 9 s of readings: 90 mAh
        mon.on_info(info(50.0, current=36.0), float(t))
    assert mon.consumed_mah == pytest.approx(90.0)
    mon.on_info(info(50.0, current=36.0), 30.0)  # a 20 s gap (stale): not guessed at
    mon.on_info(info(50.0, current=float("inf")), 31.0)  # an impossible current: not counted
    mon.on_info(info(50.0, current=72.0), 32.0)
    assert mon.consumed_mah == pytest.approx(90.0)
    mon.on_info(info(50.0, current=36.0), 33.0)  # trapezoid of 72 A and 36 A over 1 s
    assert mon.consumed_mah == pytest.approx(90.0 + 15.0)
    assert mon.fresh(33.0).consumed_mah == pytest.approx(105.0)


def test_capacity_left_below_low_mah_is_low_then_below_crt_mah_critical_which_disarms():
    core, mon = in_auto(), BatteryMonitor()
    p = BatteryFailsafeParams(capacity_mah=1000.0, low_mah=300.0, crt_mah=100.0, fs_low_act=1, fs_crt_act=2)
    said_at, said = {}, []
    for t in range(0, 101):  # 36 A: 10 mAh a second
        mon.on_info(info(50.0, current=36.0), float(t))
        mon.check(float(t), core, p)
        for text in texts(core):
            said.append(text)
            said_at.setdefault(text.split(" 50.00V")[0], t)
    assert said_at["Battery 1 is low"] == 71  # 710 mAh used: 290 left
    assert said_at["Battery 1 is critical"] == 91
    assert mon.low and mon.critical and not core.armed
    assert "Battery 1 is low 50.00V used 710 mAh" in said
    assert said[-2:] == ["Battery 1 is critical 50.00V used 910 mAh", "Disarmed"]
    core2 = in_auto()
    core2.arm(False)
    core2.arming_check = lambda: mon.arming_block(BatteryFailsafeParams(fs_crt_act=1))
    (ack,) = core2.handle(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 101.0)
    assert ack.result == mavlink.MAV_RESULT_DENIED


def test_critical_voltage_after_low_and_mah_thresholds_need_a_capacity_above_them():
    core, mon = in_auto(), BatteryMonitor()
    p = BatteryFailsafeParams(low_volt=45.0, crt_volt=42.0, low_timer_s=2.0, fs_low_act=1, fs_crt_act=2)
    for t, v in ((0, 44.0), (1, 44.0), (2, 44.0), (3, 41.0), (4, 41.0), (5, 41.0)):
        mon.on_info(info(v, current=0.0), float(t))
        mon.check(float(t), core, p)
    assert [x.split("V")[0] for x in texts(core) if x.startswith("Battery")] == [
        "Battery 1 is low 44.00",
        "Battery 1 is critical 41.00",
    ]
    assert not core.armed
    # No capacity (0) or one below the threshold: the mAh failsafes stay off, however much is used.
    for capacity in (0.0, 200.0):
        mon = BatteryMonitor(consumed_mah=10_000.0)
        mon.on_info(info(50.0), 0.0)
        mon.check(0.0, in_auto(), BatteryFailsafeParams(capacity_mah=capacity, low_mah=300.0))
        assert not mon.low


def test_thresholds_are_checked_as_ardupilot_checks_them():
    for bad in (
        BatteryFailsafeParams(low_volt=45.0, crt_volt=45.0),
        BatteryFailsafeParams(low_mah=100.0, crt_mah=200.0),
        BatteryFailsafeParams(fs_crt_act=3),
        BatteryFailsafeParams(fs_crt_act=7),
        BatteryFailsafeParams(capacity_mah=-1.0),
    ):
        with pytest.raises(ValueError):
            bad.validate()
    BatteryFailsafeParams(
        low_volt=45.0, crt_volt=42.0, capacity_mah=20_000, low_mah=3000, crt_mah=1000
    ).validate()


def test_battery_status_reports_the_pack_as_ardupilot_does():
    assert battery_status(None) is None
    mon = BatteryMonitor()
    mon.on_info(info(48.3, current=12.5, soc=61), 0.0)
    mon.on_info(info(48.3, current=12.5, soc=61), 1.0)
    msg = battery_status(mon.fresh(1.0))
    assert list(msg.voltages) == [48300] + [0xFFFF] * 9
    assert msg.current_battery == 1250 and msg.current_consumed == 3 and msg.battery_remaining == 61
    assert msg.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_OK and msg.energy_consumed == -1
    mon.low = True
    assert battery_status(mon.fresh(1.0)).charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_LOW
    mon.critical = True
    assert battery_status(mon.fresh(1.0)).charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    (back,) = mavlink.MAVLink(None).parse_buffer(msg.pack(tx))  # it packs: every field in its range
    assert back.get_type() == "BATTERY_STATUS"
