"""The avoidance method interface: every registered method runs behind ``Avoidance`` by its name, and
a new method is one class plus one registry line."""

import math
from dataclasses import replace

import pytest

from autopilot.avoidance.geometry import Encounter
from autopilot.avoidance.manoeuvre import Avoidance
from autopilot.avoidance.method import MethodState, threatened
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.registry import METHODS
from autopilot.avoidance.types import Command, Limits, OwnMotion, Phase, Situation, Threat, track_command
from sitl.scenario import Scenario, packaged_scenario
from ukwial.lab.encounter import run_encounter

P1 = Encounter(200.0, math.radians(45.0), 1.0, math.radians(270.0))


class QuarterTurn:
    """A trivial method: 90 deg to starboard of the track while any contact forbids it."""

    def __init__(self, params: AvoidanceParams, limits: Limits) -> None:
        self.params, self.limits = params, limits

    def new_state(self) -> MethodState:
        return MethodState()

    def step(self, s: Situation, st: MethodState) -> Command:
        forbidding = threatened(s.threats, s.desired_rad, s.cruise_mps, self.params)
        if not forbidding:
            st.set_phase(Phase.TRACK, "clear")
            return track_command(s)
        st.threats = tuple(forbidding)
        st.set_phase(Phase.CLOSING, "a quarter turn to starboard")
        return Command(s.cruise_mps, s.desired_rad + math.pi / 2, None, st.phase, st.threats)


@pytest.mark.parametrize("name", sorted(METHODS))
def test_every_registered_method_runs_by_its_name(name):
    av = Avoidance(AvoidanceParams(method=name, sigma_k=0.0))
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    cmd = av.step(0.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, [Threat(P1, 25.0, 1)])
    assert isinstance(cmd, Command)
    assert (cmd.phase == Phase.TRACK) == (name == "none")


def test_an_unknown_method_is_refused_naming_the_registered_ones():
    with pytest.raises(ValueError, match="constrained, paper"):
        AvoidanceParams(method="bogus").validate()


def test_a_sixth_method_is_one_class_and_one_registry_line(monkeypatch):
    monkeypatch.setitem(METHODS, "quarter", QuarterTurn)
    params = AvoidanceParams(method="quarter", sigma_k=0.0)
    params.validate()
    sc = Scenario.load(packaged_scenario("p5"))  # a static object dead ahead
    sc = replace(sc, sim=replace(sc.sim, duration_s=400.0))
    r = run_encounter(sc, params)
    none = run_encounter(sc, replace(params, method="none"))
    assert r.method == "quarter"
    assert 45.0 < r.heading_change_deg <= 92.0  # turned towards the quarter turn, never past it
    assert none.heading_change_deg < 3.0 and r.cpa_m > none.cpa_m + 10.0


def test_a_method_changed_in_flight_starts_from_its_own_state():
    av = Avoidance(AvoidanceParams(sigma_k=0.0))
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    av.step(0.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, [Threat(P1, 25.0, 1)])
    assert av.phase == Phase.TURN
    av.configure(AvoidanceParams(method="paper", sigma_k=0.0), av.limits)
    assert av.phase == Phase.TRACK and type(av.method).__name__ == "Paper"
    assert any(e.startswith("Avoidance turn") for e in av.events)  # announced events are kept


@pytest.mark.parametrize("name", sorted(METHODS))
def test_a_vehicle_stopped_by_a_failsafe_stands_avoidance_down(name):
    """Found by the soak: the sonar-loss failsafe set the cruise speed to 0 m/s with a manoeuvre
    under way, and the constrained method's rollout divided its time loss by it (ZeroDivisionError,
    a control fault that disarmed the vehicle every cycle). A stopped vehicle has no time loss to
    minimise: every method stands down, its manoeuvre reset, until the speed is given back."""
    av = Avoidance(AvoidanceParams(method=name, sigma_k=0.0))
    own = OwnMotion(0.0, 0.0, 0.0, 1.0, 0.0)
    threats = [Threat(P1, 25.0, 1)]
    av.step(0.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, threats)
    for t in (0.02, 0.04, 1.0):
        cmd = av.step(t, own, 0.0, 0.0, (400.0, 0.0), 0.0, threats)
        assert cmd == Command(0.0, 0.0, None, Phase.TRACK)
    assert av.phase == Phase.TRACK
    cmd = av.step(2.0, own, 0.0, 1.0, (400.0, 0.0), 0.0, threats)  # the speed back: plans again
    assert (cmd.phase == Phase.TRACK) == (name == "none")
