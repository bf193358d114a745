"""``ukwial bench covariance --updates N``: random predict/update cycles through the tracker's filter
(random geometry, noise, time steps and pose) and a check after every one that the covariance stays
finite, symmetric and positive definite. The unit test runs 2e4; the estimation issue asks for 1e6."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from drivers import strict_json
from estimation.models import CovarianceError, check_covariance
from estimation.params import TrackerParams
from estimation.sweep import MeasurementNoise, PingPose, detection
from estimation.tracker import Tracker


def run_covariance_bench(out: Path, *, updates: int, seed: int = 9, kind: str = "ekf") -> dict[str, object]:
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    tracker = Tracker(TrackerParams(delete_misses=10**9, max_position_sigma_m=1e12, filter=kind))
    first = MeasurementNoise(0.5, math.radians(1.0))
    track = tracker.initiate(
        detection(PingPose(0.0, 0.0), first, stamp_s=0.0, range_m=60.0, bearing_rad=0.3, strength=1.0)
    )
    t, bad, worst_asym, min_eig = 0.0, 0, 0.0, math.inf
    t0 = time.perf_counter()
    for _ in range(updates):
        t += rng.uniform(0.01, 10.0)
        tracker.predict(track, t)
        # Drawn in this order so that one seed gives the same updates as it always has.
        r, b = rng.uniform(0.5, 300.0), rng.uniform(-math.pi, math.pi)
        pose = PingPose(rng.normal(0, 50), rng.normal(0, 50), rng.uniform(-math.pi, math.pi))
        noise = MeasurementNoise(rng.uniform(0.01, 5.0), rng.uniform(1e-4, 0.2))
        det = detection(pose, noise, stamp_s=t, range_m=r, bearing_rad=b, strength=1.0)
        tracker.update(track, det)
        P = track.cov
        worst_asym = max(worst_asym, float(np.max(np.abs(P - P.T))))
        try:
            check_covariance(P)
            min_eig = min(min_eig, float(np.linalg.eigvalsh(P).min()))
        except CovarianceError:
            bad += 1
    result = {
        "updates": updates,
        "filter": kind,
        "not_positive_definite_or_not_finite": bad,
        "max_asymmetry": worst_asym,
        "min_eigenvalue": min_eig,
        "covariance_resets": tracker.covariance_resets,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    (out / "covariance.json").write_text(strict_json.dumps(result, indent=1) + "\n")
    print(strict_json.dumps(result))
    return result
