"""The fast runner's companion feed: the link model (latency, loss, pymavlink on the way) and the
companion's takeover of an FC in the loop, judged against the onboard feed on the same encounter."""

import dataclasses

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.avoidance.params import AvoidanceParams
from autopilot.modes import Mode
from sitl.scenario import Scenario, TrackSpec, packaged_scenario
from ukwial.lab import companion_feed
from ukwial.lab.companion_feed import DelayLine, LinkModel, OffBoard
from ukwial.lab.encounter import run_encounter

D_B = 25.0


def test_a_message_arrives_after_the_latency_parsed_with_its_senders_ids():
    line = DelayLine(0.1, 0.0, np.random.default_rng(0), (1, 196))
    line.send(mavlink.MAVLink_mission_set_current_message(1, 1, 2), 10.0)
    assert line.due(10.09) == []
    (got,) = line.due(10.1)
    assert got.get_type() == "MISSION_SET_CURRENT" and got.seq == 2
    assert (got.get_srcSystem(), got.get_srcComponent()) == (1, 196)


def test_the_link_loses_the_fraction_asked_for():
    line = DelayLine(0.0, 0.3, np.random.default_rng(1), (1, 1))
    for i in range(2000):
        line.send(mavlink.MAVLink_heartbeat_message(12, 3, 0, 3, 3, 3), float(i))
    assert len(line.due(1e9)) == line.sent - line.lost
    assert line.lost / line.sent == pytest.approx(0.3, abs=0.03)


def test_the_link_model_refuses_what_cannot_be():
    for bad in ({"setpoint_rate_hz": 0.0}, {"latency_s": -0.1}, {"loss": 1.0}):
        with pytest.raises(ValueError):
            LinkModel(**bad)


def _p1() -> Scenario:
    sc = Scenario.load(packaged_scenario("p1"))
    return dataclasses.replace(sc, track=TrackSpec(points=[(250.0, 0.0), (280.0, 0.0), (280.0, 20.0)]))


def test_the_companion_flies_the_fc_in_guided_round_p1_and_hands_back_to_auto(monkeypatch):
    modes: list[tuple[float, Mode]] = []
    step = OffBoard.step

    def watched(self: OffBoard, own, t):
        out = step(self, own, t)
        if not modes or modes[-1][1] != self.vehicle.mode:
            modes.append((t, self.vehicle.mode))
        return out

    monkeypatch.setattr(companion_feed.OffBoard, "step", watched)
    p = AvoidanceParams(safe_distance_m=D_B)
    r = run_encounter(_p1(), p, feed="companion", tick_hz=10.0)  # 10 Hz setpoints, 100 ms each way
    assert [m for _, m in modes] == [Mode.AUTO, Mode.GUIDED, Mode.AUTO]
    assert r.cpa_m >= D_B and r.arrival_s is not None
    onboard = run_encounter(_p1(), p, feed="tracked", tick_hz=10.0)
    assert r.t0_s == pytest.approx(onboard.t0_s, abs=0.5)  # the same echoes, the same threat, as soon


def test_without_contacts_the_companion_never_takes_over_and_the_run_is_the_onboard_one():
    sc = dataclasses.replace(_p1(), contacts=[])
    p = AvoidanceParams(safe_distance_m=D_B)
    on = run_encounter(sc, p, feed="tracked", tick_hz=10.0, keep_series=True)
    off = run_encounter(sc, p, feed="companion", tick_hz=10.0, keep_series=True)
    assert off.arrival_s == on.arrival_s and off.series["north"] == on.series["north"]


def test_an_unknown_feed_is_refused():
    with pytest.raises(ValueError, match="feed must be one of"):
        run_encounter(_p1(), AvoidanceParams(), feed="radio")


def test_with_no_latency_the_companion_decides_as_the_onboard_core_on_the_same_echoes():
    """The same seed's echoes whatever the feed: the same tracks, the same threat at the same time.
    From there the paths part by the takeover's mode round trip (a tick in GUIDED before the first
    setpoint, holding, as ArduSub's GUIDED starts): seed 3 passes at 30.9 m off board, 26.7 on."""
    p = AvoidanceParams(safe_distance_m=D_B)
    on = run_encounter(_p1(), p, feed="tracked", tick_hz=10.0, seed=3)
    off = run_encounter(_p1(), p, feed="companion", tick_hz=10.0, seed=3, link=LinkModel(latency_s=0.0))
    assert off.t0_s == on.t0_s and off.confirmed_s == on.confirmed_s
    assert min(off.cpa_m, on.cpa_m) >= D_B
