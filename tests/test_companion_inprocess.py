"""``ukwial companion`` beside ``ukwial autopilot`` standing in for ArduSub, in one process: the SITL
and the FC on python-can's virtual bus in lockstep, the companion on real MAVLink over loopback UDP
and the SITL's Ping360-protocol sonar. The FC's own avoidance is off; only the companion avoids."""

from __future__ import annotations

import dataclasses
import math
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.avoidance.params import AvoidanceParams
from autopilot.commands import command_long
from autopilot.companion.app import CompanionApp
from autopilot.companion.takeover import Stage
from autopilot.config import AutopilotConfig, CompanionSection, MavlinkSection, SonarSection
from autopilot.modes import Mode
from sitl.scenario import Scenario, TrackSpec, packaged_scenario
from ukwial.demo import InProcessLoop
from ukwial.runtime import build_companion
from ukwial.stack import free_port

D_B = 25.0
TRACK = ((250.0, 0.0), (280.0, 0.0), (280.0, 20.0))  # a 3-item mission: the encounter is on leg 1


def _distance(s) -> float:
    own, c = s["own"], s["contacts"][0]
    return math.hypot(c["north_m"] - own["north_m"], c["east_m"] - own["east_m"])


def _pair(tmp_path) -> tuple[InProcessLoop, CompanionApp]:
    """The FC (its avoidance and sonar off, 1:196 trusted) and the companion on the SITL's sonar."""
    scenario = Scenario.load(packaged_scenario("p1"))
    scenario = dataclasses.replace(scenario, track=TrackSpec(points=list(TRACK)))
    port = free_port()
    fc_config = AutopilotConfig(
        avoidance=AvoidanceParams(enabled=False),
        sonar=SonarSection(enabled=False),
        mavlink=MavlinkSection(trusted=["1:196"]),
    )
    loop = InProcessLoop(scenario, fc_config, mavlink=[f"udpin:127.0.0.1:{port}"])
    sonar = f"127.0.0.1:{loop.runner.sonar.port}"
    config = AutopilotConfig(
        companion=CompanionSection(fc=f"udpout:127.0.0.1:{port}"),
        sonar=dataclasses.replace(SonarSection(), address=sonar),
        avoidance=AvoidanceParams(safe_distance_m=D_B, background_planning=False),
    )
    companion = build_companion(config, state_dir=tmp_path)
    # One clock for the whole loop, the simulation's: the FC's telemetry streams and the companion.
    loop.app.stream_clock = companion.clock = lambda: loop.runner.sim.t_s
    return loop, companion


def _until_avoiding(loop: InProcessLoop, companion: CompanionApp, settle_s: float = 5.0) -> float:
    """Fly AUTO until the companion has flown the FC in GUIDED for ``settle_s``; the time it took over."""
    loop.start_auto()
    took = None
    while loop.runner.sim.t_s < 200.0:
        loop.tick()
        companion.spin_once(idle_s=0.0)
        if took is None and companion.takeover.stage == Stage.AVOIDING:
            took = loop.runner.sim.t_s
        if took is not None and loop.runner.sim.t_s > took + settle_s:
            return took
    raise AssertionError(f"no takeover: {companion.takeover.stage}, FC {loop.app.core.mode.name}")


def test_companion_takes_over_in_guided_keeps_d_b_and_resumes_the_mission_at_its_item(tmp_path):
    loop, companion = _pair(tmp_path)
    modes: list[tuple[float, Mode, int]] = []
    stages: list[tuple[float, Stage]] = []
    try:
        loop.start_auto()
        while loop.runner.sim.t_s < 420.0:
            loop.tick()
            companion.spin_once(idle_s=0.0)
            t, fc = loop.runner.sim.t_s, loop.app.core
            if not modes or modes[-1][1] != fc.mode:
                modes.append((t, fc.mode, loop.app.missions.current_seq))
            if not stages or stages[-1][1] != companion.takeover.stage:
                stages.append((t, companion.takeover.stage))
            if loop.app.core.guidance is not None and loop.app.core.guidance.complete:
                break
    finally:
        companion.close()
        loop.close()
    print("FC modes:", [(round(t, 1), m.name, seq) for t, m, seq in modes])
    print("companion:", [(round(t, 1), s.value) for t, s in stages])
    cpa = min(_distance(s) for s in loop.truth)
    print(f"CPA {cpa:.1f} m, setpoints {companion.takeover.setpoints_sent}, FC rejected {dict(fc.rejected)}")
    # It learnt the mission from the FC and took over in GUIDED for the manoeuvre, then handed back:
    # AUTO again at item 1, the item active when it took over, and the FC flew the rest of the mission.
    assert companion.waypoint_seqs == [1, 2, 3]
    names = [m for _, m, _ in modes]
    assert names[:3] == [Mode.AUTO, Mode.GUIDED, Mode.AUTO], names
    assert modes[2][2] == 1
    assert [s for _, s in stages][:4] == [Stage.WATCHING, Stage.TAKING, Stage.AVOIDING, Stage.HANDING_BACK]
    assert stages[-1][1] == Stage.WATCHING
    assert fc.reached == [0, 1, 2], fc.reached  # turn points 1-3 reached after the hand-back
    assert cpa >= D_B
    assert companion.takeover.setpoints_sent > 20
    assert fc.rejected["setpoint_not_guided"] == 0
    # The FC's time_boot_ms is the vehicle's clock (the simulation's here), so the tracker's steps are.
    assert abs(companion.view.attitude_stamp_s - loop.runner.sim.t_s) < 0.5


def test_the_operators_mode_change_mid_takeover_stops_the_setpoints_within_a_period(tmp_path):
    loop, companion = _pair(tmp_path)
    try:
        _until_avoiding(loop, companion)
        # The operator takes the vehicle: POSHOLD from the ground station, as a MAVLink command.
        ack = loop.send(command_long(mavlink.MAV_CMD_DO_SET_MODE, 1, Mode.POSHOLD, target_system=1))
        assert ack[0].result == mavlink.MAV_RESULT_ACCEPTED
        t_mode = loop.runner.sim.t_s
        stood_down = heard = None
        sent = companion.takeover.setpoints_sent
        while loop.runner.sim.t_s < t_mode + 10.0:
            loop.tick()
            beat = companion.view.heartbeat_s
            companion.spin_once(idle_s=0.0)
            if stood_down is None and companion.takeover.stage == Stage.STOOD_DOWN:
                stood_down, heard = loop.runner.sim.t_s, companion.view.heartbeat_s
                assert heard != beat or companion.view.mode == Mode.POSHOLD
                sent = companion.takeover.setpoints_sent
    finally:
        companion.close()
        loop.close()
    refused = loop.app.core.rejected["setpoint_not_guided"]
    print(
        f"mode set at {t_mode:.2f} s, HEARTBEAT with it at {heard} s, stood down at {stood_down} s, "
        f"{refused} refused"
    )
    # It learns of the change from the FC's next HEARTBEAT (1 Hz) and stops within a setpoint period
    # of it; the setpoints sent before that HEARTBEAT came are refused by the FC outside GUIDED.
    assert stood_down is not None and heard is not None and stood_down - heard <= 0.1 + 1e-6
    assert stood_down - t_mode <= 1.0 + 0.1 + 1e-6
    assert companion.takeover.setpoints_sent == sent  # not one after
    assert refused <= 11 and loop.app.core.mode == Mode.POSHOLD
    assert not companion.config.avoidance.enabled  # threats reported, not acted on, until AVD_ENABLE
    assert companion.takeover.stand_down


def test_the_companion_killed_mid_manoeuvre_leaves_the_fc_holding_on_its_setpoint_timeout(tmp_path):
    loop, companion = _pair(tmp_path)
    try:
        _until_avoiding(loop, companion)
        companion.close()  # the process is gone: no more setpoints
        t_kill = loop.runner.sim.t_s
        loop.tick()  # what was on the way arrives
        last = loop.app.core.external.stamp_s
        held = None
        while loop.runner.sim.t_s < t_kill + 12.0:
            loop.tick()
            if held is None and loop.app.core.guided_holding:
                held = loop.runner.sim.t_s
        speed = math.hypot(loop.truth[-1]["own"]["u_mps"], loop.truth[-1]["own"]["v_mps"])
    finally:
        loop.close()
    print(
        f"killed at {t_kill:.1f} s, last setpoint {last:.2f} s, FC holding at {held} s, speed {speed:.2f} m/s"
    )
    # ArduSub's 3 s GUIDED velocity timeout after the last setpoint, then position hold, still GUIDED.
    assert held is not None and 3.0 <= held - last <= 3.1
    assert loop.app.core.mode == Mode.GUIDED and speed < 0.2


def test_a_lost_sonar_holds_the_fc_in_poshold_and_its_return_resumes_the_mission(tmp_path):
    """The companion's sonar-loss failsafe (FS_SONAR_ENABLE 2) against the FC over MAVLink: the SITL's
    sonar stops answering, the FC is asked for POSHOLD; it answers again, AUTO at the item it flew."""
    loop, companion = _pair(tmp_path)
    said: list[str] = []
    send = companion.router.send

    def record(msg, to=None):
        if msg.get_type() == "STATUSTEXT":
            said.append(msg.text.decode() if isinstance(msg.text, bytes) else msg.text)
        send(msg, to)

    companion.router.send = record
    sonar, client = loop.runner.sonar, companion.sonar
    try:
        loop.start_auto()
        while loop.runner.sim.t_s < 30.0:
            loop.tick()
            companion.spin_once(idle_s=0.0)
        assert client is not None and client.answered_s is not None and loop.app.core.mode == Mode.AUTO
        seq = loop.app.missions.current_seq
        last = client.answered_s
        sonar.close()
        held = None
        while loop.runner.sim.t_s < last + 5.0:
            loop.tick()
            companion.spin_once(idle_s=0.0)
            if held is None and loop.app.core.mode == Mode.POSHOLD:
                held = loop.runner.sim.t_s
        assert held is not None and 2.0 < held - last <= 3.0, (held, last)
        assert "Sonar lost: no echo 2 s, FC to POSHOLD" in said, said
        sonar.open()
        # The request outstanding is asked again after its 1 s of wall time, which lockstep outruns.
        end = time.monotonic() + 10.0
        while loop.app.core.mode != Mode.AUTO:
            assert time.monotonic() < end, said
            loop.tick()
            companion.spin_once(idle_s=0.0)
        assert loop.app.missions.current_seq == seq and loop.app.core.armed
        assert f"Sonar back: FC to AUTO at item {seq}" in said, said
        assert companion.takeover.stage == Stage.WATCHING and not companion.takeover.stand_down
        assert companion.config.avoidance.enabled and companion.faults == 0
    finally:
        companion.close()
        loop.close()
