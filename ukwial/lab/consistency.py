"""Is the CPA sigma that avoidance inflates D_b with honest? The tracker's predicted miss distance
against the truth's, normalised by that sigma, at the moment a manoeuvre starts.

The miss distance is signed (c / |w|, c = p_n w_e - p_e w_n for relative position p and velocity w),
so a contact predicted to pass ahead and one predicted to pass astern are told apart; its sigma is the
CPA's (``estimation.contacts.kinematics_jacobian``, row CPA, is the signed miss's gradient with the
sign of c). Both are taken on the own ship's motion at that moment: the CPA it would have had
without the manoeuvre.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.stats import chi2

from estimation.contacts import kinematics_jacobian
from estimation.models import transition
from estimation.track import Track

CPA_ROW = 6


def miss_m(x: np.ndarray, own: np.ndarray) -> float | None:
    """The signed miss distance of contact state ``x`` from ``own`` (n, e, vn, ve); None once past."""
    p, w = x[:2] - own[:2], x[2:4] - own[2:4]
    w2 = float(w @ w)
    if w2 < 1e-12 or -float(p @ w) / w2 <= 0:
        return None
    return float(p[0] * w[1] - p[1] * w[0]) / math.sqrt(w2)


def cpa_checks(
    tracks: list[Track], truths: dict[int, np.ndarray], own: np.ndarray, t_s: float, accel_noise: float
) -> list[dict[str, Any]]:
    """One row per confirmed track still closing, matched to the nearest true contact."""
    out = []
    for tr in tracks:
        if not tr.confirmed or not truths:
            continue
        x, P = tr.x, tr.cov
        if t_s > tr.stamp_s:
            F, Q = transition(t_s - tr.stamp_s, accel_noise)
            x, P = F @ x, F @ P @ F.T + Q
        cid = min(truths, key=lambda i: math.hypot(*(truths[i][:2] - x[:2])))
        est, true = miss_m(x, own), miss_m(truths[cid], own)
        if est is None or true is None:
            continue
        j = kinematics_jacobian(x, own)[CPA_ROW]
        sigma = math.sqrt(max(float(j @ P @ j), 0.0))
        if sigma <= 0:
            continue
        out.append(
            {
                "track": tr.track_id,
                "contact": cid,
                "miss_est_m": round(est, 2),
                "miss_true_m": round(true, 2),
                "sigma_m": round(sigma, 3),
                "z": round((est - true) / sigma, 4),
            }
        )
    return out


def summarise_checks(zs: list[float]) -> dict[str, Any]:
    """The normalised errors' mean, mean square with its two-sided 95 % band (chi-square, n dof,
    over n: 1 when the sigma is right), and the fraction inside +-1.96 (0.95 when right)."""
    n = len(zs)
    if n == 0:
        return {"n": 0, "mean_z": None, "mean_z2": None, "mean_z2_band": None, "fraction_within_1_96": None}
    z = np.array(zs)
    lo, hi = chi2.ppf([0.025, 0.975], n) / n
    return {
        "n": n,
        "mean_z": round(float(z.mean()), 3),
        "mean_z2": round(float(np.mean(z * z)), 3),
        "mean_z2_band": [round(float(lo), 3), round(float(hi), 3)],
        "fraction_within_1_96": round(float(np.mean(np.abs(z) <= 1.96)), 3),
    }
