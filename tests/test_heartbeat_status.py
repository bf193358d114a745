"""HEARTBEAT's system status and SYS_STATUS's battery fields: CRITICAL while a failsafe is in force
(as ArduSub's), and no made-up battery voltage."""

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Mode
from autopilot.telemetry import Health, failing, heartbeat, sys_status


def health(**bad: bool) -> Health:
    return Health(**{"ahrs": True, "dvl": True, "escs": True, "armed": True, **bad})


def test_a_failsafe_makes_the_heartbeat_critical():
    assert not failing(health())
    for bad in ({"ahrs": False}, {"control": False}, {"dvl": False}):
        assert failing(health(**bad)), bad
        assert heartbeat(Mode.AUTO, True, failing(health(**bad))).system_status == mavlink.MAV_STATE_CRITICAL
    # No position on the bench, disarmed, is no failsafe; no AHRS is one, armed or not.
    assert not failing(health(dvl=False, armed=False)) and failing(health(ahrs=False, armed=False))
    assert heartbeat(Mode.AUTO, True).system_status == mavlink.MAV_STATE_ACTIVE
    assert heartbeat(Mode.MANUAL, False).system_status == mavlink.MAV_STATE_STANDBY


def test_sys_status_says_the_battery_is_not_measured():
    s = sys_status(health(), 0.25)
    assert (s.voltage_battery, s.current_battery, s.battery_remaining) == (0xFFFF, -1, -1)
    assert s.load == 250
    codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    assert codec.decode(bytearray(s.pack(codec))).voltage_battery == 0xFFFF  # fits its uint16
