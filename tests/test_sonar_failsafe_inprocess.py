"""The sonar stopped and restarted under the in-process autopilot (issue 28's sonar loss): declared
after FS_SONAR_TIMEOUT, the track slowed, the contacts coasting with growing uncertainty and then
dropped after FS_SONAR_COAST, the return said; and beams given up are not taken as sea seen empty."""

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


def _run_wall(loop: InProcessLoop, wall_s: float) -> None:
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        loop.tick()


def _p1(failsafe: SonarFailsafeParams, tmp_path) -> InProcessLoop:
    # Avoidance off: this is about what the vehicle knows and does when the sonar goes, not a pass.
    config = replace(AutopilotConfig(avoidance=AvoidanceParams(enabled=False)), sonar_failsafe=failsafe)
    loop = InProcessLoop(Scenario.load(packaged_scenario("p1")), config, state_dir=tmp_path)
    loop.start_auto()
    loop.run_until(110.0)
    assert loop.app.contacts, "the contact is confirmed before the sonar goes"
    return loop


def test_a_stopped_sonar_slows_the_track_coasts_then_drops_the_contacts_and_its_return_is_said(tmp_path):
    loop = _p1(SonarFailsafeParams(enable=2, timeout_s=1.0, coast_s=3.0), tmp_path)
    heard = _heard(loop)
    core, sonar = loop.app.core, loop.runner.sonar
    try:
        port = sonar.port
        sigma0 = core.contacts[0].sigma["distance_m"]
        sonar.close()  # the sonar stops answering; the autopilot's requests go unanswered
        _run_wall(loop, 1.6)
        texts = [t for _, t in heard]
        assert "Sonar lost: no echo 1 s, slowing to 0.3 m/s" in texts, texts
        assert core.cruise_speed_mps == 0.3 and core.mode == Mode.AUTO
        # Coasting: still a contact, its uncertainty growing, no miss counted for beams never answered.
        assert core.contacts and core.contacts[0].sigma["distance_m"] > sigma0
        assert all(t.misses == 0 for t in loop.app.tracker.tracks if t.confirmed)
        _run_wall(loop, 2.0)
        texts = [t for _, t in heard]
        assert texts.count("Sonar silent 3 s: contacts dropped") == 1, texts
        assert not loop.app.tracker.tracks and not core.contacts
        sonar.spec = replace(sonar.spec, port=port)
        sonar.open()
        _run_wall(loop, 1.0)
        assert "Sonar back" in [t for _, t in heard]
        assert core.cruise_speed_mps == 0.3 and core.mode == Mode.AUTO and core.armed  # nothing restored
        assert loop.app.sonar_front.client.answered_s is not None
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
