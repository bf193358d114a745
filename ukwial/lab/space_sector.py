"""The class ``sector``: the encounters the campaigns drew before the whole space (issue 24), kept
so that their figures can be reproduced: head-on, crossing from starboard or port, overtaking,
parallel closing, 2-5 simultaneous contacts and a manoeuvring contact, own speed 1.0 m/s, D_b
15-35 m. Contacts on collision courses are placed where the sonar's +-60 deg sector can see them.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from sitl.contacts import ContactSpec, Manoeuvre
from sitl.scenario import Scenario, SimSpec, TrackSpec, VehicleStart
from ukwial.lab.encounter import SyntheticSonar

TRACK_M = 350.0
KINDS = (
    "head_on",
    "crossing_starboard",
    "crossing_port",
    "overtaking",
    "parallel",
    "multiple",
    "manoeuvring",
)
CRUISE = 1.0
# With a 120 m sonar, 8.1 s sweeps and 4-of-5 confirmation a contact is confirmed about 40 s after it
# comes into range; closing faster than this it would be confirmed inside about 50 m, too late for
# the larger safe distances whatever the manoeuvre.
MAX_CLOSING_MPS = 1.8
TICK_HZ = 10.0  # control and physics step of the campaign's runs (the benchmark runs at 25 Hz)


def _collision_contact(
    rng: np.random.Generator, cid: int, d_b: float, side: float | None = None, t_c: float | None = None
) -> ContactSpec:
    """A contact on a (near) collision course: it reaches the own track point at t_c, missing by less
    than D_b / 2, from a bearing the sonar's sector covers."""
    for _ in range(200):
        t_c = t_c if t_c is not None else float(rng.uniform(110.0, 200.0))
        s = side if side is not None else float(rng.choice([-1.0, 1.0]))
        speed = float(rng.uniform(0.4, 1.5))
        course = math.radians(180.0 + s * rng.uniform(20.0, 160.0))  # heading across, from side s
        miss_n, miss_e = rng.uniform(-0.5, 0.5, 2) * d_b
        pn, pe = CRUISE * t_c + miss_n, miss_e
        n0, e0 = pn - speed * math.cos(course) * t_c, pe - speed * math.sin(course) * t_c
        bearing = math.degrees(math.atan2(e0, n0))
        closing = math.hypot(speed * math.cos(course) - CRUISE, speed * math.sin(course))
        if abs(bearing) < 50.0 and math.hypot(n0, e0) > 110.0 and closing <= MAX_CLOSING_MPS:
            return ContactSpec(cid, n0, e0, math.degrees(course) % 360, speed, float(rng.uniform(0.5, 2.0)))
    raise RuntimeError("no visible collision geometry drawn")


def draw(seed: int) -> tuple[str, Scenario, float, SyntheticSonar]:
    rng = np.random.default_rng(seed)
    kind = KINDS[seed % len(KINDS)]
    d_b = float(rng.uniform(15.0, 35.0))
    contacts: list[ContactSpec] = []
    if kind == "head_on":
        speed = float(rng.uniform(0.2, 0.7))
        course = 180.0 + float(rng.uniform(-5, 5))
        t_c = float(rng.uniform(110.0, 160.0))
        n0 = CRUISE * t_c - speed * math.cos(math.radians(course)) * t_c
        e0 = float(rng.uniform(-0.5, 0.5)) * d_b - speed * math.sin(math.radians(course)) * t_c
        contacts.append(ContactSpec(1, n0, e0, course % 360, speed, float(rng.uniform(0.5, 2.0))))
    elif kind in ("crossing_starboard", "crossing_port"):
        contacts.append(_collision_contact(rng, 1, d_b, 1.0 if kind == "crossing_starboard" else -1.0))
    elif kind == "overtaking":
        # Ahead inside the sonar's range from the start: far enough ahead that the sonar has the
        # sweeps it needs to confirm it (a contact appearing 60 m ahead with D_b = 35 m gives the
        # tracker three sweeps, which no confirmation logic can promise at P_d = 0.8).
        contacts.append(
            ContactSpec(
                1,
                float(rng.uniform(90.0, 115.0)),
                float(rng.uniform(-0.4, 0.4)) * d_b,
                float(rng.uniform(-10.0, 10.0)) % 360,
                float(rng.uniform(0.1, 0.5)),
                float(rng.uniform(0.5, 2.0)),
            )
        )
    elif kind == "parallel":
        # Converging from ahead at a shallow angle, slower than us: a slow, constant-bearing closing.
        side = float(rng.choice([-1.0, 1.0]))
        t_c = float(rng.uniform(180.0, 260.0))
        speed = float(rng.uniform(0.3, 0.7))
        course = math.radians(-side * rng.uniform(15.0, 40.0))
        pn, pe = CRUISE * t_c, float(rng.uniform(-0.4, 0.4)) * d_b
        n0, e0 = pn - speed * math.cos(course) * t_c, pe - speed * math.sin(course) * t_c
        contacts.append(
            ContactSpec(1, n0, e0, math.degrees(course) % 360, speed, float(rng.uniform(0.5, 2.0)))
        )
    elif kind == "multiple":
        count = int(rng.integers(2, 6))
        for i in range(count):
            contacts.append(_collision_contact(rng, i + 1, d_b, t_c=float(rng.uniform(100.0, 230.0))))
    else:
        c = _collision_contact(rng, 1, d_b)
        turn = float(rng.choice([-1.0, 1.0]) * rng.uniform(20.0, 45.0))
        m = Manoeuvre(float(rng.uniform(30.0, 100.0)), course_deg=(c.course_deg + turn) % 360)
        contacts.append(replace(c, manoeuvres=[m]))
    sonar = SyntheticSonar(
        p_detect=float(rng.uniform(0.8, 0.95)),
        clutter_per_scan=float(rng.uniform(0.0, 2.0)),
        schedule="sector",
    )
    sc = Scenario(
        name=f"{kind}-{seed}",
        vehicle=VehicleStart(speed_mps=CRUISE),
        track=TrackSpec([(TRACK_M, 0.0)]),
        sim=SimSpec(duration_s=900.0, seed=seed),
        contacts=contacts,
    )
    return kind, sc, d_b, sonar
