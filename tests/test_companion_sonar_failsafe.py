"""The companion's sonar-loss failsafe: declared as the autopilot's, acted on by asking the FC for a
mode (POSHOLD), the mission resumed at its item on the sonar's return for action 2, not for 3."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.companion.sonar_failsafe import CompanionSonarFailsafe
from autopilot.companion.takeover import Stage, Takeover
from autopilot.modes import Mode
from autopilot.sonar_failsafe import SonarFailsafeParams
from autopilot.vehicle import CoreParams, VehicleCore
from tests.test_companion import SP, TURN, ack, view


def setup(mode=Mode.AUTO, armed=True):
    v = view(mode, armed)
    v.current_seq = 4
    t = Takeover(setpoint_period_s=0.1)
    return v, t, CompanionSonarFailsafe(view=v, takeover=t), VehicleCore(CoreParams(), [])


def modes(msgs):
    return [int(m.param2) for m in msgs if m.get_type() == "COMMAND_LONG"]


def texts(shadow):
    return [t for _, t in shadow.take_events()]


def test_action_2_holds_the_fc_and_resumes_its_mission_at_the_item_on_return():
    v, _t, fs, shadow = setup()
    p = SonarFailsafeParams(enable=2, timeout_s=2.0, coast_s=5.0)
    assert not fs.check(10.0, 10.0, shadow, p) and fs.take_outbox() == []
    assert not fs.check(12.0, 10.0, shadow, p) and fs.take_outbox() == []  # not yet: 2 s exactly
    assert not fs.check(12.1, 10.0, shadow, p)
    assert modes(fs.take_outbox()) == [Mode.POSHOLD]
    assert texts(shadow) == ["Sonar lost: no echo 2 s, FC to POSHOLD"]
    assert fs.check(15.0, 10.0, shadow, p)  # the coast: contacts to be dropped, once
    assert not fs.check(15.1, 10.0, shadow, p)
    v.mode = Mode.POSHOLD  # the FC's heartbeat
    fs.check(16.0, 15.9, shadow, p)
    out = fs.take_outbox()
    assert [m.get_type() for m in out] == ["MISSION_SET_CURRENT", "COMMAND_LONG"]
    assert out[0].seq == 4 and modes(out) == [Mode.AUTO]
    assert texts(shadow)[-1] == "Sonar back: FC to AUTO at item 4"


def test_action_3_holds_and_stays_holding():
    v, _t, fs, shadow = setup()
    p = SonarFailsafeParams(enable=3, timeout_s=2.0)
    fs.check(0.0, 0.0, shadow, p)
    fs.check(2.5, 0.0, shadow, p)
    assert modes(fs.take_outbox()) == [Mode.POSHOLD]
    v.mode = Mode.POSHOLD
    fs.check(3.0, 2.9, shadow, p)
    assert fs.take_outbox() == [] and texts(shadow)[-1] == "Sonar back"


def test_the_operators_mode_meanwhile_stands():
    v, _t, fs, shadow = setup()
    p = SonarFailsafeParams(enable=2, timeout_s=2.0)
    fs.check(0.0, 0.0, shadow, p)
    fs.check(2.5, 0.0, shadow, p)
    fs.take_outbox()
    v.mode = Mode.MANUAL  # the pilot took it
    fs.check(3.0, 2.9, shadow, p)
    assert fs.take_outbox() == []


def test_warn_only_or_not_flying_a_mission_sends_nothing():
    for p, (mode, armed) in (
        (SonarFailsafeParams(enable=1), (Mode.AUTO, True)),
        (SonarFailsafeParams(enable=2), (Mode.MANUAL, True)),
        (SonarFailsafeParams(enable=3), (Mode.AUTO, False)),
    ):
        _v, _t, fs, shadow = setup(mode, armed)
        fs.check(0.0, 0.0, shadow, p)
        fs.check(p.timeout_s + 0.5, 0.0, shadow, p)
        assert fs.take_outbox() == [] and fs.lost
        assert texts(shadow) == [f"Sonar lost: no echo {p.timeout_s:.0f} s, warning only"]


def test_a_takeover_under_way_is_suspended_not_stood_down():
    v, t, fs, shadow = setup()
    t.step(0.0, v, TURN, SP, 2, True)
    t.on_ack(ack(), v)
    assert t.stage == Stage.AVOIDING and v.mode == Mode.GUIDED
    p = SonarFailsafeParams(enable=2, timeout_s=2.0)
    fs.check(0.0, 0.0, shadow, p)
    fs.check(2.5, 0.0, shadow, p)
    assert modes(fs.take_outbox()) == [Mode.POSHOLD]
    assert t.stage == Stage.WATCHING and not t.stand_down
    t.on_ack(ack(), v)  # the FC accepts POSHOLD: not taken for the takeover's own GUIDED
    assert v.mode == Mode.GUIDED  # unchanged until the FC's heartbeat says POSHOLD
    v.mode = Mode.POSHOLD
    assert t.step(2.6, v, TURN, SP, 2, True) == []  # no setpoint, no GUIDED request from POSHOLD
    assert not t.stand_down
    assert mavlink.MAV_SEVERITY_WARNING in {s for s, _ in t.events}
