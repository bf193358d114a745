"""The filter interface: every registered filter tracks a contact behind ``Tracker`` by its name, and
a new filter is one class plus one registry line."""

import math
from dataclasses import replace

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from autopilot.avoidance.params import AvoidanceParams
from estimation.filters import FILTERS, Update
from estimation.filters.single import SingleModel
from estimation.models import Detection, check_covariance, initial_state, transition
from estimation.params import TrackerParams
from estimation.sweep import MeasurementNoise, PingPose, detection
from estimation.tracker import Tracker
from sitl.scenario import Scenario, packaged_scenario
from ukwial.lab.encounter import run_encounter


class ConvertedKf(SingleModel):
    """A trivial fourth filter: a linear Kalman filter on the detection converted to north/east."""

    def __init__(self, x0: np.ndarray, P0: np.ndarray, params: TrackerParams) -> None:
        super().__init__(KalmanFilter(dim_x=4, dim_z=2), x0.copy(), P0.copy(), params.accel_noise_mps2)
        self.kf.H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])

    def predict(self, dt: float) -> None:
        F, Q = transition(dt, self.accel_noise_mps2)
        self.kf.predict(F=F, Q=Q)
        self.kf.P = check_covariance(self.kf.P)

    def update(self, det: Detection) -> Update:
        z, P = initial_state(det, 0.0)
        self.kf.update(z[:2], R=P[:2, :2])
        u = self.updated()
        # The density in range-bearing space, as the track score expects: |d(n, e)/d(r, b)| = r.
        return Update(u.nis, u.log_likelihood + math.log(det.range_m))


NOISE = MeasurementNoise(0.3, math.radians(1.0))


def crossing(seed: int, scans: int = 12):
    """A contact crossing 1 m/s from starboard, the vehicle at 1 m/s north: one detection per sweep."""
    rng = np.random.default_rng(seed)
    for k in range(scans):
        t = 8.0 * k
        own = (t, 0.0)
        truth = np.array([100.0, 60.0 - t])
        dn, de = truth[0] - own[0], truth[1] - own[1]
        r = math.hypot(dn, de) + rng.normal(0, 0.3)
        b = math.atan2(de, dn) + rng.normal(0, math.radians(1.0))
        d = detection(PingPose(*own), NOISE, stamp_s=t, range_m=r, bearing_rad=b, strength=1.0)
        yield t, [d], truth


def follow(kind: str, seed: int) -> tuple[int, float]:
    """Confirmed track ids seen, and the last position error, m."""
    tracker = Tracker(TrackerParams(filter=kind))
    ids, err = set(), math.inf
    for t, dets, truth in crossing(seed):
        confirmed = tracker.step(t, dets)
        ids |= {c.track_id for c in confirmed}
        if confirmed:
            err = float(np.hypot(*(confirmed[0].x[:2] - truth)))
    return len(ids), err


@pytest.mark.parametrize("kind", sorted(FILTERS))
def test_every_registered_filter_tracks_a_crossing_contact_by_its_name(kind):
    for seed in range(3):
        n, err = follow(kind, seed)
        assert n == 1 and err < 3.0, (kind, seed, n, err)


def test_an_unknown_filter_is_refused_naming_the_registered_ones():
    with pytest.raises(ValueError, match="ekf, imm, ukf"):
        TrackerParams(filter="bogus").validate()


def test_a_fourth_filter_is_one_class_and_one_registry_line(monkeypatch):
    monkeypatch.setitem(FILTERS, "converted", ConvertedKf)
    params = TrackerParams(filter="converted")
    params.validate()
    n, err = follow("converted", 0)
    assert n == 1 and err < 3.0
    sc = Scenario.load(packaged_scenario("p1"))
    sc = replace(sc, sim=replace(sc.sim, duration_s=300.0))
    avoid = AvoidanceParams()
    r = run_encounter(sc, avoid, feed="tracked", tracker=params, seed=1)
    none = run_encounter(sc, replace(avoid, method="none"), feed="tracked", tracker=params, seed=1)
    assert r.cpa_m > 0.9 * avoid.safe_distance_m > none.cpa_m
