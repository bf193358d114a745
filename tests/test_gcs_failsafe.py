"""The ground-station failsafe (SAFETY-CASES C1-C4, A10): ArduSub's FS_GCS_ENABLE and FS_GCS_TIMEOUT,
on a vehicle core in AUTO, with the clock handed in."""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.commands import arm_then_auto
from autopilot.config import AutopilotConfig
from autopilot.gcs_failsafe import GcsFailsafe, GcsFailsafeParams
from autopilot.link_policy import Commanders
from autopilot.modes import Mode
from autopilot.params import PARAMS
from autopilot.vehicle import CoreParams, VehicleCore
from estimation.navigation import OwnShip

GCS = Commanders(245, 255)


def heartbeat(system_id: int = 255):
    msg = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    msg.pack(mavlink.MAVLink(None, srcSystem=system_id, srcComponent=190))
    return msg


def in_auto() -> VehicleCore:
    core = VehicleCore(CoreParams(), [(200.0, 0.0)])
    own = OwnShip(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1, True)
    core.step(own, 0.0)
    for msg in arm_then_auto():
        assert core.handle(msg, 0.0)[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert core.armed and core.mode == Mode.AUTO
    core.take_events()
    return core


def texts(core: VehicleCore) -> list[str]:
    return [t for _, t in core.take_events()]


@pytest.mark.parametrize(
    ("enable", "armed", "mode"), [(1, True, Mode.AUTO), (2, False, Mode.AUTO), (3, True, Mode.POSHOLD)]
)
def test_the_loss_is_declared_at_the_timeout_acted_on_and_repeated(enable, armed, mode):
    core, fs, p = in_auto(), GcsFailsafe(), GcsFailsafeParams(enable=enable, timeout_s=5.0)
    fs.heard(heartbeat(), 100.0, GCS, core)
    fs.check(104.9, core, p)
    assert not fs.lost and texts(core) == []
    fs.check(105.1, core, p)
    assert fs.lost and core.armed == armed and core.mode == mode
    said = texts(core)
    assert said[-1].startswith("GCS failsafe: no heartbeat 5 s")
    fs.check(134.0, core, p)
    assert texts(core) == []
    fs.check(135.2, core, p)
    assert texts(core) == ["GCS failsafe: still no heartbeat"]  # every 30 s, as ArduSub


def test_the_return_is_announced_and_restores_no_mode():
    core, fs, p = in_auto(), GcsFailsafe(), GcsFailsafeParams(enable=3)
    fs.heard(heartbeat(), 0.0, GCS, core)
    fs.check(6.0, core, p)
    assert core.mode == Mode.POSHOLD
    texts(core)
    fs.heard(heartbeat(250), 7.0, GCS, core)
    assert not fs.lost and texts(core) == ["GCS failsafe cleared"]
    fs.check(7.5, core, p)
    assert core.mode == Mode.POSHOLD and core.armed  # no automatic return to AUTO


def test_only_a_ground_stations_heartbeat_counts():
    core, fs, p = in_auto(), GcsFailsafe(), GcsFailsafeParams(enable=2)
    fs.heard(heartbeat(), 0.0, GCS, core)
    for t in range(1, 7):
        fs.heard(heartbeat(213), float(t), GCS, core)  # another system's heartbeat
        fs.heard(mavlink.MAVLink_statustext_message(6, b"hi"), float(t), GCS, core)
    fs.check(6.0, core, p)
    assert fs.lost and not core.armed


def test_with_an_action_configured_arming_waits_for_the_ground_station():
    fs = GcsFailsafe()
    core = VehicleCore(CoreParams(), [(200.0, 0.0)])
    assert fs.arming_block(GcsFailsafeParams(enable=1)) is None  # warn only: as before
    result, text = fs.arming_block(GcsFailsafeParams(enable=2))
    assert result == mavlink.MAV_RESULT_DENIED and "no ground station" in text
    fs.heard(heartbeat(), 0.0, GCS, core)
    assert fs.arming_block(GcsFailsafeParams(enable=2)) is None
    fs.check(10.0, core, GcsFailsafeParams(enable=2))
    lost = (mavlink.MAV_RESULT_DENIED, "Arm: ground station lost")
    assert fs.arming_block(GcsFailsafeParams(enable=3)) == lost


def test_off_never_declares_and_a_station_never_heard_is_not_lost():
    core, fs = in_auto(), GcsFailsafe()
    fs.check(1000.0, core, GcsFailsafeParams(enable=2))
    assert not fs.lost and core.armed  # never heard: nothing to lose (arming is where it is refused)
    fs.heard(heartbeat(), 0.0, GCS, core)
    fs.check(math.inf, core, GcsFailsafeParams(enable=0))
    assert not fs.lost and core.armed


def test_the_parameters_have_ardusubs_names_and_are_checked_on_every_path():
    names = {p.name for p in PARAMS}
    assert {"FS_GCS_ENABLE", "FS_GCS_TIMEOUT"} <= names
    with pytest.raises(ValueError, match="surface"):
        GcsFailsafeParams(enable=4).validate()
    with pytest.raises(ValueError, match="timeout_s"):
        GcsFailsafeParams(timeout_s=0.5).validate()
    assert AutopilotConfig().gcs_failsafe == GcsFailsafeParams(enable=1, timeout_s=5.0)
