"""The same detections through Stone Soup's GNN tracker with an EKF and the same models (benchmark only).

Stone Soup orders the state (x, vx, y, vy) and measures (bearing, range), the bearing atan2(y, x)
less the sensor's yaw; with north -> x and east -> y that is our bearing, clockwise from north, and the
sensor's yaw is the heading. The own-ship pose at ping time goes into each detection's measurement
model (translation and rotation offsets).
"""

from __future__ import annotations

import datetime
import math
import time

import numpy as np

from estimation.models import Detection
from estimation.params import TrackerParams


def _tracker(scans: list[list[Detection]], period_s: float):  # type: ignore[no-untyped-def]
    """Stone Soup's MultiTargetTracker over the given scans, or None when Stone Soup is not installed."""
    try:
        from stonesoup.dataassociator.neighbour import GNNWith2DAssignment
        from stonesoup.deleter.time import UpdateTimeStepsDeleter
        from stonesoup.hypothesiser.distance import DistanceHypothesiser
        from stonesoup.initiator.simple import SimpleMeasurementInitiator
        from stonesoup.measures import Mahalanobis
        from stonesoup.models.measurement.nonlinear import CartesianToBearingRange
        from stonesoup.models.transition.linear import (
            CombinedLinearGaussianTransitionModel,
            ConstantVelocity,
        )
        from stonesoup.predictor.kalman import ExtendedKalmanPredictor
        from stonesoup.tracker.simple import MultiTargetTracker
        from stonesoup.types.detection import Detection as SsDetection
        from stonesoup.types.state import GaussianState
        from stonesoup.updater.kalman import ExtendedKalmanUpdater
    except ImportError:
        return None
    p = TrackerParams()
    q = p.accel_noise_mps2**2
    transition = CombinedLinearGaussianTransitionModel([ConstantVelocity(q), ConstantVelocity(q)])
    epoch = datetime.datetime(2026, 1, 1)

    def model(d: Detection) -> CartesianToBearingRange:
        return CartesianToBearingRange(
            ndim_state=4,
            mapping=(0, 2),
            noise_covar=np.diag([d.bearing_sigma_rad**2 + d.heading_sigma_rad**2, d.range_sigma_m**2]),
            translation_offset=np.array([[d.own_north_m], [d.own_east_m]]),
            rotation_offset=np.array([[0.0], [0.0], [d.own_heading_rad]]),
        )

    all_dets = []
    for k, dets in enumerate(scans):
        scan = {
            SsDetection(
                np.array([[d.bearing_rad], [d.range_m]]),
                timestamp=epoch + datetime.timedelta(seconds=d.stamp_s),
                measurement_model=model(d),
            )
            for d in dets
        }
        all_dets.append((epoch + datetime.timedelta(seconds=k * period_s), scan))
    updater = ExtendedKalmanUpdater(measurement_model=None)
    hypothesiser = DistanceHypothesiser(
        ExtendedKalmanPredictor(transition), updater, Mahalanobis(), missed_distance=math.sqrt(13.8)
    )
    associator = GNNWith2DAssignment(hypothesiser)
    prior = GaussianState(
        np.zeros((4, 1)), np.diag([1.0, p.initial_speed_sigma_mps**2, 1.0, p.initial_speed_sigma_mps**2])
    )
    initiator = SimpleMeasurementInitiator(prior, measurement_model=None)
    deleter = UpdateTimeStepsDeleter(p.delete_misses)

    class Feeder:
        def __iter__(self):  # type: ignore[no-untyped-def]
            return iter(all_dets)

    return MultiTargetTracker(
        initiator=initiator, deleter=deleter, detector=Feeder(), data_associator=associator, updater=updater
    )


def time_per_scan(scans: list[list[Detection]], period_s: float = 3.0) -> float | None:
    tracker = _tracker(scans, period_s)
    if tracker is None:
        return None
    t0 = time.perf_counter()
    for _ in tracker:
        pass
    return round((time.perf_counter() - t0) / len(scans) * 1e3, 3)


def track_states(scans: list[list[Detection]], period_s: float) -> list[list[np.ndarray]] | None:
    """Per scan, Stone Soup's track states as (north, east, v_north, v_east)."""
    tracker = _tracker(scans, period_s)
    if tracker is None:
        return None
    out = []
    for _, tracks in tracker:
        out.append(
            [
                np.array(
                    [
                        float(t.state_vector[0]),
                        float(t.state_vector[2]),
                        float(t.state_vector[1]),
                        float(t.state_vector[3]),
                    ]
                )
                for t in tracks
            ]
        )
    return out
