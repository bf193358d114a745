"""Avoidance as a course constraint: closed-form cases, and P1 end to end in one process."""

import math

import numpy as np
import pytest

from autopilot.avoidance.forbidden import admissible
from autopilot.avoidance.geometry import Encounter, cpa
from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.types import Threat
from drivers import strict_json
from ukwial.demo import run_demo

HORIZON_S = AvoidanceParams().horizon_s


def _nearest(ok, side: int) -> int:
    """The admissible course nearest the centre (the desired one) on one side."""
    centre = len(ok) // 2
    return next(centre + side * k for k in range(1, centre) if ok[centre + side * k])


def test_static_object_dead_ahead_needs_the_tangent_course():
    e = Encounter(150.0, 0.0, 0.0, 0.0)
    step = math.radians(0.01)
    courses = np.arange(-math.pi, math.pi, step)
    ok, _, forbidding = admissible(courses, 1.0, [Threat(e, 25.0, 1)], HORIZON_S)
    assert forbidding == [1]
    for side in (1, -1):
        c = float(courses[_nearest(ok, side)])
        assert abs(c) == pytest.approx(math.asin(25.0 / 150.0), abs=2 * step)
        assert cpa(e, 1.0, c)[0] >= 25.0 - 1e-6


def test_p1_passes_astern_by_turning_to_starboard():
    e = Encounter(200.0, math.radians(45.0), 1.0, math.radians(270.0))
    courses = np.arange(-math.pi, math.pi, math.radians(0.25))
    ok, astern, _ = admissible(courses, 1.0, [Threat(e, 25.0, 1)], HORIZON_S)
    starboard, port = _nearest(ok, 1), _nearest(ok, -1)
    assert astern[starboard] and not astern[port]  # to port crosses ahead of the contact's bow
    assert cpa(e, 1.0, float(courses[starboard]))[0] >= 25.0 - 1e-6


def test_no_threat_leaves_the_course_alone():
    e = Encounter(200.0, math.radians(90.0), 0.5, math.radians(90.0))  # abeam, opening
    courses = 0.3 + np.arange(-math.pi, math.pi, 0.01)
    ok, _, forbidding = admissible(courses, 1.0, [Threat(e, 25.0, 1)], HORIZON_S)
    assert ok[len(courses) // 2] and forbidding == []  # only chasing it to the east comes inside D_b


def test_surrounded_means_no_admissible_course():
    threats = [
        Threat(Encounter(30.0, math.radians(a), 1.5, math.radians(a + 180)), 25.0, i)
        for i, a in enumerate(range(0, 360, 20))
    ]
    ok, _, _ = admissible(np.arange(-math.pi, math.pi, 0.01), 1.0, threats, HORIZON_S)
    assert not ok.any()


def test_demo_p1_end_to_end_cpa_at_least_d_b_back_on_the_track_and_figures(tmp_path):
    """``ukwial demo``: SITL, sonar, tracker, avoidance and controller in one process (P1)."""
    summary = run_demo(None, tmp_path)
    assert summary["scenario"] == "p1"
    (contact,) = summary["contacts"]
    assert contact["d_b_m"] == 25.0 and contact["cpa_m"] >= 25.0
    assert summary["turn_points_reached"] == [1]  # the return runs to the end of the track
    assert summary["time_loss_s"] is not None and 0 < summary["time_loss_s"] < 60
    assert summary["t_p_s"] is not None and summary["heading_change_deg"] > 10
    assert summary["predicted"]["cpa_m"]
    for name in ("encounter_trajectories", "encounter_distance", "encounter_bearing", "encounter_control"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    # Strict JSON: the one-leg track has no cross-track figure after leg 1, which is null, not NaN.
    saved = strict_json.loads((tmp_path / "summary.json").read_text())
    assert saved["contacts"] == summary["contacts"] and saved["cross_track_rms_m"] is None
    lines = (tmp_path / "truth.jsonl").read_text().splitlines()
    last = [strict_json.loads(line) for line in lines][-1]
    assert abs(last["own"]["east_m"]) < 2.0  # on the preset track (east = 0) at its end
