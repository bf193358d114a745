"""``ukwial campaign``: a Monte Carlo safety campaign of randomised encounters, tracker in the loop.

Each run draws an encounter type (head-on, crossing from starboard or port, overtaking, parallel
closing, 2-5 simultaneous contacts, a manoeuvring contact), its geometry, D_b and the sonar's
detection probability and clutter from its own seed, then runs the autopilot's avoidance with the
tracker in the loop (``ukwial.lab.encounter``, synthetic sector-scan detections). Contacts on collision
courses are placed where the sonar's +-60 deg sector can see them: a contact that stays abaft the
sector's edge is never detected by this sonar, which no avoidance method can fix.

Writes ``DIR/campaign.json`` (every run and the summary), ``DIR/campaign.md`` (the results table)
and ``DIR/campaign.png`` (histograms of CPA / D_b and of the time loss).
"""

from __future__ import annotations

import math
import sys
import traceback
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.avoidance.params import AvoidanceParams
from autopilot.sonar_steering import DEFAULT_STEERING
from drivers import strict_json
from estimation.params import TrackerParams
from sitl.contacts import ContactSpec, Manoeuvre
from sitl.scenario import Scenario, SimSpec, TrackSpec, VehicleStart
from ukwial.lab.consistency import summarise_checks
from ukwial.lab.encounter import SyntheticSonar, nominal_arrival, run_encounter

KINDS = (
    "head_on",
    "crossing_starboard",
    "crossing_port",
    "overtaking",
    "parallel",
    "multiple",
    "manoeuvring",
)
TRACK_M = 350.0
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
        p_detect=float(rng.uniform(0.8, 0.95)), clutter_per_scan=float(rng.uniform(0.0, 2.0))
    )
    sc = Scenario(
        name=f"{kind}-{seed}",
        vehicle=VehicleStart(speed_mps=CRUISE),
        track=TrackSpec([(TRACK_M, 0.0)]),
        sim=SimSpec(duration_s=900.0, seed=seed),
        contacts=contacts,
    )
    return kind, sc, d_b, sonar


Job = tuple[int, float, str, TrackerParams]


def one(job: Job) -> dict[str, Any]:
    seed, nominal, steer, tracker = job
    kind, sc, d_b, sonar = draw(seed)
    sonar = replace(sonar, steer=steer)
    r = run_encounter(
        sc,
        AvoidanceParams(safe_distance_m=d_b),
        feed="tracked",
        sonar=sonar,
        tracker=tracker,
        seed=seed,
        nominal_arrival_s=nominal,
        tick_hz=TICK_HZ,
    )
    return {
        "seed": seed,
        "kind": kind,
        "contacts": len(sc.contacts),
        "d_b_m": round(d_b, 2),
        "cpa_m": round(r.cpa_m, 3),
        "cpa_over_d_b": round(r.cpa_m / d_b, 4),
        "collision": r.collision,
        "time_loss_s": None if r.time_loss_s is None else round(r.time_loss_s, 2),
        "arrived": r.arrival_s is not None,
        "p_detect": round(sonar.p_detect, 3),
        "clutter_per_scan": round(sonar.clutter_per_scan, 3),
        "cpa_checks": r.cpa_checks,
    }


def one_recorded(job: Job) -> dict[str, Any]:
    """``one``, with a run that raises kept as a row of its own (its seed and error) so that one bug
    does not throw away the other runs' results; the summary counts it as a failure."""
    seed = job[0]
    try:
        return one(job)
    except Exception as e:  # any failure of one run is a result of the campaign, kept as a row
        try:
            kind = draw(seed)[0]
        except Exception:  # the draw itself is what raised: the error below says so
            kind = "unknown"
        return {
            "seed": seed,
            "kind": kind,
            "error": f"{type(e).__name__}: {e}",
            "traceback": traceback.format_exc(limit=-3),
        }


def run_campaign(
    out: Path,
    runs: int = 1000,
    seed0: int = 0,
    workers: int = 2,
    steer: str = DEFAULT_STEERING,
    tracker: TrackerParams | None = None,
) -> dict[str, Any]:
    """``steer`` is the sonar sector's steering ([sonar] steer): ``watch``, ``bow`` or ``track``;
    ``tracker`` the tracker's parameters (an autopilot config's [tracker]; the defaults if None)."""
    tracker = tracker or TrackerParams()
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    base = draw(seed0)[1]
    nominal = nominal_arrival(replace(base, contacts=[]), tick_hz=TICK_HZ)
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(workers) as pool:
        jobs = [(seed0 + i, nominal, steer, tracker) for i in range(runs)]
        for row in tqdm(
            pool.map(one_recorded, jobs, chunksize=4), total=runs, desc="campaign", file=sys.stderr
        ):
            rows.append(row)
    summary = summarise(rows)
    summary["sonar_steer"] = steer
    if tracker != TrackerParams():
        summary["tracker"] = asdict(tracker)  # what differs from the defaults, in full
    (out / "campaign.json").write_text(strict_json.dumps({"summary": summary, "runs": rows}, indent=2) + "\n")
    (out / "campaign.md").write_text(table(summary))
    _plot(out, rows)
    print(table(summary))
    return summary


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """A run that raised (a row with ``error``) counts as a failure in every measure: below D_b,
    below 0.8 D_b, not at 0.9 D_b, not arrived. It is not counted as a collision, which it may not
    have been, but its seed is listed under ``errors``."""
    n = len(rows)
    failed = [r for r in rows if "error" in r]
    done = [r for r in rows if "error" not in r]
    ratio = np.array([r["cpa_over_d_b"] for r in done])
    losses = np.array([r["time_loss_s"] for r in done if r["time_loss_s"] is not None])
    per_kind: dict[str, Any] = {}
    for kind in KINDS:
        sub = [r for r in done if r["kind"] == kind]
        errs = sum(r["kind"] == kind for r in failed)
        if sub or errs:
            k = np.array([r["cpa_over_d_b"] for r in sub])
            kl = [r["time_loss_s"] for r in sub if r["time_loss_s"] is not None]
            per_kind[kind] = {
                "runs": len(sub) + errs,
                "errors": errs,
                "below_d_b": int(np.sum(k < 1.0)) + errs,
                "below_0_9_d_b": int(np.sum(k < 0.9)) + errs,
                "collisions": sum(r["collision"] for r in sub),
                "min_cpa_over_d_b": round(float(k.min()), 3) if len(k) else None,
                "time_loss_s_median": round(float(np.median(kl)), 2) if kl else None,
            }

    def fraction(count: int) -> float:
        return round(count / n, 4) if n else 0.0

    return {
        "runs": n,
        "errors": [{"seed": r["seed"], "error": r["error"]} for r in failed],
        "fraction_cpa_below_d_b": fraction(int(np.sum(ratio < 1.0)) + len(failed)),
        "fraction_cpa_below_0_8_d_b": fraction(int(np.sum(ratio < 0.8)) + len(failed)),
        "fraction_cpa_at_least_0_9_d_b": fraction(int(np.sum(ratio >= 0.9))),
        "collisions": sum(r["collision"] for r in done),
        "not_arrived": sum(not r["arrived"] for r in done) + len(failed),
        "min_cpa_over_d_b": round(float(ratio.min()), 3) if len(ratio) else None,
        "time_loss_s": {
            q: round(float(np.percentile(losses, p)), 2)
            for q, p in (("p10", 10), ("p50", 50), ("p90", 90), ("p99", 99), ("max", 100))
        }
        if len(losses)
        else {},
        "cpa_sigma_consistency": summarise_checks([c["z"] for r in done for c in r.get("cpa_checks", [])]),
        "kinds": dict(Counter(r["kind"] for r in rows)),
        "per_kind": per_kind,
    }


def table(s: dict[str, Any]) -> str:
    lines = [
        f"# Safety campaign: {s['runs']} runs, tracker in the loop",
        "",
        "| measure | value |",
        "|---|---|",
        f"| CPA below D_b | {100 * s['fraction_cpa_below_d_b']:.2f} % |",
        f"| CPA below 0.8 D_b | {100 * s['fraction_cpa_below_0_8_d_b']:.2f} % |",
        f"| CPA at least 0.9 D_b | {100 * s['fraction_cpa_at_least_0_9_d_b']:.2f} % (target 99.5 %) |",
        f"| collisions (CPA below the sum of radii) | {s['collisions']} (target 0) |",
        f"| smallest CPA / D_b | {s['min_cpa_over_d_b']} |",
        f"| runs that raised (counted as failures) | {len(s['errors'])} |",
        f"| track not completed | {s['not_arrived']} |",
        "| time loss p10 / p50 / p90 / p99 / max | "
        + " / ".join(f"{v:.1f}" for v in s["time_loss_s"].values())
        + " s |",
        cpa_sigma_row(s["cpa_sigma_consistency"]),
        *(f"| raised: seed {e['seed']} | {e['error'][:120].replace('|', '/')} |" for e in s["errors"]),
        "",
        "| kind | runs | CPA < D_b | CPA < 0.9 D_b | collisions | min CPA / D_b | median time loss |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind, k in s["per_kind"].items():
        lines.append(
            f"| {kind} | {k['runs']} | {k['below_d_b']} | {k['below_0_9_d_b']} | {k['collisions']} | "
            f"{k['min_cpa_over_d_b']} | {k['time_loss_s_median']} s |"
        )
    return "\n".join(lines) + "\n"


def cpa_sigma_row(c: dict[str, Any]) -> str:
    """The table's line for :func:`ukwial.lab.consistency.summarise_checks`."""
    if not c["n"]:
        return "| CPA sigma at manoeuvre starts | n/a (no manoeuvre on a tracked contact) |"
    lo, hi = c["mean_z2_band"]
    return (
        f"| CPA sigma at manoeuvre starts: mean z^2 (95 % band) / mean z / within 1.96 | "
        f"{c['mean_z2']} ({lo}-{hi}) / {c['mean_z']} / {100 * c['fraction_within_1_96']:.1f} % of {c['n']} |"
    )


def _plot(out: Path, rows: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if "error" not in r]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    a1.hist([r["cpa_over_d_b"] for r in rows], bins=60)
    a1.axvline(1.0, color="r", ls="--", label="D_b")
    a1.axvline(0.9, color="orange", ls=":", label="0.9 D_b")
    a1.set_xlabel("CPA / D_b")
    a1.set_ylabel("runs")
    a1.legend()
    a2.hist([r["time_loss_s"] for r in rows if r["time_loss_s"] is not None], bins=60)
    a2.set_xlabel("time loss [s]")
    fig.tight_layout()
    fig.savefig(out / "campaign.png", dpi=100)
    plt.close(fig)
