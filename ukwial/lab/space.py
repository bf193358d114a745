"""The encounter space a campaign draws from: its classes, each a named range of geometries.

The default campaign draws the whole space: start bearings all round, own speed 0.5-1.5 m/s, contact
speed 0-1.6 m/s, D_b 15-50 m, detection probability 0.7-0.95 and 0-3 false echoes per sweep. The
classes below split it by the kind of encounter; ``CLASSES`` is the table the report prints. The
draw of the earlier campaigns (collision contacts only where the bow sector sees them) is the class
``sector``, kept so that their figures can be reproduced.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sitl.contacts import ContactSpec, Manoeuvre
from sitl.scenario import Scenario, SimSpec, TrackSpec, VehicleStart
from ukwial.lab.encounter import SyntheticSonar

TRACK_M = 350.0
OWN_SPEEDS = tuple(round(0.5 + 0.05 * i, 2) for i in range(21))  # 0.5-1.5 m/s on a 0.05 grid
MAX_CONTACT_MPS = 1.6


@dataclass(frozen=True)
class EncounterClass:
    """A kind of encounter: the contacts' courses relative to ours, their start bearings and speeds."""

    name: str
    what: str
    count: tuple[int, int] = (1, 1)  # contacts drawn, inclusive
    relative_course_deg: tuple[float, float] = (-180.0, 180.0)  # contact course minus own, drawn
    bearing_deg: tuple[float, float] | None = None  # |start bearing| off our course kept within
    speed_mps: tuple[float, float] = (0.0, MAX_CONTACT_MPS)
    static: bool = False
    manoeuvre_deg: tuple[float, float] | None = None  # a turn of this size, either way, mid-run
    own_mps: tuple[float, float] = (0.5, 1.5)  # our speed, drawn on the 0.05 m/s grid

    def row(self) -> str:
        rel = f"{self.relative_course_deg[0]:.0f} to {self.relative_course_deg[1]:.0f}"
        bear = (
            "all round"
            if self.bearing_deg is None
            else f"{self.bearing_deg[0]:.0f}-{self.bearing_deg[1]:.0f}"
        )
        speed = "0 (static)" if self.static else f"{self.speed_mps[0]:.1f}-{self.speed_mps[1]:.1f}"
        turn = (
            "" if self.manoeuvre_deg is None else f"{self.manoeuvre_deg[0]:.0f}-{self.manoeuvre_deg[1]:.0f}"
        )
        n = f"{self.count[0]}" if self.count[0] == self.count[1] else f"{self.count[0]}-{self.count[1]}"
        return f"| {self.name} | {self.what} | {n} | {rel} | {bear} | {speed} | {turn or '-'} |"


# Courses relative to ours (deg): 180 head-on; +-(20-160) crossing from port (+) or starboard (-)
# as they head across; near 0 overtaking or overtaken. |Start bearing| limits, where a class has one.
CLASSES: tuple[EncounterClass, ...] = (
    EncounterClass("head_on", "reciprocal courses", relative_course_deg=(170.0, 190.0), speed_mps=(0.1, 1.6)),
    EncounterClass("crossing", "from either side at any angle", relative_course_deg=(20.0, 340.0)),
    EncounterClass(
        "abeam",
        "constant bearing 60-120 deg either side",
        relative_course_deg=(20.0, 340.0),
        bearing_deg=(60, 120),
    ),
    EncounterClass(
        "astern",
        "from the quarters and astern",
        relative_course_deg=(-90.0, 90.0),
        bearing_deg=(110, 180),
        own_mps=(0.5, 1.3),
    ),
    EncounterClass(
        "overtaking", "we overtake a slower contact", relative_course_deg=(-15.0, 15.0), speed_mps=(0.0, 0.4)
    ),
    EncounterClass(
        "overtaken",
        "a faster contact from astern",
        relative_course_deg=(-15.0, 15.0),
        bearing_deg=(150, 180),
        own_mps=(0.5, 1.3),
    ),
    EncounterClass("static", "an object on the track", static=True),
    EncounterClass("multiple", "2-5 contacts from any bearing", count=(2, 5)),
    EncounterClass("manoeuvring", "turns 20-60 deg mid-run", manoeuvre_deg=(20.0, 60.0)),
)
CLASS_NAMES = tuple(c.name for c in CLASSES)


def table() -> str:
    """The classes and their ranges, as the report prints them."""
    head = [
        "| class | what | contacts | course off ours (deg) | |start bearing| (deg) | speed (m/s) | turn |",
        "|---|---|---|---|---|---|---|",
    ]
    common = (
        "All classes: own speed 0.5-1.5 m/s, D_b 15-50 m, detection probability 0.7-0.95, "
        "0-3 false echoes per sweep, contacts on collision courses (miss inside D_b / 2) at 100-260 s."
    )
    return "\n".join([*head, *(c.row() for c in CLASSES), "", common]) + "\n"


def _collision(
    rng: np.random.Generator, cls: EncounterClass, cid: int, own_mps: float, d_b: float
) -> ContactSpec:
    """A contact of ``cls`` that reaches our track point at t_c missing by less than D_b / 2."""
    for _ in range(2000):
        t_c = float(rng.uniform(100.0, 260.0))
        speed = 0.0 if cls.static else float(rng.uniform(*cls.speed_mps))
        rel = float(rng.uniform(*cls.relative_course_deg))
        if cls.name == "overtaken":
            speed = float(rng.uniform(own_mps + 0.2, MAX_CONTACT_MPS))
        course = math.radians(rel)
        miss_n, miss_e = rng.uniform(-0.5, 0.5, 2) * d_b
        pn, pe = own_mps * t_c + miss_n, miss_e
        n0, e0 = pn - speed * math.cos(course) * t_c, pe - speed * math.sin(course) * t_c
        bearing = abs(math.degrees(math.atan2(e0, n0)))
        if cls.bearing_deg is not None and not cls.bearing_deg[0] <= bearing <= cls.bearing_deg[1]:
            continue
        if math.hypot(n0, e0) < max(2.0 * d_b, 40.0) or n0 > TRACK_M:
            continue  # a contact inside twice D_b at the start, or beyond the track's end, is not this class
        return ContactSpec(cid, n0, e0, math.degrees(course) % 360, speed, float(rng.uniform(0.5, 2.0)))
    raise RuntimeError(f"no {cls.name} geometry drawn")


@dataclass(frozen=True)
class Draw:
    """One campaign run's encounter: its class, scenario, D_b, own speed and sonar."""

    kind: str
    scenario: Scenario
    d_b_m: float
    own_mps: float
    sonar: SyntheticSonar


def draw_class(seed: int, cls: EncounterClass, schedule: str = "survey") -> Draw:
    rng = np.random.default_rng(seed)
    own = float(rng.choice([v for v in OWN_SPEEDS if cls.own_mps[0] <= v <= cls.own_mps[1]]))
    d_b = float(rng.uniform(15.0, 50.0))
    count = int(rng.integers(cls.count[0], cls.count[1] + 1))
    contacts = [_collision(rng, cls, i + 1, own, d_b) for i in range(count)]
    if cls.manoeuvre_deg is not None:
        c = contacts[0]
        turn = float(rng.choice([-1.0, 1.0]) * rng.uniform(*cls.manoeuvre_deg))
        m = Manoeuvre(float(rng.uniform(30.0, 100.0)), course_deg=(c.course_deg + turn) % 360)
        contacts[0] = replace(c, manoeuvres=[m])
    sonar = SyntheticSonar(
        p_detect=float(rng.uniform(0.7, 0.95)),
        clutter_per_scan=float(rng.uniform(0.0, 3.0)),
        schedule=schedule,
    )
    sc = Scenario(
        name=f"{cls.name}-{seed}",
        vehicle=VehicleStart(speed_mps=own),
        track=TrackSpec([(TRACK_M, 0.0)]),
        sim=SimSpec(duration_s=round(2.0 * TRACK_M / own + 400.0), seed=seed),
        contacts=contacts,
    )
    return Draw(cls.name, sc, d_b, own, sonar)
