"""The sonar-loss failsafe (issue 28): declared after FS_SONAR_TIMEOUT without an answered ping, acted
on per FS_SONAR_ENABLE, the contacts dropped after FS_SONAR_COAST, the return restoring nothing; and
a sweep whose beams went unanswered is not taken as sea seen empty."""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot import telemetry
from autopilot.commands import command_long
from autopilot.config import AutopilotConfig
from autopilot.modes import Mode
from autopilot.params import PARAMS
from autopilot.sonar_failsafe import SonarFailsafe, SonarFailsafeParams

from .test_gcs_failsafe import in_auto, texts


@pytest.mark.parametrize(
    ("enable", "said", "mode", "speed"),
    [
        (1, "warning only", Mode.AUTO, 1.0),
        (2, "stopping (0.3 m/s)", Mode.AUTO, 0.3),
        (3, "holding position", Mode.POSHOLD, 1.0),
    ],
)
def test_the_loss_is_declared_at_the_timeout_and_acted_on(enable, said, mode, speed):
    core, fs = in_auto(), SonarFailsafe()
    p = SonarFailsafeParams(enable=enable, timeout_s=5.0, coast_s=600.0, slow_speed_mps=0.3)
    assert not fs.check(100.0, 100.0, core, p)
    assert not fs.check(104.9, 100.0, core, p) and not fs.lost and texts(core) == []
    assert not fs.check(105.1, 100.0, core, p)
    assert fs.lost and core.mode == mode and core.cruise_speed_mps == speed and core.armed
    assert texts(core)[-1] == f"Sonar lost: no echo 5 s, {said}"  # after "Mode POSHOLD" for 3
    fs.check(134.0, 100.0, core, p)
    assert texts(core) == []
    fs.check(135.2, 100.0, core, p)
    assert texts(core) == ["Sonar failsafe: still no echo"]


def test_the_contacts_are_dropped_once_after_the_coast_and_the_return_restores_the_speed():
    core, fs, p = in_auto(), SonarFailsafe(), SonarFailsafeParams(enable=2, timeout_s=5.0, coast_s=30.0)
    fs.check(0.0, 0.0, core, p)
    drops = [t for t in (6.0, 29.9, 30.1, 31.0, 60.0) if fs.check(t, 0.0, core, p)]
    assert drops == [30.1] and core.cruise_speed_mps == 0.0
    assert "Sonar silent 30 s: contacts dropped" in texts(core)
    assert not fs.check(61.0, 60.5, core, p)  # an answer at 60.5 s
    assert not fs.lost and texts(core) == ["Sonar back: speed 1.0 m/s again"]
    assert core.cruise_speed_mps == 1.0 and core.mode == Mode.AUTO


def test_a_speed_the_operator_set_meanwhile_stands_and_hold_has_no_automatic_return():
    core, fs, p = in_auto(), SonarFailsafe(), SonarFailsafeParams(enable=2)
    fs.check(0.0, 0.0, core, p)
    fs.check(3.0, 0.0, core, p)
    core.cruise_speed_mps = 0.5  # a DO_CHANGE_SPEED while it was lost
    fs.check(4.0, 3.5, core, p)
    assert core.cruise_speed_mps == 0.5 and texts(core)[-1] == "Sonar back"
    core, fs, p = in_auto(), SonarFailsafe(), SonarFailsafeParams(enable=3)
    fs.check(0.0, 0.0, core, p)
    fs.check(3.0, 0.0, core, p)
    fs.check(4.0, 3.5, core, p)
    assert core.mode == Mode.POSHOLD and texts(core)[-1] == "Sonar back"


def test_a_sonar_never_asked_is_not_lost_and_off_never_declares():
    core, fs, p = in_auto(), SonarFailsafe(), SonarFailsafeParams(enable=1, timeout_s=5.0)
    fs.check(10.0, None, core, p)
    fs.check(1000.0, None, core, p)
    assert not fs.lost  # no cycle has run to ask it (no AHRS): that is the AHRS's loss to say
    core, fs = in_auto(), SonarFailsafe()
    fs.check(0.0, 0.0, core, SonarFailsafeParams(enable=0))
    assert not fs.check(math.inf, 0.0, core, SonarFailsafeParams(enable=0)) and not fs.lost


def test_hold_without_a_position_stops_instead():
    core, fs, p = in_auto(), SonarFailsafe(), SonarFailsafeParams(enable=3)
    core.own = core.own.__class__(**{**core.own.__dict__, "healthy": False})
    fs.check(0.0, 0.0, core, p)
    fs.check(2.5, 0.0, core, p)
    assert not core.armed and texts(core)[-1] == "Sonar lost: no echo 2 s, disarmed"


def test_sys_status_and_heartbeat_say_the_sonar():
    ok = telemetry.Health(ahrs=True, dvl=True, escs=True, armed=True, sonar=True)
    lost = telemetry.Health(ahrs=True, dvl=True, escs=True, armed=True, sonar=False)
    none = telemetry.Health(ahrs=True, dvl=True, escs=True, armed=True)
    bit = mavlink.MAV_SYS_STATUS_SENSOR_PROXIMITY
    assert telemetry.sys_status(ok, 0.0).onboard_control_sensors_health & bit
    status = telemetry.sys_status(lost, 0.0)
    assert status.onboard_control_sensors_present & bit and not status.onboard_control_sensors_health & bit
    assert not telemetry.sys_status(none, 0.0).onboard_control_sensors_present & bit  # no sonar: not claimed
    assert telemetry.failing(lost) and not telemetry.failing(ok) and not telemetry.failing(none)


def test_the_parameters_are_named_and_checked():
    names = {p.name for p in PARAMS}
    assert {"FS_SONAR_ENABLE", "FS_SONAR_TIMEOUT", "FS_SONAR_COAST", "FS_SONAR_SPEED"} <= names
    assert all(len(n) <= 16 for n in names)
    with pytest.raises(ValueError, match="enable"):
        SonarFailsafeParams(enable=4).validate()
    with pytest.raises(ValueError, match="coast_s"):
        SonarFailsafeParams(timeout_s=10.0, coast_s=5.0).validate()
    # SAFETY-CASES D1: said 2 s after the last echo, dropped by 5 s, the speed setpoint to 0.
    assert AutopilotConfig().sonar_failsafe == SonarFailsafeParams(2, 2.0, 5.0, 0.0)


def test_arming_is_refused_while_the_sonar_is_lost_and_allowed_once_it_is_back():
    core, fs = in_auto(), SonarFailsafe()
    p = SonarFailsafeParams(enable=2, timeout_s=2.0)
    core.arming_check = lambda: fs.arming_block(p)
    fs.check(0.0, 0.0, core, p)
    fs.check(3.0, 0.0, core, p)
    assert fs.lost
    core.handle(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0), 3.0)
    (ack,) = core.handle(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 3.1)
    assert ack.result == mavlink.MAV_RESULT_DENIED and not core.armed
    assert "Arm: sonar lost" in texts(core)
    fs.check(4.0, 3.9, core, p)  # an answer: back
    (ack,) = core.handle(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), 4.1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and core.armed
    assert fs.arming_block(SonarFailsafeParams(enable=1)) is None  # warn only: no block
