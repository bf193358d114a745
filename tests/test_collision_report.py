"""COLLISION graded as ArduPilot's AP_Avoidance grades it: HIGH for what the vehicle avoids or whose
CPA is inside its safe circle, LOW for what is only inside the alert distance."""

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.types import Command, Phase
from autopilot.telemetry import collisions
from estimation.contacts import ContactEstimate

HIGH, LOW = mavlink.MAV_COLLISION_THREAT_LEVEL_HIGH, mavlink.MAV_COLLISION_THREAT_LEVEL_LOW
MOVE, REPORT = mavlink.MAV_COLLISION_ACTION_MOVE_HORIZONTALLY, mavlink.MAV_COLLISION_ACTION_REPORT


def contact(track_id: int, cpa_m: float, sigma_cpa_m: float = 0.0, tcpa_s: float = 60.0) -> ContactEstimate:
    sigma = {"cpa_m": sigma_cpa_m}
    return ContactEstimate(track_id, 0.0, 80.0, 0.0, 1.0, 0.0, -1.0, 0.0, cpa_m, tcpa_s, sigma, 1.0)


def report(contacts, phase=None, threats=(), d_b=25.0, alert=50.0):
    cmd = None if phase is None else Command(1.0, 0.0, None, phase, threats)
    params = AvoidanceParams(safe_distance_m=d_b, sigma_k=2.0)
    return {m.id - 970_000_000: (m.threat_level, m.action) for m in collisions(contacts, cmd, params, alert)}


def test_graded_by_the_safe_circle_and_the_alert_distance():
    got = report([contact(1, 60.0), contact(2, 40.0), contact(3, 20.0), contact(4, 10.0, tcpa_s=0.0)])
    # 60 m is outside the alert distance, 40 m inside it but outside D_b, 20 m inside D_b, and a
    # contact already past (TCPA 0) is no threat whatever its CPA.
    assert got == {2: (LOW, REPORT), 3: (HIGH, REPORT)}


def test_the_safe_circle_is_inflated_by_the_cpa_sigma_as_avoidance_inflates_it():
    # A young track: CPA 40 m with sigma 10 m is inside 25 + 2 x 10 = 45 m; the same CPA known to
    # 1 m is not. Past the alert distance too when D_b is larger than it.
    got = report([contact(1, 40.0, 10.0), contact(2, 40.0, 1.0)])
    assert got == {1: (HIGH, REPORT), 2: (LOW, REPORT)}
    assert report([contact(1, 65.0, 5.0)], d_b=60.0) == {1: (HIGH, REPORT)}


def test_a_contact_being_avoided_is_high_with_the_action_taken_whatever_its_cpa_now():
    # Once the turn is under way the CPA on the new course opens past the alert distance.
    for phase in (Phase.TURN, Phase.CLOSING):
        got = report([contact(7, 80.0), contact(8, 80.0)], phase, threats=(7,))
        assert got == {7: (HIGH, MOVE)}
    # Passed: the return to the track is not for any contact.
    assert report([contact(7, 80.0)], Phase.RETURN, threats=(7,)) == {}
