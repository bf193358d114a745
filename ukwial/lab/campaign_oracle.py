"""The campaign's runs judged against the oracle (``ukwial.lab.oracle``): what the sensor allowed."""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any

import numpy as np

FEASIBLE_KEPT_TARGET = 0.995
OF_LARGEST_TARGET = 0.9
BIN_DEG = 30


def summarise_oracle(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The oracle's measures over the runs that finished (rows with ``oracle``)."""
    rows = [r for r in rows if "oracle" in r]
    feasible = [r for r in rows if r["oracle"]["feasible"]]
    beyond = [r for r in rows if not r["oracle"]["feasible"]]
    kept = [r for r in feasible if r["cpa_over_d_b"] >= 1.0]
    of_largest = [
        r["cpa_m"] / r["oracle"]["largest_cpa_m"] for r in beyond if (r["oracle"]["largest_cpa_m"] or 0) > 0
    ]
    short = [r for r in feasible if r["cpa_over_d_b"] < 1.0] + [
        r
        for r in beyond
        if (r["oracle"]["largest_cpa_m"] or 0) > 0
        and r["cpa_m"] < OF_LARGEST_TARGET * r["oracle"]["largest_cpa_m"]
    ]
    losses: dict[str, list[float]] = defaultdict(list)
    for r in feasible:
        if r["time_loss_s"] is not None and r["oracle"]["min_time_loss_s"] is not None:
            losses[r["kind"]].append(r["time_loss_s"] - r["oracle"]["min_time_loss_s"])
    return {
        "feasible_runs": len(feasible),
        "feasible_kept": len(kept),
        "fraction_feasible_kept": round(len(kept) / len(feasible), 4) if feasible else None,
        "beyond_runs": len(beyond),
        "beyond_at_0_9_of_largest": int(sum(v >= OF_LARGEST_TARGET for v in of_largest)),
        "excess_time_loss_s": {
            k: {
                "runs": len(v),
                "p50": round(float(np.median(v)), 1),
                "p90": round(float(np.percentile(v, 90)), 1),
            }
            for k, v in sorted(losses.items())
        },
        "shortfalls": [
            {
                "seed": r["seed"],
                "kind": r["kind"],
                "verdict": r["verdict"],
                "cpa_m": r["cpa_m"],
                "d_b_m": r["d_b_m"],
                "largest_cpa_m": r["oracle"]["largest_cpa_m"],
                "margin_m": r["margin_m"],
                "oracle_start_s": r["oracle"]["start_s"],
            }
            for r in sorted(short, key=lambda r: r["seed"])
        ],
        "confirmed_in_time_by_bearing": confirmed_in_time(rows),
    }


def confirmed_in_time(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per 30 deg bin of start bearing (clockwise from our course): of the threats some manoeuvre
    could still avoid, how many the tracker confirmed before the oracle's latest start, and how many
    the oracle's own confirmation (the median luck of the draw's detection probability) had by then."""
    bins: dict[int, list[tuple[bool, bool]]] = defaultdict(list)
    for r in rows:
        o = r["oracle"]
        for cid, latest in o["latest_start_s"].items():
            if latest is None:
                continue
            ours = r.get("confirmed_s", {}).get(cid)
            sensor = o["confirm_s"].get(cid)
            b = int((r["start_bearing_deg"][cid] % 360) // BIN_DEG) * BIN_DEG  # 359.96 rounds to 360.0
            bins[b].append((ours is not None and ours <= latest, sensor is not None and sensor <= latest))
    return {
        f"{b:03d}-{b + BIN_DEG:03d}": {
            "threats": len(v),
            "tracker": round(sum(a for a, _ in v) / len(v), 3),
            "sensor": round(sum(s for _, s in v) / len(v), 3),
        }
        for b, v in sorted(bins.items())
    }


def oracle_table(o: dict[str, Any]) -> str:
    """The report's section on the oracle."""
    f = o["fraction_feasible_kept"]
    lines = [
        "",
        "## Against what the sensor allowed (the oracle)",
        "",
        "| measure | value |",
        "|---|---|",
        f"| runs the oracle calls feasible | {o['feasible_runs']} |",
        f"| of them, CPA >= D_b | {o['feasible_kept']} ({_pct(f)}; target 99.5 %) |",
        f"| runs beyond the sensor | {o['beyond_runs']} |",
        f"| of them, CPA >= 0.9 of the oracle's largest | {o['beyond_at_0_9_of_largest']} |",
        "",
        "| class | feasible runs arrived | time loss over the oracle's least, p50 / p90 |",
        "|---|---|---|",
        *(f"| {k} | {v['runs']} | {v['p50']} / {v['p90']} s |" for k, v in o["excess_time_loss_s"].items()),
        "",
        "| start bearing (deg) | threats avoidable | confirmed before the latest start: tracker / sensor |",
        "|---|---|---|",
        *(
            f"| {k} | {v['threats']} | {100 * v['tracker']:.0f} % / {100 * v['sensor']:.0f} % |"
            for k, v in o["confirmed_in_time_by_bearing"].items()
        ),
        "",
        "| shortfall: seed | class | verdict | CPA / D_b (m) | oracle's largest CPA | margin | start (s) |",
        "|---|---|---|---|---|---|---|",
        *(
            f"| {s['seed']} | {s['kind']} | {s['verdict']} | {s['cpa_m']:.1f} / {s['d_b_m']:.1f} | "
            f"{_m(s['largest_cpa_m'])} | {s['margin_m']:+.1f} m | {_m(s['oracle_start_s'])} |"
            for s in o["shortfalls"]
        ),
    ]
    return "\n".join(lines) + "\n"


def _pct(f: float | None) -> str:
    return "n/a" if f is None else f"{100 * f:.2f} %"


def _m(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.1f}"
