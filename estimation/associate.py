"""Association: which detection of a sweep each track takes, by global nearest neighbour.

A chi-square gate on each pair's innovation, then ``scipy.optimize.linear_sum_assignment`` on the
negative log likelihood ratio, each track with its own "missed" column, so the assignment maximises
the summed ratio rather than the count of pairs.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.special import logsumexp

from estimation.coverage import SectorCoverage
from estimation.models import Detection
from estimation.params import TrackerParams
from estimation.track import Track


def associate(
    tracks: list[Track],
    detections: list[Detection],
    params: TrackerParams,
    gate: float,
    coverage: SectorCoverage | None = None,
    t_s: float | None = None,
) -> dict[int, int]:
    """Track index -> detection index, by GNN over gated pairs (cost: NIS + log det S).

    With the sweep's ``coverage``, the cost and the gated statistic also carry -2 ln P_in, P_in
    the probability that the track (predicted to the sweep's end ``t_s``) was inside what the
    sweep saw: a detection's likelihood of coming from a track is P_in N(y; 0, S).

    The innovation of every track against every detection, vectorised over both: for
    a track (n, e) and a detection from (n_o, e_o, psi_o), H = [[dn/r, de/r], [-de/r^2, dn/r^2]]
    on the position block, S = H P_pos H^T + R, and the 2x2 inverse in closed form.
    """
    if not tracks or not detections:
        return {}
    big = 1e9
    own = np.array([[d.own_north_m, d.own_east_m, d.own_heading_rad] for d in detections])
    z = np.array([[d.range_m, d.bearing_rad] for d in detections])
    r_var = np.array([d.range_sigma_m**2 for d in detections])
    b_var = np.array([d.bearing_sigma_rad**2 + d.heading_sigma_rad**2 for d in detections])
    stamps = np.array([d.stamp_s for d in detections])
    end = float(stamps.max()) if t_s is None else t_s
    X = np.array([t.x for t in tracks])  # (T, 4)
    P = np.array([t.cov for t in tracks])  # (T, 4, 4)
    born = np.array([t.stamp_s for t in tracks])
    one_hit = np.array([sum(t.hits) == 1 for t in tracks])
    q2 = np.full(len(tracks), params.accel_noise_mps2**2)

    def position_block(dt: np.ndarray, P: np.ndarray = P, q2: np.ndarray = q2) -> np.ndarray:
        """Each track's position covariance predicted dt ahead: dt (T, K) -> (T, K, 2, 2)."""
        cross = (P[:, :2, 2:] + P[:, 2:, :2])[:, None]
        return (
            P[:, None, :2, :2]
            + dt[..., None, None] * cross
            + (dt * dt)[..., None, None] * P[:, None, 2:, 2:]
            + (q2[:, None] * dt**3 / 3)[..., None, None] * np.eye(2)
        )

    outside = np.zeros(len(tracks))
    p_in = np.ones(len(tracks))
    if coverage is not None:
        ahead = np.maximum(end - born, 0.0)
        p_in = coverage.probabilities(
            X[:, :2] + X[:, 2:] * ahead[:, None], position_block(ahead[:, None])[:, 0]
        )
        outside = -2.0 * np.log(np.maximum(p_in, 1e-12))
    # An IMM track enters once per mode, with the state its mode starts the scan from and its
    # predicted probability: the pair's likelihood is the mixture's, sum_j mu_j N(y; 0, S_j), and
    # the gate is any mode's. On the combined covariance alone, a manoeuvre's first detections
    # would fall outside a gate that the straight mode, nearly all of the mixture, keeps narrow.
    rows, mX, mP, mq2, mw = [], [], [], [], []
    for i, t in enumerate(tracks):
        m = t.filter.modes()
        for k in range(len(m.weights)):
            rows.append(i)
            mX.append(m.states[k])
            mP.append(m.covariances[k])
            mq2.append(m.accel_noises[k] ** 2)
            mw.append(m.weights[k])
    row = np.array(rows)
    RX, RP, Rq2 = np.array(mX), np.array(mP), np.array(mq2)
    # Each detection of a sweep has its own ping time: predict each track's position block to it.
    dt = np.maximum(stamps[None, :] - born[row][:, None], 0.0)  # (R, M)
    pn = RX[:, 0:1] + RX[:, 2:3] * dt
    pe = RX[:, 1:2] + RX[:, 3:4] * dt
    Ppp = position_block(dt, RP, Rq2)  # (R, M, 2, 2)
    dn, de = pn - own[None, :, 0], pe - own[None, :, 1]
    r2 = np.maximum(dn * dn + de * de, 1e-9)
    r = np.sqrt(r2)
    y0 = z[None, :, 0] - r
    y1 = np.remainder(z[None, :, 1] - (np.arctan2(de, dn) - own[None, :, 2]) + np.pi, 2 * np.pi) - np.pi
    h = np.stack([np.stack([dn / r, de / r], -1), np.stack([-de / r2, dn / r2], -1)], -2)  # (R, M, 2, 2)
    S = h @ Ppp @ np.swapaxes(h, -1, -2)
    S[..., 0, 0] += r_var[None]
    S[..., 1, 1] += b_var[None]
    det_r = S[..., 0, 0] * S[..., 1, 1] - S[..., 0, 1] * S[..., 1, 0]
    nis_r = (
        S[..., 1, 1] * y0 * y0 - (S[..., 0, 1] + S[..., 1, 0]) * y0 * y1 + S[..., 0, 0] * y1 * y1
    ) / det_r
    if len(row) == len(tracks):
        nis, det = nis_r, det_r
        ok = nis <= gate
    else:
        # -2 ln sum_j mu_j N_j, as "nis + ln det" of one equivalent Gaussian (det 1). Every
        # track of a tracker has the same filter, so the rows are K modes per track in order.
        K = len(row) // len(tracks)
        if K * len(tracks) != len(row):
            raise RuntimeError("tracks of one tracker must share one filter kind")
        ell = np.log(np.maximum(np.array(mw), 1e-300))[:, None] - 0.5 * (nis_r + np.log(det_r))
        nis = -2.0 * logsumexp(ell.reshape(len(tracks), K, -1), axis=1)
        det = np.ones_like(nis)
        ok = (nis_r <= gate).reshape(len(tracks), K, -1).any(axis=1)
    nis = nis + outside[:, None]
    ok &= np.isfinite(nis)
    if one_hit.any():
        # A track born from one detection has no velocity yet: also bound the speed its second
        # detection implies, or a false echo's tentative track captures the real contact.
        bt = z[:, 1] + own[:, 2]
        zn, ze = own[:, 0] + z[:, 0] * np.cos(bt), own[:, 1] + z[:, 0] * np.sin(bt)
        spread = (P[:, 0, 0] + P[:, 1, 1])[:, None] + r_var[None]
        reach = params.max_speed_mps * np.maximum(stamps[None, :] - born[:, None], 0.0)
        reach = reach + 3.0 * np.sqrt(spread)
        near = np.hypot(zn[None] - X[:, 0:1], ze[None] - X[:, 1:2]) <= reach
        ok &= near | ~one_hit[:, None]
    # A pair is taken only where the detection is likelier from the track than a false echo with
    # the track missed: P_d P_in N(y; 0, S) > lambda (1 - P_d P_in). Without this, a track that
    # has coasted out of the sector (its S wide, every echo inside its gate) takes the first false
    # echo when it comes back into view and is dragged off the contact.
    pd = params.design_p_detect
    keep_cost = 2.0 * math.log(pd / (2 * math.pi * params.clutter_density_per_m_rad)) - 2.0 * np.log(
        np.maximum(1.0 - pd * np.clip(p_in, 0.0, 1.0), 1e-12)
    )
    # Cost: NIS + log det S (the negative log likelihood), less what keeping the pair must beat.
    cost = np.where(ok, nis + np.log(np.where(ok, det, 1.0)) - keep_cost[:, None], big)
    # Tracks with two or more detections are assigned first, one-detection tracks then share out
    # what is left. A one-detection track has no velocity, so its gate is wide and cheap to
    # enter: left to compete, the contact's own fresh track (started from its second detection,
    # below) takes its third detection from the track that holds the first two whenever that
    # track's two-point velocity is off by a sigma or two, and the contact's history restarts.
    pairs: dict[int, int] = {}
    taken: set[int] = set()
    for rows_sel in (np.flatnonzero(~one_hit).tolist(), np.flatnonzero(one_hit).tolist()):
        cols_sel = [j for j in range(len(detections)) if j not in taken]
        if not rows_sel or not cols_sel:
            continue
        # Each track also has its own "missed" column at cost 0, so leaving it unassigned is an
        # option and the assignment maximises the summed log likelihood ratio, not the count.
        sub = cost[np.ix_(rows_sel, cols_sel)]
        miss = np.full((len(rows_sel), len(rows_sel)), big)
        np.fill_diagonal(miss, 0.0)
        sub = np.hstack([sub, miss])
        for a, b in zip(*linear_sum_assignment(sub), strict=True):
            if b < len(cols_sel) and sub[a, b] < 0.0:
                pairs[rows_sel[a]] = cols_sel[b]
                taken.add(cols_sel[b])
    return pairs
