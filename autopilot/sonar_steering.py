"""Where the sector-scanning sonar looks: the centre of its sector off the bow, chosen each sweep.

A Ping360-class sonar sweeps a sector of +-60 deg in about 8 s. Avoidance turns the bow away from a
contact, and a sector fixed on the bow then loses the contacts that made it turn, and any other
coming from that side: their tracks coast on a velocity from three or four detections while the
return to the track heads back towards them. "watch" keeps the bow in the sector (where the vehicle
is going) and turns the sector, as far as that allows, towards the confirmed contacts that close,
then towards the leg's course (passed in AUTO by ``VehicleCore.sonar_centre_rad``): avoidance has
turned the bow off it, and the contacts that threaten the track come from around it."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from estimation.contacts import ContactEstimate

STEERING = ("bow", "track", "watch")
# The default of [sonar] steer, and so of the campaign's and the benches' sonar (docs/decisions.md).
DEFAULT_STEERING = "watch"


def watch_centre(
    heading_rad: float,
    contacts: Iterable[ContactEstimate],
    half_sector_rad: float,
    range_m: float,
    bow_margin_rad: float = math.radians(5.0),
    contact_margin_rad: float = math.radians(8.0),
    step_rad: float = math.radians(1.0),
    leg_rad: float | None = None,
    leg_margin_rad: float = math.radians(50.0),
    leg_weight: float = 0.5,
    tentative: Iterable[tuple[float, float]] = (),
    tentative_weight: float = 0.6,
    reach_rad: float | None = None,
) -> float:
    """The sector's centre off the bow (radians, starboard positive) that keeps the bow inside the
    sector by ``bow_margin_rad`` and covers the most closing contacts within ``range_m`` by
    ``contact_margin_rad`` (the bearing moves during a sweep). Next to a closing contact, which
    counts 1, the leg's course ``leg_rad`` (off the bow; None outside AUTO) counts ``leg_weight``
    when it is ``leg_margin_rad`` inside the sector, and a contact drawing away a quarter. Of the
    centres that do equally well, the one nearest the bow of those nearest the leg. A tentative
    track not yet looked at again (``tentative``: its bearing and distance) counts
    ``tentative_weight``, more than the leg (which the full circle revisits): a contact first seen
    by the circle gets its next detections from the sectors instead of waiting for the next circle,
    while false echoes, spread all round, steer little. ``reach_rad``: how far off the bow the centre
    may go when the schedule revisits the bow itself (its full circles), instead of keeping the bow
    in every sector."""
    reach = half_sector_rad - bow_margin_rad if reach_rad is None else reach_rad
    if reach <= 0:
        return 0.0
    n = int(reach / step_rad)
    centres = np.arange(-n, n + 1) * step_rad
    score = np.zeros(len(centres))
    preferred = 0.0
    if leg_rad is not None and math.isfinite(leg_rad):
        leg = math.remainder(leg_rad, 2 * math.pi)
        give = max(0.0, half_sector_rad - leg_margin_rad)
        preferred = max(-reach, min(reach, max(leg - give, min(leg + give, 0.0))))
        centres = np.append(centres, preferred)
        score = np.append(score, 0.0)
        score += leg_weight * (np.abs(centres - leg) <= give + 1e-9)
    bearings, weights = [], []
    for c in contacts:
        if not c.distance_m <= range_m:
            continue
        b = math.remainder(c.bearing_rad - heading_rad, 2 * math.pi)
        if not math.isfinite(b):
            continue
        bearings.append(b)
        weights.append(1.0 if c.range_rate_mps < 0 else 0.25)
    for bearing, distance in tentative:
        b = math.remainder(bearing - heading_rad, 2 * math.pi)
        if distance <= range_m and math.isfinite(b):
            bearings.append(b)
            weights.append(tentative_weight)
    if bearings:
        off = np.abs(np.array(bearings)[None, :] - centres[:, None])
        inside = off <= half_sector_rad - contact_margin_rad
        score += inside.astype(float) @ np.array(weights)
    # Nearest the leg's preferred centre first (then the bow), so that argmax breaks ties towards it.
    order = np.lexsort((np.abs(centres), np.abs(centres - preferred)))
    return float(centres[order][int(np.argmax(score[order]))])


def stern_reach_rad(half_sector_rad: float) -> float:
    """How far off the bow a sector's centre may go: short of the stern by the driver's margin, so
    the sweep's signed angles do not wrap (``drivers.ping360.Ping360Client.steer``)."""
    return max(0.0, math.pi - half_sector_rad - math.radians(3.0))


def look_back_centre(
    heading_rad: float,
    centre_rad: float,
    contacts: Iterable[ContactEstimate],
    half_sector_rad: float,
    range_m: float,
    contact_margin_rad: float = math.radians(8.0),
) -> float | None:
    """The centre of a sweep that leaves the bow to look at the confirmed contacts within ``range_m``
    that a sector at ``centre_rad`` (which keeps the bow) misses, or None when it misses none.
    Prevents a contact the vehicle turned away from, on the quarter or astern, from coasting unseen
    on a young track's velocity until its track is deleted and the return runs into it (P2 over
    vcan0: confirmed at 89 m, left at 128 deg off the bow, met again at 10 m)."""
    near = [c for c in contacts if c.distance_m <= range_m]
    missed = [
        c
        for c in near
        if abs(math.remainder(c.bearing_rad - heading_rad - centre_rad, 2 * math.pi))
        > half_sector_rad - contact_margin_rad
    ]
    if not missed:
        return None
    return watch_centre(
        heading_rad,
        near,
        half_sector_rad,
        range_m,
        contact_margin_rad=contact_margin_rad,
        reach_rad=stern_reach_rad(half_sector_rad),
    )


def sector_centre(
    steer: str,
    heading_rad: float,
    leg_rad: float | None,
    contacts: Iterable[ContactEstimate],
    half_sector_rad: float,
    range_m: float,
    tentative: Iterable[tuple[float, float]] = (),
    keep_bow: bool = True,
    look_back: bool = False,
) -> float:
    """Where the sonar's sector should look, off the bow. "track": along the leg being followed in
    AUTO (``leg_rad`` off the bow: contacts that threaten the track come from there, whichever way
    avoidance has turned the bow), else dead ahead. "watch": the bow in the sector, turned towards
    the confirmed contacts that close, and as far as they leave free towards the leg in AUTO
    (``watch_centre``; with ``keep_bow`` False, for a schedule whose full circles revisit the bow,
    as far round as the threats are; with ``look_back``, a sweep the schedule lets leave the bow,
    towards the confirmed contacts such a sector misses: ``look_back_centre``). "bow": dead ahead."""
    if steer == "bow":
        return 0.0
    if steer == "watch":
        reach = None if keep_bow else stern_reach_rad(half_sector_rad)
        contacts = list(contacts)
        centre = watch_centre(
            heading_rad,
            contacts,
            half_sector_rad,
            range_m,
            leg_rad=leg_rad,
            tentative=tentative,
            reach_rad=reach,
        )
        if look_back and keep_bow:
            back = look_back_centre(heading_rad, centre, contacts, half_sector_rad, range_m)
            return centre if back is None else back
        return centre
    if leg_rad is None:
        return 0.0
    # The bow stays inside the sector (5 deg in): turned far off the track by avoidance, the
    # vehicle must still see where it is going.
    reach = max(0.0, half_sector_rad - math.radians(5.0))
    return max(-reach, min(reach, leg_rad))
