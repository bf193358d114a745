"""The pilot-input failsafe, as ArduSub's FS_PILOT_INPUT: the loss said once and acted on while armed,
never before a first MANUAL_CONTROL, and its return said; the PARAM and the TOML share one check."""

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import AutopilotConfig
from autopilot.modes import Mode
from autopilot.params import PARAMS
from autopilot.pilot_failsafe import PilotFailsafe, PilotFailsafeParams
from autopilot.vehicle import CoreParams, VehicleCore
from drivers.errors import ConfigError
from estimation.navigation import OwnShip


def own(t: float) -> OwnShip:
    return OwnShip(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1, True)


def stick(core: VehicleCore, t: float) -> None:
    core.handle(mavlink.MAVLink_manual_control_message(1, 500, 0, 500, 0, 0), t)


def armed_core() -> VehicleCore:
    core = VehicleCore(CoreParams())
    core.step(own(0.0), 0.0)
    core.set_mode(Mode.STABILIZE)
    assert core.arm(True, force=True)[0] == mavlink.MAV_RESULT_ACCEPTED
    core.take_events()
    return core


def texts(core: VehicleCore) -> list[str]:
    return [t for _, t in core.take_events()]


def test_no_pilot_ever_no_failsafe():
    core, fs = armed_core(), PilotFailsafe()
    fs.check(100.0, core, PilotFailsafeParams(enable=2))
    assert core.armed and not fs.lost and not texts(core)


def test_loss_disarms_once_with_2_and_the_return_is_said():
    core, fs = armed_core(), PilotFailsafe()
    stick(core, 10.0)
    fs.check(10.9, core, PilotFailsafeParams(enable=2))
    assert core.armed and not fs.lost
    fs.check(11.1, core, PilotFailsafeParams(enable=2))  # FS_PILOT_TIMEOUT 1 s passed
    assert not core.armed and fs.lost
    assert texts(core) == ["Disarmed", "Lost manual control 1 s, disarmed"]
    fs.check(12.0, core, PilotFailsafeParams(enable=2))
    assert not [t for t in texts(core) if "Lost" in t]  # said once
    stick(core, 12.5)
    fs.check(12.6, core, PilotFailsafeParams(enable=2))
    assert not fs.lost and "Manual control back" in texts(core) and not core.armed  # no re-arm


def test_warn_only_keeps_the_vehicle_armed():
    core, fs = armed_core(), PilotFailsafe()
    stick(core, 0.0)
    fs.check(5.0, core, PilotFailsafeParams(enable=1))
    assert core.armed and fs.lost and "Lost manual control 1 s, warning only" in texts(core)


def test_fs_pilot_input_out_of_range_is_refused_by_the_toml_and_the_parameter_alike(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[pilot_failsafe]\nenable = 3\n")
    with pytest.raises(ConfigError, match=r"pilot_failsafe\.enable"):
        AutopilotConfig.load(bad)
    (spec,) = [p for p in PARAMS if p.name == "FS_PILOT_INPUT"]
    assert (spec.section, spec.key) == ("pilot_failsafe", "enable") and (spec.minimum, spec.maximum) == (0, 2)
