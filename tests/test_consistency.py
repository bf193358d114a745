"""The CPA-sigma check: the signed miss distance, and the normalised errors' summary."""

import math

import numpy as np
import pytest

from estimation.contacts import relative_kinematics
from ukwial.lab.consistency import miss_m, summarise_checks


def test_the_signed_miss_is_the_cpa_with_the_side_it_passes():
    own = np.array([0.0, 0.0, 1.0, 0.0])
    for east in (-30.0, 30.0):
        x = np.array([100.0, east, -0.5, 0.0])  # closing head-on, offset east or west
        cpa = relative_kinematics(x, own)[6]
        assert abs(miss_m(x, own)) == pytest.approx(cpa)
    assert math.copysign(1, miss_m(np.array([100.0, 30.0, -0.5, 0.0]), own)) != math.copysign(
        1, miss_m(np.array([100.0, -30.0, -0.5, 0.0]), own)
    )
    assert miss_m(np.array([-50.0, 0.0, 0.0, 0.0]), own) is None  # already past: no miss to come


def test_the_summary_of_honest_errors_lies_in_its_band():
    z = list(np.random.default_rng(1).normal(size=2000))
    s = summarise_checks(z)
    lo, hi = s["mean_z2_band"]
    assert lo <= s["mean_z2"] <= hi and abs(s["fraction_within_1_96"] - 0.95) < 0.02
    wide = summarise_checks([0.5 * v for v in z])  # a sigma twice too large
    assert wide["mean_z2"] < wide["mean_z2_band"][0]
    assert summarise_checks([])["mean_z2"] is None
