"""The sensor-clock rule (``estimation/sensor_clock.py``) and the navigation that uses it: a clock that
goes back or jumps ahead is rejected and counted, a steady new clock is taken after ``resync_s`` with
the navigation's time going on, and a DVL stamp in the future cannot hide a DVL loss."""

from __future__ import annotations

import pytest

from drivers.ahrs import AhrsSample
from drivers.dvl import DvlVelocity
from estimation.navigation import NavigationParams, Navigator
from estimation.sensor_clock import SensorClock


def test_a_steady_clock_is_taken_and_small_gaps_too():
    c = SensorClock()
    assert [c.judge(t) for t in (5.0, 5.02, 5.02, 5.5, 6.5)] == ["ok"] * 5
    assert c.time_s(6.5) == 6.5 and c.resyncs == 0


def test_a_reboot_is_rejected_until_the_new_clock_has_run_steadily_for_resync_s():
    c = SensorClock(max_step_s=1.0, resync_s=1.0)
    for k in range(100):
        assert c.judge(100.0 + 0.02 * k) == "ok"
    last = 100.0 + 0.02 * 99
    verdicts = [c.judge(0.02 * k) for k in range(60)]  # the node rebooted: its clock from 0
    assert verdicts[:50] == ["backwards"] * 50 and verdicts[50] == "resynced"
    assert verdicts[51:] == ["ok"] * 9 and c.resyncs == 1
    # The navigation's time goes on from the last stamp taken, as if the new clock began there.
    assert c.time_s(1.0) == pytest.approx(last + 1.0)
    assert c.time_s(0.02 * 59) == pytest.approx(last + 0.02 * 59)


def test_a_single_stamp_far_ahead_is_dropped_and_the_clock_goes_on():
    c = SensorClock()
    assert [c.judge(t) for t in (10.0, 10.02, 610.0, 10.04, 10.06)] == ["ok", "ok", "ahead", "ok", "ok"]
    assert c.offset_s == 0.0 and c.resyncs == 0


def test_stamps_that_are_not_steady_never_become_the_clock():
    c = SensorClock()
    c.judge(100.0)
    garbage = [0.0, 50.0, 3.0, 70.0, 1.0, 90.0] * 20  # back and forth: no run lasts
    assert all(c.judge(t) in ("backwards", "ahead") for t in garbage)
    assert c.resyncs == 0 and c.last_s == 100.0


def _ahrs(t: float) -> AhrsSample:
    return AhrsSample(stamp_s=t, heading_rad=0.0, yaw_rate_radps=0.0)


def _dvl(t: float, vx: float = 1.0) -> DvlVelocity:
    return DvlVelocity(
        stamp_s=t, vx_mps=vx, vy_mps=0.0, vz_mps=0.0, fom_mps=0.006, valid=True, altitude_m=8.0
    )


def test_navigation_through_an_ahrs_reboot_keeps_its_position_and_its_time():
    nav = Navigator()
    t = 0.0
    for k in range(500):  # 10 s at 1 m/s north
        t = 0.02 * k
        nav.on_ahrs(_ahrs(t))
        if k % 10 == 0:
            nav.on_dvl(_dvl(t))
    before = nav.solution()
    assert before is not None and before.healthy and before.north_m == pytest.approx(10.0, abs=0.3)
    taken = []
    for k in range(1, 80):  # the AHRS rebooted at t = 10 s; the DVL goes on on its own clock
        taken.append(nav.on_ahrs(_ahrs(0.02 * k)))
        if k % 10 == 0:
            nav.on_dvl(_dvl(t + 0.02 * k))
    n = taken.index(True)  # rejected for a second of the new clock (50 samples, 51 by rounding)
    assert n in (50, 51) and all(taken[n:])
    assert nav.rejected["ahrs_backwards"] == n and nav.rejected["ahrs_resynced"] == 1
    # Its time went on (the DVL's stamps, on the old time line, are taken again), and so did it.
    assert nav.stamp_s == pytest.approx(t + 0.02 * 78, abs=0.03)
    assert nav.on_dvl(_dvl(t + 0.02 * 80))
    assert not any(k.startswith("dvl_") for k in nav.rejected)
    after = nav.solution()
    assert after is not None and after.north_m > before.north_m


def test_dvl_reports_ahead_of_a_lagging_filter_are_taken():
    """A backlog of AHRS frames (a starved process) leaves the filter behind DVL reports that are on
    time: they are judged on the DVL's own clock, not rejected as ahead of the filter."""
    nav = Navigator()
    for k in range(50):
        nav.on_ahrs(_ahrs(0.02 * k))
    for j in range(1, 30):  # 2.9 s of DVL reports read before the AHRS backlog is worked through
        assert nav.on_dvl(_dvl(0.98 + 0.1 * j))
    assert nav.solution().healthy


def test_a_dvl_report_stamped_in_the_future_cannot_hide_a_dvl_loss():
    nav = Navigator(NavigationParams(max_dvl_age_s=1.0))
    for k in range(100):
        nav.on_ahrs(_ahrs(0.02 * k))
        if k % 10 == 0:
            nav.on_dvl(_dvl(0.02 * k))
    assert not nav.on_dvl(_dvl(2.0 + 600.0))  # one report 600 s ahead, then the DVL goes quiet
    assert nav.rejected["dvl_ahead"] == 1
    for k in range(100, 300):
        nav.on_ahrs(_ahrs(0.02 * k))
    own = nav.solution()
    assert own is not None and not own.healthy  # 4 s without a DVL: degraded, as it should be
