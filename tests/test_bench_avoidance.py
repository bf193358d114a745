"""Smoke and sanity of the avoidance evaluation: the CasADi optimum on closed-form cases, the campaign's
encounter draws and its table."""

import math

import numpy as np
import pytest

from estimation.params import TrackerParams
from sitl.contacts import ContactSpec
from ukwial.lab.campaign import Job, one, one_recorded, summarise, table
from ukwial.lab.optimal import solve
from ukwial.lab.space_sector import KINDS, draw


def _guess(bulge_east: float, length: float = 400.0):
    t = np.linspace(0.0, length, 201)
    n = t.copy()
    e = bulge_east * np.sin(math.pi * n / length)
    psi = np.arctan2(np.gradient(e), np.gradient(n))
    return t, n, e, psi


def test_optimum_without_contacts_loses_no_time():
    o = solve([], 25.0, (400.0, 0.0), 1.0, *_guess(0.0), intervals=60)
    assert o.solver_status == "Solve_Succeeded"
    assert o.time_loss_s == pytest.approx(0.0, abs=1e-3)


def test_optimum_around_a_static_object_keeps_d_b_and_turns_at_least_the_tangent():
    static = ContactSpec(1, 150.0, 0.0)
    o = solve([static], 25.0, (400.0, 0.0), 1.0, *_guess(30.0), intervals=120)
    assert o.solver_status == "Solve_Succeeded"
    assert o.cpa_m >= 25.0 - 1e-3
    assert o.heading_change_deg >= math.degrees(math.asin(25.0 / 150.0)) - 0.5
    # The detour is bounded by going round a 25 m circle: a few seconds at 1 m/s.
    assert 0.5 < o.time_loss_s < 8.0
    assert max(o.east) > 20.0  # it went round to starboard, the side of the initial guess


def test_campaign_draws_every_kind_with_visible_threatening_contacts():
    kinds = set()
    for seed in range(3 * len(KINDS)):
        kind, sc, d_b, sonar = draw(seed)
        kinds.add(kind)
        assert 15.0 <= d_b <= 35.0 and 0.8 <= sonar.p_detect <= 0.95
        assert 1 <= len(sc.contacts) <= 5
        for c in sc.contacts:
            c.validate()
        assert draw(seed)[1] == sc  # fixed seeds: the same encounter every time
    assert kinds == set(KINDS)


def test_campaign_run_and_table():
    # A crossing from starboard of the earlier campaigns' draw, tracker in the loop.
    row = one(Job(1, {1.0: 351.0}, "bow", TrackerParams(), space="sector"))
    assert row["kind"] == "crossing_starboard" and row["arrived"] and row["schedule"] == "sector"
    assert row["oracle"]["feasible"] in (True, False) and row["verdict"] in ("kept", "feasible and missed")
    s = summarise([row, {**row, "seed": 2, "cpa_over_d_b": 0.5, "collision": True}])
    assert s["runs"] == 2 and s["collisions"] == 1 and s["fraction_cpa_below_d_b"] == 0.5
    assert "| collisions (CPA below the sum of radii) | 1 (target 0) |" in table(s)


def test_a_run_that_raises_is_kept_as_a_failure_and_the_others_still_count():
    # An unknown sector steering raises in the run.
    bad = one_recorded(Job(3, {1.0: 351.0}, "sideways", TrackerParams(), space="sector"))
    assert bad["seed"] == 3 and bad["kind"] == draw(3)[0]
    assert bad["error"].startswith("ValueError") and "sideways" in bad["error"]
    # A seed the draw itself rejects is kept too, of an unknown kind (it aborted the campaign before).
    undrawn = one_recorded(Job(-1, {1.0: 351.0}, "watch", TrackerParams(), space="sector"))
    assert undrawn["kind"] == "unknown" and undrawn["error"].startswith("ValueError")
    good = {
        "seed": 1,
        "kind": "crossing_starboard",
        "cpa_over_d_b": 1.1,
        "collision": False,
        "time_loss_s": 10.0,
        "arrived": True,
    }
    s = summarise([good, bad])
    assert s["runs"] == 2 and s["errors"] == [{"seed": 3, "error": bad["error"]}]
    assert s["fraction_cpa_at_least_0_9_d_b"] == 0.5 and s["fraction_cpa_below_d_b"] == 0.5
    assert s["not_arrived"] == 1 and s["collisions"] == 0 and s["min_cpa_over_d_b"] == 1.1
    assert s["per_kind"][bad["kind"]]["errors"] == 1
    text = table(s)
    assert (
        "| runs that raised (counted as failures) | 1 |" in text and "| raised: seed 3 | ValueError" in text
    )


def test_a_campaign_runs_with_a_configs_tracker_and_says_so(tmp_path):
    from autopilot.config import AutopilotConfig
    from ukwial.lab.campaign import run_campaign

    toml = tmp_path / "tracker.toml"
    toml.write_text("[tracker]\nmanoeuvre_onset_probability = 0.002\n")
    tracker = AutopilotConfig.load(toml).tracker
    s = run_campaign(tmp_path / "out", runs=1, seed0=1, workers=1, tracker=tracker)
    assert s["tracker"]["manoeuvre_onset_probability"] == 0.002 and s["runs"] == 1
    assert "cpa_sigma_consistency" in s and "CPA sigma" in (tmp_path / "out" / "campaign.md").read_text()
