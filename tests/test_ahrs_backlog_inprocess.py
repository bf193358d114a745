"""A backlog of AHRS samples (a pass that ran late) on the in-process loop: each sample is predicted
through, and one control cycle runs, on the newest."""

from __future__ import annotations

import pytest

from autopilot.config import AutopilotConfig
from autopilot.modes import Mode
from sitl.scenario import Scenario, SimSpec, TrackSpec
from ukwial.demo import InProcessLoop


def test_samples_queued_behind_a_late_pass_get_one_cycle_on_the_newest(tmp_path):
    scenario = Scenario(
        name="backlog", track=TrackSpec(points=[[45.0, 0.0]]), sim=SimSpec(duration_s=60, seed=3)
    )
    loop = InProcessLoop(scenario, AutopilotConfig(), state_dir=tmp_path)
    try:
        loop.start_auto()
        loop.run_until(5.0)
        assert loop.app.core.mode == Mode.AUTO
        app, r = loop.app, loop.runner
        cycles, superseded = app.cycles, app.ahrs_superseded
        stamps = []
        for _ in range(4):  # four AHRS frames on the bus before the autopilot's next pass
            r.publish()
            stamps.append(r.sim.t_s)
            r.sim.advance()
            r.ticks += 1
        app.spin_once(timeout_s=0.0)
        assert app.cycles == cycles + 1
        assert app.ahrs_superseded == superseded + 3
        assert app.last_cycle is not None and app.last_cycle.stamp_s == pytest.approx(stamps[-1], abs=1e-6)
        # The SITL then gets one command, for the newest state, and the mission flies on.
        loop.run_until(20.0)
        assert app.core.mode == Mode.AUTO and app.ahrs_superseded == superseded + 3
    finally:
        loop.close()
