"""``ukwial bench cycle`` on a short run: it tracks what it places and reports every figure it names."""

from ukwial.lab.bench_cycle import measure, measure_plans


def test_cycle_bench_tracks_its_contacts_and_reports_percentiles():
    r = measure(3, 60.0, 3, paced=False)
    assert r["confirmed_at_end"] == 3
    for key in ("cycle_ms", "sweep_tracker_ms", "cycle_with_sweep_ms"):
        assert 0 < r[key]["p50"] <= r[key]["p99"] <= r[key]["max"], key
    assert r["cycles"] > 0


def test_the_planning_cycle_is_timed_on_encounters_that_plan():
    r = measure_plans(6, 3)
    assert r["planned"] >= 3  # collision courses: most of them make the planner manoeuvre
    assert 0 < r["p50"] <= r["max"]


def test_with_the_sweep_worker_the_cycle_hands_sweeps_over_and_still_tracks():
    r = measure(3, 60.0, 3, worker=True, paced=False)
    assert r["worker"] and r["confirmed_at_end"] == 3 and r["sweeps_late"] >= 0
