"""``ukwial campaign``: a Monte Carlo safety campaign of randomised encounters, tracker in the loop.

Each run draws an encounter of a class (``ukwial.lab.space``: the whole space by default, or the
earlier campaigns' ``sector`` draw), its geometry, own speed, D_b and the sonar's detection
probability and clutter from its own seed, then runs the autopilot's avoidance with the tracker in
the loop (``ukwial.lab.encounter``, synthetic detections on the sonar's schedule). Each run is judged
against the oracle (``ukwial.lab.oracle``): a shortfall below D_b is "feasible and missed" when some
manoeuvre from the sensor's earliest confirmation kept D_b, else "beyond the sensor".

Writes ``DIR/campaign.json`` (every run and the summary), ``DIR/campaign.md`` (the results table)
and ``DIR/campaign.png`` (histograms of CPA / D_b and of the time loss).
"""

from __future__ import annotations

import math
import sys
import traceback
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.avoidance.params import AvoidanceParams
from autopilot.sonar_steering import DEFAULT_STEERING
from drivers import strict_json
from estimation.params import TrackerParams
from ukwial.lab.campaign_oracle import oracle_table, summarise_oracle
from ukwial.lab.companion_feed import LinkModel
from ukwial.lab.consistency import summarise_checks
from ukwial.lab.encounter import nominal_arrival, run_encounter
from ukwial.lab.oracle import first_leg_frame, judge
from ukwial.lab.space import CLASS_NAMES, CLASSES, OWN_SPEEDS, TRACK_M, Draw, draw_class
from ukwial.lab.space import table as space_table
from ukwial.lab.space_sector import KINDS
from ukwial.lab.space_sector import draw as draw_sector

TICK_HZ = 10.0  # control and physics step of the campaign's runs (the benchmark runs at 25 Hz)
SPACES = ("whole", "sector")


@dataclass(frozen=True)
class Job:
    seed: int
    nominal_s: dict[float, float]  # arrival on the undisturbed track, by own speed
    steer: str = DEFAULT_STEERING
    tracker: TrackerParams = field(default_factory=TrackerParams)
    space: str = "whole"
    schedule: str | None = None  # the sonar's; None: the space's ("survey" whole, "sector" sector)
    feed: str = "tracked"  # or "companion": the avoidance off board over ``link``
    link: LinkModel = field(default_factory=LinkModel)


def draw_job(job: Job) -> Draw:
    """The run's encounter: of class ``seed`` mod the classes, in the job's space."""
    if job.space == "sector":
        kind, sc, d_b, sonar = draw_sector(job.seed)
        d = Draw(kind, sc, d_b, sc.vehicle.speed_mps, sonar)
    elif job.space == "whole":
        d = draw_class(job.seed, CLASSES[job.seed % len(CLASSES)])
    else:
        raise ValueError(f"campaign space must be one of {', '.join(SPACES)}, not {job.space!r}")
    sonar = replace(d.sonar, steer=job.steer)
    if job.schedule is not None:
        sonar = replace(sonar, schedule=job.schedule)
    return replace(d, sonar=sonar)


def one(job: Job) -> dict[str, Any]:
    d = draw_job(job)
    return run_row(d, job.seed, job.tracker, job.nominal_s[d.own_mps], job.feed, job.link)


def run_row(
    d: Draw,
    seed: int,
    tracker: TrackerParams,
    nominal_s: float,
    feed: str = "tracked",
    link: LinkModel | None = None,
) -> dict[str, Any]:
    """One run of ``d`` and its campaign row, judged by the oracle on the scenario's first leg."""
    sc, d_b, sonar = d.scenario, d.d_b_m, d.sonar
    r = run_encounter(
        sc,
        AvoidanceParams(safe_distance_m=d_b),
        feed=feed,
        sonar=sonar,
        tracker=tracker,
        seed=seed,
        nominal_arrival_s=nominal_s,
        tick_hz=TICK_HZ,
        cruise_mps=d.own_mps,
        link=link,
    )
    contacts, leg_m = first_leg_frame(sc)
    o = judge(contacts, d.own_mps, d_b, sonar, tracker.threat_min_hits, leg_m)
    return {
        "seed": seed,
        "feed": feed,
        "kind": d.kind,
        "contacts": len(sc.contacts),
        "own_mps": d.own_mps,
        "d_b_m": round(d_b, 2),
        "cpa_m": round(r.cpa_m, 3),
        "cpa_over_d_b": round(r.cpa_m / d_b, 4),
        "collision": r.collision,
        "time_loss_s": None if r.time_loss_s is None else round(r.time_loss_s, 2),
        "arrived": r.arrival_s is not None,
        "p_detect": round(sonar.p_detect, 3),
        "clutter_per_scan": round(sonar.clutter_per_scan, 3),
        "schedule": sonar.schedule,
        "cpa_checks": r.cpa_checks,
        "start_bearing_deg": {
            str(c.id): round(math.degrees(math.atan2(c.east_m, c.north_m)) % 360, 1) for c in contacts
        },
        "confirmed_s": {str(k): round(v, 2) for k, v in r.confirmed_s.items()},
        "oracle": o.row(),
        **verdict(r.cpa_m, d_b, o.largest_cpa_m, o.feasible),
    }


def verdict(cpa_m: float, d_b: float, largest_m: float, feasible: bool) -> dict[str, Any]:
    """A run against the oracle: D_b kept; or short of it, "feasible and missed" when some manoeuvre
    of the oracle's kept it, "beyond the sensor" when none did, with the margin of each."""
    if cpa_m >= d_b:
        return {"verdict": "kept", "margin_m": round(cpa_m - d_b, 2)}
    if feasible:
        return {"verdict": "feasible and missed", "margin_m": round(cpa_m - d_b, 2)}
    return {
        "verdict": "beyond the sensor",
        "margin_m": round(cpa_m - d_b, 2),
        "of_largest_cpa": round(cpa_m / largest_m, 3) if largest_m > 0 else None,
    }


def one_recorded(job: Job) -> dict[str, Any]:
    """``one``, with a run that raises kept as a row of its own (its seed and error) so that one bug
    does not throw away the other runs' results; the summary counts it as a failure."""
    seed = job.seed
    try:
        return one(job)
    except Exception as e:  # any failure of one run is a result of the campaign, kept as a row
        try:
            kind = draw_job(replace(job, steer=DEFAULT_STEERING, schedule=None)).kind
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
    space: str = "whole",
    schedule: str | None = None,
    feed: str = "tracked",
    link: LinkModel | None = None,
) -> dict[str, Any]:
    """``steer`` is the sonar sector's steering ([sonar] steer): ``watch``, ``bow`` or ``track``;
    ``tracker`` the tracker's parameters (an autopilot config's [tracker]; the defaults if None);
    ``space`` the encounters drawn (``whole``, or the earlier campaigns' ``sector``); ``schedule``
    the sonar's ([sonar] schedule; None: the space's); ``feed`` ``tracked`` (onboard) or
    ``companion`` (off board over ``link``, ``ukwial.lab.companion_feed``)."""
    link = link or LinkModel()
    tracker = tracker or TrackerParams()
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    nominal = nominal_arrivals(space, seed0)
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(workers) as pool:
        jobs = [Job(seed0 + i, nominal, steer, tracker, space, schedule, feed, link) for i in range(runs)]
        for row in tqdm(
            pool.map(one_recorded, jobs, chunksize=4), total=runs, desc="campaign", file=sys.stderr
        ):
            rows.append(row)
    summary = summarise(rows)
    summary["space"] = space
    summary["sonar_steer"] = steer
    summary["feed"] = feed
    if feed == "companion":
        summary["link"] = asdict(link)
    if tracker != TrackerParams():
        summary["tracker"] = asdict(tracker)  # what differs from the defaults, in full
    (out / "campaign.json").write_text(strict_json.dumps({"summary": summary, "runs": rows}, indent=2) + "\n")
    (out / "campaign.md").write_text(table(summary))
    _plot(out, rows)
    print(table(summary))
    return summary


def nominal_arrivals(space: str, seed0: int) -> dict[float, float]:
    """The undisturbed run's arrival for every own speed the space draws."""
    base = draw_job(Job(seed0, {}, space=space)).scenario
    speeds = OWN_SPEEDS if space == "whole" else (base.vehicle.speed_mps,)
    out = {}
    for v in speeds:
        sc = replace(base, contacts=[], vehicle=replace(base.vehicle, speed_mps=v))
        sc = replace(sc, sim=replace(sc.sim, duration_s=round(2.0 * TRACK_M / v + 400.0)))
        out[v] = nominal_arrival(sc, tick_hz=TICK_HZ, cruise_mps=v)
    return out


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
    for kind in (*KINDS, *CLASS_NAMES):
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
        "oracle": summarise_oracle(done),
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
    text = "\n".join(lines) + "\n" + oracle_table(s["oracle"])
    if s.get("space") == "whole":
        text += "\n## The classes drawn\n\n" + space_table()
    return text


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
