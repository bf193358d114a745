"""The sonar stopped and restarted under the in-process autopilot (issue 28's sonar loss, SAFETY-CASES
D1 and D2 with the default parameters): declared 2 s after the last echo, the speed setpoint to 0,
the contacts coasting with growing uncertainty and then dropped by 5 s, the return said and the speed
given back; and beams given up are not taken as sea seen empty."""

from __future__ import annotations

import time
from dataclasses import replace

from autopilot.avoidance.params import AvoidanceParams
from autopilot.config import AutopilotConfig
from autopilot.modes import Mode
from autopilot.sonar_failsafe import SonarFailsafeParams
from sitl.scenario import Scenario, packaged_scenario
from ukwial.demo import InProcessLoop

from .test_can_errors import _heard


def _p1(failsafe: SonarFailsafeParams, tmp_path) -> InProcessLoop:
    # Avoidance off: this is about what the vehicle knows and does when the sonar goes, not a pass.
    config = replace(AutopilotConfig(avoidance=AvoidanceParams(enabled=False)), sonar_failsafe=failsafe)
    loop = InProcessLoop(Scenario.load(packaged_scenario("p1")), config, state_dir=tmp_path)
    loop.start_auto()
    loop.run_until(110.0)
    assert loop.app.contacts, "the contact is confirmed before the sonar goes"
    return loop


def test_a_stopped_sonar_stops_the_vehicle_on_the_track_drops_the_contacts_and_its_return_is_said(tmp_path):
    loop = _p1(SonarFailsafeParams(), tmp_path)
    heard = _heard(loop)
    core, sonar = loop.app.core, loop.runner.sonar
    try:
        port = sonar.port
        sigma0 = core.contacts[0].sigma["distance_m"]
        last_echo = loop.app.sonar_front.client.answered_s
        sonar.close()  # the sonar stops answering; the autopilot's requests go unanswered
        loop.run_until(last_echo + 1.9)
        assert not loop.app.sonar_fs.lost
        # Coasting: still a contact, its uncertainty growing.
        assert core.contacts and core.contacts[0].sigma["distance_m"] > sigma0
        loop.run_until(last_echo + 3.0)  # "within 1 s of the timeout"
        texts = [t for _, t in heard]
        assert "Sonar lost: no echo 2 s, stopping (0.0 m/s)" in texts, texts
        assert core.cruise_speed_mps == 0.0 and core.mode == Mode.AUTO and core.contacts
        assert all(t.misses == 0 for t in loop.app.tracker.tracks if t.confirmed)
        loop.run_until(last_echo + 5.1)
        texts = [t for _, t in heard]
        assert texts.count("Sonar silent 5 s: contacts dropped") == 1, texts
        assert not loop.app.tracker.tracks and not core.contacts
        loop.run_until(last_echo + 8.0)
        u = loop.truth[-1]["own"]["u_mps"]
        assert abs(core.controller.u_ref) < 0.05 and u < 0.3, (core.controller.u_ref, u)
        sonar.spec = replace(sonar.spec, port=port)
        sonar.open()
        # The request outstanding is asked again after its 1 s of wall time, which lockstep outruns.
        end = time.monotonic() + 5.0
        while "Sonar back: speed 1.0 m/s again" not in [t for _, t in heard]:
            assert time.monotonic() < end, [t for _, t in heard]
            loop.tick()
        assert core.cruise_speed_mps == 1.0 and core.mode == Mode.AUTO and core.armed
    finally:
        loop.close()


def test_sweeps_whose_beams_were_given_up_count_no_misses(tmp_path):
    loop = _p1(SonarFailsafeParams(enable=0), tmp_path)
    client = loop.app.sonar_front.client
    try:
        # Beams given up at once: the sweeps end in moments, every beam lost.
        client.profile = replace(client.profile, request_timeout_s=0.0)
        client.request_retries = 0
        loop.runner.sonar.close()
        swept = loop.app.sonar_front.swept
        end = time.monotonic() + 10.0
        while loop.app.sonar_front.swept < swept + 4 and time.monotonic() < end:
            loop.tick()
        assert loop.app.sonar_front.swept >= swept + 4
        assert loop.app.contacts and all(t.misses == 0 for t in loop.app.tracker.tracks if t.confirmed)
        assert loop.app.rejected.get("sweep_unanswered", 0) >= 3  # the one under way was half answered
    finally:
        loop.close()


def test_the_scenarios_sonar_outage_closes_and_reopens_the_sitls_sonar_on_its_port(tmp_path):
    """The fault the vcan0 test injects from the scenario (the SITL a process of its own there)."""
    scenario = Scenario.load(packaged_scenario("p1"))
    sonar_spec = replace(scenario.sensors.sonar, off_at_s=20.0, off_for_s=5.0)
    scenario = replace(scenario, sensors=replace(scenario.sensors, sonar=sonar_spec))
    loop = InProcessLoop(scenario, AutopilotConfig(), state_dir=tmp_path)
    heard = _heard(loop)
    try:
        port = loop.runner.sonar.port
        loop.start_auto()
        loop.run_until(19.9)
        assert loop.runner.sonar.is_open
        loop.run_until(20.1)
        assert not loop.runner.sonar.is_open
        loop.run_until(24.9)
        texts = [t for _, t in heard]
        assert "Sonar lost: no echo 2 s, stopping (0.0 m/s)" in texts, texts
        loop.run_until(25.1)
        assert loop.runner.sonar.is_open and loop.runner.sonar.port == port
        end = time.monotonic() + 5.0
        while "Sonar back: speed 1.0 m/s again" not in [t for _, t in heard]:
            assert time.monotonic() < end, [t for _, t in heard]
            loop.tick()
    finally:
        loop.close()
