"""Synthetic detections for the benches that need no sonar geometry: truth plus the sonar's noise."""

from __future__ import annotations

import math

import numpy as np

from estimation.models import Detection
from estimation.sweep import MeasurementNoise, PingPose, detection

# The long-range profile's figures: 0.3 m in range, 1 deg in bearing, 0.2 deg of heading.
CROWD_NOISE = MeasurementNoise(0.3, math.radians(1.0), math.radians(0.2))


def seen_ahead(
    x: np.ndarray, own: np.ndarray, t: float, noise: MeasurementNoise, rng: np.random.Generator
) -> Detection:
    """A detection of the contact at ``x`` from ``own`` (n, e, ...) heading north, every ping a hit;
    the range's noise is drawn before the bearing's."""
    dn, de = x[0] - own[0], x[1] - own[1]
    return detection(
        PingPose(own[0], own[1]),
        noise,
        stamp_s=t,
        range_m=math.hypot(dn, de) + rng.normal(0, noise.range_sigma_m),
        bearing_rad=math.atan2(de, dn) + rng.normal(0, noise.bearing_sigma_rad),
        strength=1.0,
    )
