"""Track-following figures computed from ground truth (log lines or in-memory samples)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any


def _segment_distance(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    dn, de = b[0] - a[0], b[1] - a[1]
    L2 = dn * dn + de * de
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dn + (p[1] - a[1]) * de) / L2))
    return math.hypot(p[0] - a[0] - t * dn, p[1] - a[1] - t * de)


@dataclass(frozen=True)
class TrackFigures:
    closest_m: list[float]  # closest approach to each turn point, in order
    passed_at_s: list[float]
    cross_track_rms_m: float  # after the first turn point, up to the last
    cross_track_max_m: float


def track_figures(truth: Sequence[dict[str, Any]], points: Sequence[tuple[float, float]]) -> TrackFigures:
    """Closest approach to each turn point (searched in order) and cross-track error after the first leg."""
    pos = [(s["own"]["north_m"], s["own"]["east_m"]) for s in truth]
    times = [float(s["t_s"]) for s in truth]
    closest, passed, idx = [], [], 0
    start = 0
    for tp in points:
        best, best_i = math.inf, start
        for i in range(start, len(pos)):
            d = math.hypot(pos[i][0] - tp[0], pos[i][1] - tp[1])
            if d < best:
                best, best_i = d, i
            elif d > best + 20.0:
                break  # moving away: this was the pass
        closest.append(best)
        passed.append(times[best_i] if pos else math.nan)
        start = idx = best_i
    del idx
    if len(points) < 2 or not pos:
        return TrackFigures(closest, passed, math.nan, math.nan)
    i0 = times.index(passed[0])
    i1 = times.index(passed[-1])
    legs = list(itertools.pairwise(points))
    errs = [min(_segment_distance(pos[i], a, b) for a, b in legs) for i in range(i0, i1 + 1)]
    if not errs:
        return TrackFigures(closest, passed, math.nan, math.nan)
    rms = math.sqrt(sum(e * e for e in errs) / len(errs))
    return TrackFigures(closest, passed, rms, max(errs))


@dataclass(frozen=True)
class StepResponse:
    overshoot_fraction: float  # beyond the target, as a fraction of the step
    settling_time_s: float  # from the step until it stays within the band (inf if it never does)
    final_error_fraction: float


def step_response(
    times: Sequence[float],
    values: Sequence[float],
    *,
    start: float,
    target: float,
    t_step: float,
    band: float = 0.05,
) -> StepResponse:
    """Overshoot and settling time of a step from ``start`` to ``target`` applied at ``t_step``."""
    step = target - start
    rel = [((v - start) / step, t) for v, t in zip(values, times, strict=True) if t >= t_step]
    if not rel:
        return StepResponse(math.nan, math.inf, math.nan)
    overshoot = max(0.0, max(r for r, _ in rel) - 1.0)
    settled = math.inf
    for r, t in reversed(rel):
        if abs(r - 1.0) > band:
            break
        settled = t - t_step
    return StepResponse(overshoot, settled, abs(rel[-1][0] - 1.0))


def unwrap_deg(angles_rad: Sequence[float]) -> list[float]:
    out: list[float] = []
    for a in angles_rad:
        d = math.degrees(a)
        if out:
            d = out[-1] + (d - out[-1] + 180.0) % 360.0 - 180.0
        out.append(d)
    return out
