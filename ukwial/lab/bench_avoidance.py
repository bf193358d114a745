"""``ukwial bench avoidance``: every method on the reference encounters, against a numerical optimum.

Encounters P1-P5 (shared/UKWIAL-MODEL.md) and the paper's manoeuvring contact (``pm``), each run on
the SITL's 3-DOF model with the autopilot's controller (``ukwial.lab.encounter``):

- truth-fed, for every method: ``constrained`` (ours), ``paper`` (the seed's rule: no lead
  compensation, mirrored return), ``paper_lead`` (lead compensation, mirrored return), ``fixed30``
  and ``none``;
- with the tracker in the loop (synthetic sector-scan detections with noise, misses and clutter),
  ours over several seeds;
- ``optimal``: CasADi/IPOPT minimum time of the kinematic reduction (``ukwial.lab.optimal``).

Time loss is measured against the same run without contacts (the optimum: against the track length
at cruise). Writes ``DIR/avoidance.json`` and ``DIR/avoidance.png``.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.avoidance.params import AvoidanceParams
from autopilot.avoidance.registry import METHODS as REGISTRY
from drivers import strict_json
from sitl.scenario import Scenario, packaged_scenario
from ukwial.lab.encounter import EncounterResult, nominal_arrival, run_encounter


@dataclass(frozen=True)
class Reference:
    id: str
    scenario: str
    d_b_m: float
    passing: str = "astern"


REFERENCES = (
    Reference("P1", "p1", 25.0),
    Reference("P2", "p2", 50.0),
    Reference("P3", "p3", 25.0, "ahead"),
    Reference("P4", "p4", 25.0),
    Reference("P5", "p5", 25.0),
    Reference("PM", "pm", 25.0),
)
METHODS = tuple(REGISTRY)
OURS = AvoidanceParams().method  # the default method, run with the tracker in the loop too


def _scenario(ref: Reference) -> Scenario:
    sc = Scenario.load(packaged_scenario(ref.scenario))
    return replace(sc, name=ref.id, sim=replace(sc.sim, duration_s=900.0))


def _params(ref: Reference, method: str, sigma_k: float) -> AvoidanceParams:
    return AvoidanceParams(
        enabled=method != "none",
        method=method,
        safe_distance_m=ref.d_b_m,
        passing=ref.passing,
        sigma_k=sigma_k,
    )


def _job(job: tuple[Reference, str, str, int, float]) -> dict[str, Any]:
    ref, method, feed, seed, nominal = job
    r = run_encounter(
        _scenario(ref),
        _params(ref, method, 0.0 if feed == "truth" else AvoidanceParams().sigma_k),
        feed=feed,
        seed=seed,
        nominal_arrival_s=nominal,
    )
    row = r.row()
    row["encounter"], row["seed"] = ref.id, seed
    return row


def _optimal(ref: Reference) -> tuple[dict[str, Any], EncounterResult, Any]:
    from ukwial.lab.optimal import solve

    sc = _scenario(ref)
    ours = run_encounter(sc, _params(ref, OURS, 0.0), keep_series=True)
    s = ours.series
    o = solve(
        sc.contacts,
        ref.d_b_m,
        sc.track.points[-1],
        sc.vehicle.speed_mps,
        np.array(s["t"]),
        np.array(s["north"]),
        np.array(s["east"]),
        np.array(s["heading"]),
    )
    row = {
        "encounter": ref.id,
        "method": "optimal",
        "feed": "truth",
        "cpa_m": round(o.cpa_m, 3),
        "d_b_m": ref.d_b_m,
        "t_p_s": None,
        "heading_change_deg": round(o.heading_change_deg, 2),
        "time_loss_s": round(o.time_loss_s, 2),
        "solver": o.solver_status,
    }
    return row, ours, o


def run_avoidance_bench(out: Path, seeds: int = 20, workers: int = 2) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    for ref in REFERENCES:
        sc = _scenario(ref)
        if (sc.vehicle.north_m, sc.vehicle.east_m, sc.vehicle.heading_deg) != (0.0, 0.0, 0.0):
            raise ValueError(f"{ref.id}: the optimum assumes the vehicle starts at the origin heading north")
    with ProcessPoolExecutor(workers) as pool:
        nominal = dict(
            zip(
                [r.id for r in REFERENCES],
                pool.map(nominal_arrival, [_scenario(r) for r in REFERENCES]),
                strict=True,
            )
        )
        jobs = [(r, m, "truth", 0, nominal[r.id]) for r in REFERENCES for m in METHODS]
        jobs += [(r, OURS, "tracked", s, nominal[r.id]) for r in REFERENCES for s in range(seeds)]
        rows = list(pool.map(_job, jobs))
        optima = list(pool.map(_optimal, REFERENCES))
    rows += [o[0] for o in optima]
    summary = _summarise(rows)
    result = {"encounters": [r.__dict__ for r in REFERENCES], "rows": rows, "summary": summary}
    (out / "avoidance.json").write_text(strict_json.dumps(result, indent=2) + "\n")
    _plot(out, optima)
    _print(summary)
    return result


def _summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    by = {(r["encounter"], r["method"], r["feed"]): r for r in rows if r.get("seed", 0) == 0}
    out: dict[str, Any] = {}
    for ref in REFERENCES:
        opt = by[(ref.id, "optimal", "truth")]["time_loss_s"]
        ours = by[(ref.id, OURS, "truth")]
        tracked = [r for r in rows if r["encounter"] == ref.id and r["feed"] == "tracked"]
        ent: dict[str, Any] = {
            "d_b_m": ref.d_b_m,
            "optimal_time_loss_s": opt,
            "truth_fed_cpa_minus_d_b_m": round(ours["cpa_m"] - ref.d_b_m, 3),
            "truth_fed_within_1m": ref.d_b_m <= ours["cpa_m"] <= ref.d_b_m + 1.0,
            "tracked_runs": len(tracked),
            "tracked_min_cpa_m": min((r["cpa_m"] for r in tracked), default=None),
            "tracked_all_above_d_b": all(r["cpa_m"] >= ref.d_b_m for r in tracked),
            "tracked_time_loss_s_median": float(
                np.median([r["time_loss_s"] for r in tracked if r["time_loss_s"] is not None])
            )
            if tracked
            else None,
        }
        for m in METHODS:
            r = by[(ref.id, m, "truth")]
            loss = r["time_loss_s"]
            ent[m] = {
                "cpa_m": r["cpa_m"],
                "time_loss_s": loss,
                "over_optimal": None if loss is None or opt <= 0 else round(loss / opt - 1.0, 3),
            }
        out[ref.id] = ent
    return out


def _print(summary: dict[str, Any]) -> None:
    head = f"{'':4} {'D_b':>4} {'opt':>6} | " + " | ".join(f"{m:>18}" for m in METHODS) + " | tracked min CPA"
    print(head)
    for eid, s in summary.items():
        cells = []
        for m in METHODS:
            c = s[m]
            loss = "-" if c["time_loss_s"] is None else f"{c['time_loss_s']:.1f}"
            cells.append(f"{c['cpa_m']:6.1f} m {loss:>6} s")
        print(
            f"{eid:4} {s['d_b_m']:4.0f} {s['optimal_time_loss_s']:6.2f} | "
            + " | ".join(f"{c:>18}" for c in cells)
            + f" | {s['tracked_min_cpa_m']}"
        )


def _plot(out: Path, optima: list[tuple[dict[str, Any], EncounterResult, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 9))
    for ax, (row, ours, opt) in zip(axes.ravel(), optima, strict=False):
        s = ours.series
        ax.plot(s["east"], s["north"], "b-", lw=1.5, label="ours (3-DOF)")
        ax.plot(opt.east, opt.north, "g--", lw=1.2, label="optimal (kinematic)")
        for key in s:
            if key.endswith("_north") and key.startswith("c"):
                cid = key[1:-6]
                ax.plot(s[f"c{cid}_east"], s[key], "r-", lw=1, label="contact")
                k = int(
                    np.argmin(
                        np.hypot(np.array(s[key]) - s["north"], np.array(s[f"c{cid}_east"]) - s["east"])
                    )
                )
                circle = plt.Circle(
                    (s[f"c{cid}_east"][k], s[key][k]), row["d_b_m"], color="r", fill=False, ls=":"
                )
                ax.add_patch(circle)
        ax.set_title(f"{row['encounter']}: D_b {row['d_b_m']:.0f} m, optimum loss {row['time_loss_s']:.1f} s")
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("east [m]")
        ax.set_ylabel("north [m]")
    axes.ravel()[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "avoidance.png", dpi=100)
    plt.close(fig)
