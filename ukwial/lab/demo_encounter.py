"""The demo's encounter summary and figures, in the manner of the seed paper's Figs. 2-9.

From the truth log and the autopilot's cycles of an in-process run: the contact's and the own
vehicle's trajectories with the safe circle at the closest approach (Figs. 6, 8); the distance D and
its rate (Figs. 3, 4); the bearing N, its rate and the advanced-bearing rates (Figs. 3, 4); the
control signal (the yaw-rate command over the limit) and the yaw moment (Figs. 5, 7, 9).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.avoidance.types import Phase
from ukwial.lab.encounter import prediction_row


def _truth_arrays(truth: list[dict[str, Any]], cid: int) -> dict[str, np.ndarray]:
    t = np.array([s["t_s"] for s in truth])
    on = np.array([s["own"]["north_m"] for s in truth])
    oe = np.array([s["own"]["east_m"] for s in truth])
    c = [next(x for x in s["contacts"] if x["id"] == cid) for s in truth]
    cn = np.array([x["north_m"] for x in c])
    ce = np.array([x["east_m"] for x in c])
    return {"t": t, "on": on, "oe": oe, "cn": cn, "ce": ce, "D": np.hypot(cn - on, ce - oe)}


def summary(
    truth: list[dict[str, Any]],
    cycles: list[Any],
    d_b_m: float,
    track: list[tuple[float, float]],
    arrival_s: float | None,
    nominal_arrival_s: float | None,
) -> dict[str, Any]:
    ids = sorted({c["id"] for s in truth for c in s["contacts"]})
    contacts = []
    for cid in ids:
        a = _truth_arrays(truth, cid)
        k = int(np.argmin(a["D"]))
        contacts.append(
            {"id": cid, "cpa_m": round(float(a["D"][k]), 3), "d_b_m": d_b_m, "t_cpa_s": float(a["t"][k])}
        )
    phases = [(c.stamp_s, c.avoidance.phase) for c in cycles if c.avoidance is not None]
    t0 = next((t for t, p in phases if p != Phase.TRACK), None)
    tp = None
    if t0 is not None:
        after_turn = [t for t, p in phases if t > t0 and p != Phase.TURN]
        tp = after_turn[0] - t0 if after_turn else None
    course = math.atan2(track[0][1], track[0][0]) if track else 0.0
    heading = [s["own"]["heading_rad"] for s in truth if t0 is not None and s["t_s"] >= t0]
    change = max((abs(math.remainder(h - course, 2 * math.pi)) for h in heading), default=0.0)
    predicted = next((c.avoidance.prediction for c in cycles if c.avoidance and c.avoidance.prediction), None)
    return {
        "contacts": contacts,
        "t0_s": t0,
        "t_p_s": None if tp is None else round(tp, 2),
        "heading_change_deg": round(math.degrees(change), 2),
        "time_loss_s": None
        if arrival_s is None or nominal_arrival_s is None
        else round(arrival_s - nominal_arrival_s, 2),
        "arrival_s": arrival_s,
        "predicted": prediction_row(predicted),
    }


def plot(
    truth: list[dict[str, Any]],
    cycles: list[Any],
    estimates: list[tuple[float, list[Any]]],
    d_b_m: float,
    yaw_rate_limit_dps: float,
    out: Path,
) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ids = sorted({c["id"] for s in truth for c in s["contacts"]})
    files = []
    fig, ax = plt.subplots(figsize=(7, 7))
    for cid in ids:
        a = _truth_arrays(truth, cid)
        k = int(np.argmin(a["D"]))
        ax.plot(a["ce"], a["cn"], "r-", lw=1.2, label=f"contact {cid}")
        ax.add_patch(plt.Circle((a["ce"][k], a["cn"][k]), d_b_m, color="r", fill=False, ls=":"))
        ax.plot([a["oe"][k], a["ce"][k]], [a["on"][k], a["cn"][k]], "k:", lw=0.8)
    a = _truth_arrays(truth, ids[0])
    ax.plot(a["oe"], a["on"], "b-", lw=1.5, label="own vehicle")
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(f"trajectories; safe circle D_b = {d_b_m:.0f} m at the closest approach")
    fig.savefig(out / "encounter_trajectories.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append("encounter_trajectories.png")

    # Estimates of the first contact seen (the tracker's ids differ from the truth's).
    est = [(t, e[0]) for t, e in estimates if e]
    a = _truth_arrays(truth, ids[0])
    t = a["t"]
    bearing = np.unwrap(np.arctan2(a["ce"] - a["oe"], a["cn"] - a["on"]))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    a1.plot(t, a["D"], "k-", label="D (truth)")
    if est:
        a1.plot([x[0] for x in est], [x[1].distance_m for x in est], "b.", ms=2, label="D (estimate)")
    a1.axhline(d_b_m, color="r", ls=":", label="D_b")
    a1.set_ylabel("D [m]")
    a1.legend()
    a1.grid(True, alpha=0.3)
    a2.plot(t, np.gradient(a["D"], t), "k-", label="dD/dt (truth)")
    if est:
        a2.plot([x[0] for x in est], [x[1].range_rate_mps for x in est], "b.", ms=2, label="dD/dt (estimate)")
    a2.set_ylabel("dD/dt [m/s]")
    a2.set_xlabel("t [s]")
    a2.legend()
    a2.grid(True, alpha=0.3)
    fig.savefig(out / "encounter_distance.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append("encounter_distance.png")

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    a1.plot(t, np.degrees(bearing) % 360, "k-", label="N (truth)")
    if est:
        a1.plot(
            [x[0] for x in est],
            [math.degrees(x[1].bearing_rad) % 360 for x in est],
            "b.",
            ms=2,
            label="N (est.)",
        )
    a1.set_ylabel("N [deg]")
    a1.legend()
    a1.grid(True, alpha=0.3)
    a2.plot(t, np.degrees(np.gradient(bearing, t)), "k-", lw=1, label="dN/dt (truth)")
    if est:
        n1, n2, te = [], [], []
        for tt, e in est:
            if e.distance_m > d_b_m:
                # Eqs. (8)-(9) from the estimated D, dD/dt and dN/dt.
                k = d_b_m * e.range_rate_mps / (e.distance_m * math.sqrt(e.distance_m**2 - d_b_m**2))
                n1.append(math.degrees(e.bearing_rate_radps + k))
                n2.append(math.degrees(e.bearing_rate_radps - k))
                te.append(tt)
        a2.plot(te, n1, "g.", ms=2, label="dN1/dt (pass ahead)")
        a2.plot(te, n2, "m.", ms=2, label="dN2/dt (pass astern)")
    a2.axhline(0.0, color="k", lw=0.5)
    a2.set_ylabel("rate [deg/s]")
    a2.set_xlabel("t [s]")
    a2.legend(fontsize=8)
    a2.grid(True, alpha=0.3)
    fig.savefig(out / "encounter_bearing.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append("encounter_bearing.png")

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ct = [c.stamp_s for c in cycles]
    r_truth = [math.degrees(s["own"]["r_radps"]) / yaw_rate_limit_dps for s in truth]
    a1.plot([s["t_s"] for s in truth], r_truth, "k-", lw=1, label="yaw rate / limit (truth)")
    phase = [list(Phase).index(c.avoidance.phase) if c.avoidance else 0 for c in cycles]
    a1.step(ct, phase, "c-", lw=1, where="post", label="phase (0 track, 1 turn, 2 closing, 3 return)")
    a1.set_ylabel("control signal u")
    a1.legend(fontsize=8)
    a1.grid(True, alpha=0.3)
    a2.plot(ct, [float(c.wrench_demand[2]) for c in cycles], "b-", lw=1, label="yaw moment demand N")
    a2.set_ylabel("N [N m]")
    a2.set_xlabel("t [s]")
    a2.legend()
    a2.grid(True, alpha=0.3)
    fig.savefig(out / "encounter_control.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append("encounter_control.png")
    return files
