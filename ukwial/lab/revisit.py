"""``ukwial bench schedule``: how long each bearing goes unlooked-at under a sonar schedule, measured
by sweeping the encounter runner's beam (``SyntheticSonar``) beside the bounds the schedule computes.

The beam of the sweep under way crosses its span once, at the rate the sweep's length sets; a
bearing is looked at when the beam passes it. The vehicle holds its heading and the steering wants
the sector at ``centre_deg`` (a threat there); bearings are 1 deg apart.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from drivers import strict_json
from ukwial.lab.encounter import SyntheticSonar


def measured_gaps(sonar: SyntheticSonar, centre_rad: float, duration_s: float = 2000.0) -> np.ndarray:
    """Per bearing (-180..179 deg off the bow), the longest time between two looks (inf: never)."""
    bearings = np.radians(np.arange(-180.0, 180.0, 1.0))
    last = np.full(len(bearings), np.nan)
    gap = np.zeros(len(bearings))
    first = np.full(len(bearings), np.nan)
    sweeps = sonar.sweeps
    start, index = 0.0, 0
    while start < duration_s:
        plan = sweeps.next_sweep(index, centre_rad, sonar.half_sector_rad)
        length = sonar.sweep_s(plan)
        off = np.remainder(bearings - plan.centre_rad + math.pi, 2 * math.pi) - math.pi
        seen = np.abs(off) <= plan.half_rad
        t = start + (off + plan.half_rad) / (2 * plan.half_rad) * length
        gap = np.where(seen & ~np.isnan(last), np.maximum(gap, t - last), gap)
        first = np.where(seen & np.isnan(first), t, first)
        last = np.where(seen, t, last)
        start += length
        index += 1
    return np.where(np.isnan(first), np.inf, gap)


def bench_schedule(out: Path) -> dict[str, Any]:
    """The bounds and the measured gaps of each schedule, with a threat ahead and one abeam."""
    base = SyntheticSonar()
    rows = []
    for name, sonar in (
        ("sector", replace(base, schedule="sector")),
        ("survey, 2 sectors per circle", replace(base, schedule="survey", survey_sectors=2)),
        ("survey, 1 sector per circle", replace(base, schedule="survey", survey_sectors=1)),
    ):
        b = sonar.sweeps.revisit_bounds(sonar.timing, sonar.half_sector_rad)
        for where, centre in (("ahead", 0.0), ("55 deg to starboard", math.radians(55.0))):
            gaps = measured_gaps(sonar, centre)
            bearings = np.arange(-180.0, 180.0, 1.0)
            in_sector = np.abs(bearings - math.degrees(centre)) <= math.degrees(sonar.half_sector_rad) - 3.0
            rows.append(
                {
                    "schedule": name,
                    "threat_sector": where,
                    "bound_any_bearing_s": _r(b.any_bearing_s),
                    "measured_any_bearing_s": _r(float(gaps.max())),
                    "bound_threat_s": _r(b.threat_s),
                    "measured_threat_s": _r(float(gaps[in_sector].max())),
                    "sector_s": _r(b.sector_s),
                    "circle_s": _r(b.circle_s),
                    "bearings_never_seen": int(np.isinf(gaps).sum()),
                }
            )
    out.mkdir(parents=True, exist_ok=True)
    (out / "schedule.json").write_text(strict_json.dumps({"rows": rows}, indent=2) + "\n")
    lines = [
        "| schedule | threat sector | any bearing: bound / measured | threat: bound / measured | unseen |",
        "|---|---|---|---|---|",
        *(
            f"| {r['schedule']} | {r['threat_sector']} | {r['bound_any_bearing_s']} / "
            f"{r['measured_any_bearing_s']} s | {r['bound_threat_s']} / {r['measured_threat_s']} s | "
            f"{r['bearings_never_seen']} of 360 |"
            for r in rows
        ),
    ]
    text = "\n".join(lines) + "\n"
    (out / "schedule.md").write_text(text)
    print(text)
    return {"rows": rows}


def _r(v: float | None) -> float | str | None:
    if v is not None and math.isinf(v):
        return "never"
    return None if v is None else round(v, 1)
