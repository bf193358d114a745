"""Sensor clock faults on the in-process loop (SITL and autopilot on python-can's virtual bus): an AHRS
node reboot mid-mission and a DVL report stamped 600 s ahead. Around the fault the loop is paced at
the wall clock's speed, since the AHRS timeout runs on it."""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.config import AutopilotConfig
from autopilot.modes import Mode
from sitl.scenario import AhrsSpec, DvlSpec, Scenario, SensorsSpec, SimSpec, TrackSpec
from ukwial.demo import InProcessLoop

RESET_S = 20.0


def _loop(tmp_path, sensors: SensorsSpec) -> InProcessLoop:
    scenario = Scenario(
        name="clock-faults",
        track=TrackSpec(points=[[45.0, 0.0]]),
        sim=SimSpec(duration_s=300, seed=5),
        sensors=sensors,
    )
    loop = InProcessLoop(scenario, AutopilotConfig(), state_dir=tmp_path)
    loop.start_auto()
    return loop


def _paced(loop: InProcessLoop, until_s: float, each) -> None:
    """Tick no faster than the wall clock, calling ``each(t)`` after every tick."""
    wall0, sim0 = time.monotonic(), loop.runner.sim.t_s
    while loop.runner.sim.t_s < until_s:
        loop.tick()
        each(loop.runner.sim.t_s)
        ahead = (loop.runner.sim.t_s - sim0) - (time.monotonic() - wall0)
        if ahead > 0:
            time.sleep(ahead)


def test_an_ahrs_reboot_stops_the_thrusters_within_half_a_second_and_the_mission_goes_on(tmp_path):
    loop = _loop(tmp_path, SensorsSpec(ahrs=AhrsSpec(clock_reset_at_s=RESET_S)))
    try:
        loop.run_until(RESET_S - 0.1)
        assert loop.app.core.mode == Mode.AUTO
        events: list[tuple[int, str]] = []
        announce = loop.app.core.announce

        def heard(text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
            events.append((severity, text))
            announce(text, severity)

        loop.app.core.announce = heard  # what goes out as STATUSTEXT
        thrust, ahrs_health = [], []

        def sample(t: float) -> None:
            thrust.append((t, max(abs(e.command) for e in loop.runner.sim.escs)))
            ahrs_health.append((t, loop.app._health().ahrs))

        _paced(loop, RESET_S + 2.0, sample)
        texts = [text for _, text in events]
        print("events:", events, "rejected:", loop.app.navigator.rejected)
        # Lost within the AHRS timeout (0.5 s), its thrust stopped and its health bit cleared...
        assert (mavlink.MAV_SEVERITY_CRITICAL, "AHRS lost: thrusters stopped") in events
        still = [t for t, c in thrust if t > RESET_S and c == 0]
        assert still and still[0] <= RESET_S + 0.6, thrust[:60]
        assert any(not ok for t, ok in ahrs_health if t > RESET_S)
        # ...then the new clock taken a second on, said, and flown on.
        assert texts.index("AHRS clock reset: navigation re-synced") < texts.index("AHRS back")
        assert loop.app.navigator.rejected["ahrs_resynced"] == 1
        assert ahrs_health[-1][1] and thrust[-1][1] > 0
        assert loop.app.navigator.stamp_s == pytest.approx(RESET_S + 2.0, abs=0.1)  # its time went on
        loop.run_until(120.0)
        assert "Track complete: holding" in [text for _, text in events]
    finally:
        loop.close()


def test_a_dvl_report_stamped_600_s_ahead_is_dropped_and_changes_nothing(tmp_path):
    loop = _loop(tmp_path, SensorsSpec(dvl=DvlSpec(future_stamp_at_s=RESET_S)))
    try:
        loop.run_until(RESET_S + 5.0)
        assert loop.app.navigator.rejected.get("dvl_ahead") == 1
        own = loop.app.navigator.solution()
        assert own is not None and own.healthy and loop.app.core.mode == Mode.AUTO
        assert loop.app.navigator.last_dvl_s <= own.stamp_s  # the future stamp did not stick
    finally:
        loop.close()
