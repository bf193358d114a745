"""The sonar's shell in the autopilot: pings -> echoes (CFAR) -> at each sweep's end, detections ->
tracker -> contact estimates, the sector steered for the next sweep, and the contact log written."""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Protocol

from autopilot.config import SonarSection
from autopilot.sonar_schedule import FULL_CIRCLE_RAD
from autopilot.sweep_worker import SweepWorker
from autopilot.vehicle import VehicleCore
from drivers.ping360 import DetectorParams, Echo, Ping360Client, Pose, cfar, cluster
from drivers.tlog import JsonLinesWriter
from estimation.contacts import ContactEstimate, estimate
from estimation.navigation import OwnShip
from estimation.params import TrackerParams
from estimation.sweep import (
    MeasurementNoise,
    Sector,
    TrackerView,
    TrackView,
    contacts_at,
    detection,
    end_sweep,
    own_motion,
    unconfirmed,
    view_of,
)
from estimation.track import Track
from estimation.tracker import Tracker

log = logging.getLogger(__name__)


class SonarConfig(Protocol):
    """The sections the sonar's shell is built from (the autopilot's and the companion's configs)."""

    tracker: TrackerParams
    sonar: SonarSection


@dataclass
class SonarFront:
    tracker: Tracker | TrackerView  # a view of the worker's tracker, with a worker
    client: Ping360Client | None = None
    contact_log: JsonLinesWriter | None = None
    contacts: list[ContactEstimate] = field(default_factory=list)  # confirmed at the last sweep's end
    # (end time, detections, confirmed track ids) of recent sweeps, for tests and diagnostics.
    sweeps: deque[tuple[float, int, tuple[int, ...]]] = field(default_factory=lambda: deque(maxlen=1000))
    detector: DetectorParams = field(default_factory=DetectorParams)
    _echoes: list[Echo] = field(default_factory=list)
    _announced: set[int] = field(default_factory=set)
    _swept: int = 0  # sweeps completed
    # The tracker's sweep step in a process (None: in the cycle); ``tracker`` is then its view.
    worker: SweepWorker | None = None

    @classmethod
    def build(
        cls, config: SonarConfig, client: Ping360Client | None, log: JsonLinesWriter | None
    ) -> SonarFront:
        """The shell as configured: the tracker's sweep step in the cycle or in a process of its own."""
        c, tracker = config.sonar, Tracker(config.tracker)
        if not c.sweep_worker:
            return cls(tracker, client, log)
        worker = SweepWorker(config.tracker, c.sweep_latency_s, c.sweep_wait)
        return cls(view_of(tracker), client, log, worker=worker)

    @property
    def swept(self) -> int:
        """Sweeps completed since start."""
        return self._swept

    def step(self, own: OwnShip, core: VehicleCore, c: SonarSection, reject: Callable[[str], None]) -> None:
        """Poll the sonar; at a sweep's end, track; then give ``core`` the contacts predicted to now."""
        if self.client is None:
            return
        self._poll(own, core, c, reject)
        if self.worker is not None:
            for r in self.worker.collect(own.stamp_s):
                self.tracker = r.tracker
                confirmed = [t for t in r.tracker.tracks if t.track_id in r.confirmed]
                job = r.job
                self._report(job.own, core, confirmed, job.centre_rad, len(job.detections), reject)
        # Between sweeps the contacts move on: predict each confirmed track to this cycle.
        core.contacts = contacts_at(self.tracker, own)

    def _poll(self, own: OwnShip, core: VehicleCore, c: SonarSection, reject: Callable[[str], None]) -> None:
        assert self.client is not None
        pose = Pose(own.stamp_s, own.north_m, own.east_m, own.heading_rad, math.radians(c.heading_sigma_deg))
        # The next sweep (it takes effect when the sweep under way ends): the schedule's, the sector
        # where the steering wants it.
        profile = self.client.profile
        half_sector = math.radians(profile.half_sector_deg)
        sweeps = c.sweeps
        index = self._swept + 1
        wanted = core.sonar_centre_rad(
            own,
            c.steer,
            half_sector,
            profile.range_m,
            unconfirmed(self.tracker, own),
            sweeps.keeps_bow,
            sweeps.looks_back(index),
        )
        plan = sweeps.next_sweep(index, wanted, half_sector)
        self.client.steer(plan.centre_rad, plan.full_circle)
        pings, swept = self.client.poll(time.monotonic(), pose)
        for p in pings:
            self._echoes += cfar(p, self.detector)
        if not swept:
            return
        self._swept += 1
        centre = self.client.swept_centre_rad  # of the sweep just ended, for its coverage
        found = cluster(self._echoes, profile, self.detector)
        self._echoes = []
        if 2 * self.client.swept_answers < self.client.swept_beams:
            # Beams given up are not sea seen empty: the tracks coast instead of counting misses.
            reject("sweep_unanswered")
            return
        noise = MeasurementNoise(
            c.range_sigma_m, math.radians(c.bearing_sigma_deg), math.radians(c.heading_sigma_deg)
        )
        dets = [
            detection(
                d.pose,
                noise,
                stamp_s=d.stamp_s,
                range_m=d.range_m,
                bearing_rad=d.bearing_rad,
                strength=d.strength,
            )
            for d in found
        ]
        sector = Sector(centre, FULL_CIRCLE_RAD if self.client.swept_circle else half_sector, profile.range_m)
        log.debug(
            "sweep t=%.1f dets=%s",
            own.stamp_s,
            [(round(d.range_m, 1), round(math.degrees(d.bearing_rad), 1), round(d.stamp_s, 1)) for d in dets],
        )
        d_b = core.params.avoidance.safe_distance_m
        if self.worker is not None:
            self.worker.submit(own, dets, sector, d_b, centre)
            return
        confirmed = end_sweep(self.tracker, own, dets, sector, d_b)
        self._report(own, core, confirmed, centre, len(dets), reject)

    def _report(
        self,
        own: OwnShip,
        core: VehicleCore,
        confirmed: list[Track] | list[TrackView],
        centre: float,
        detections: int,
        reject: Callable[[str], None],
    ) -> None:
        """A sweep's tracks, once the tracker has them: the contacts, their log and announcements."""
        self.sweeps.append((own.stamp_s, detections, tuple(t.track_id for t in confirmed)))
        tracks = [(t.track_id, t.confirmed, t.misses) for t in self.tracker.tracks]
        log.debug("tracks t=%.1f %s", own.stamp_s, tracks)
        self.contacts = [estimate(t, own_motion(own)) for t in confirmed]
        if self.contact_log is not None:
            ok = self.contact_log.write(
                {
                    "t_s": own.stamp_s,
                    "own": {"north_m": own.north_m, "east_m": own.east_m, "heading_rad": own.heading_rad},
                    "sector_centre_rad": centre,
                    "detections": detections,
                    "contacts": [asdict(e) for e in self.contacts],
                }
            )
            if not ok:
                reject("contact_log_not_finite")
            self.contact_log.flush()
        for e in self.contacts:
            if e.track_id not in self._announced:
                self._announced.add(e.track_id)
                core.announce(
                    f"Contact {e.track_id}: {e.distance_m:.0f} m, {math.degrees(e.bearing_rad) % 360:.0f} deg"
                )

    def drop_contacts(self, core: VehicleCore) -> int:
        """Forget every track (the sonar-loss failsafe's, after its coast): how many there were."""
        n = len(self.tracker.tracks)
        if self.worker is not None:
            self.worker.forget()
            self.tracker = replace(self.tracker, tracks=[], deleted=self.tracker.deleted + n)
        else:
            self.tracker.deleted += n
            self.tracker.tracks.clear()
        self.contacts = core.contacts = []
        return n

    def close(self) -> None:
        if self.worker is not None:
            self.worker.close()
        if self.client is not None:
            self.client.close()
        if self.contact_log is not None:
            self.contact_log.close()
