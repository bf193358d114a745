"""``ukwial compare DIR DIR ...``: campaigns side by side (a seed block and a held-out one), by class;
and, when they differ in feed (on board or companion), the issue's measures feed beside feed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from drivers import strict_json


def _by_class(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for kind in sorted({r["kind"] for r in rows}):
        sub = [r for r in rows if r["kind"] == kind and "error" not in r]
        feasible = [r for r in sub if r["oracle"]["feasible"]]
        beyond = [r for r in sub if not r["oracle"]["feasible"]]
        excess = [
            r["time_loss_s"] - r["oracle"]["min_time_loss_s"]
            for r in feasible
            if r["time_loss_s"] is not None and r["oracle"]["min_time_loss_s"] is not None
        ]
        out[kind] = {
            "runs": len(sub),
            "collisions": sum(r["collision"] for r in sub),
            "feasible": len(feasible),
            "feasible_kept": sum(r["cpa_over_d_b"] >= 1.0 for r in feasible),
            "beyond": len(beyond),
            "beyond_at_0_9": sum(
                r["cpa_m"] >= 0.9 * r["oracle"]["largest_cpa_m"]
                for r in beyond
                if r["oracle"]["largest_cpa_m"]
            ),
            "excess_p50": round(float(np.median(excess)), 1) if excess else None,
            "excess_p90": round(float(np.percentile(excess, 90)), 1) if excess else None,
        }
    return out


def compare(dirs: list[Path]) -> str:
    """The markdown table: per class and campaign, collisions, the feasible runs kept, the runs beyond
    the sensor at 0.9 of the oracle's largest CPA, and the time lost over the oracle's least."""
    loaded = [strict_json.loads((d / "campaign.json").read_text()) for d in dirs]
    tables = [_by_class(c["runs"]) for c in loaded]
    names = [
        f"{d.name} (seeds {c['runs'][0]['seed']}-{c['runs'][-1]['seed']})"
        for d, c in zip(dirs, loaded, strict=True)
    ]
    lines = [
        "| class | campaign | runs | collisions | feasible: kept | beyond: at 0.9 of largest | "
        "time loss over the oracle's p50 / p90 |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind in sorted({k for t in tables for k in t}):
        for name, t in zip(names, tables, strict=True):
            k = t.get(kind)
            if k is None:
                continue
            lines.append(
                f"| {kind} | {name} | {k['runs']} | {k['collisions']} | "
                f"{k['feasible_kept']} of {k['feasible']} | {k['beyond_at_0_9']} of {k['beyond']} | "
                f"{k['excess_p50']} / {k['excess_p90']} s |"
            )
    for name, c in zip(names, loaded, strict=True):
        o = c["summary"]["oracle"]
        f = o["fraction_feasible_kept"]
        lines.append(
            f"| all | {name} | {c['summary']['runs']} | {c['summary']['collisions']} | "
            f"{o['feasible_kept']} of {o['feasible_runs']} ({'-' if f is None else f'{100 * f:.1f} %'}) | "
            f"{o['beyond_at_0_9_of_largest']} of {o['beyond_runs']} | - |"
        )
    if len({c["summary"].get("feed", "tracked") for c in loaded}) > 1:
        lines += ["", *feeds(names, loaded)]
    return "\n".join(lines) + "\n"


def _feed_name(summary: dict[str, Any]) -> str:
    feed = summary.get("feed", "tracked")
    if feed != "companion":
        return "on board"
    k = summary["link"]
    return f"companion, {k['setpoint_rate_hz']:g} Hz, {1000 * k['latency_s']:g} ms, loss {k['loss']:g}"


def feeds(names: list[str], loaded: list[dict[str, Any]]) -> list[str]:
    """The avoidance on board and off board: CPA at least 0.9 D_b and the time-loss percentiles, each
    campaign against the first; the runs of the same seed whose 0.9 D_b verdict differs."""
    base = loaded[0]["summary"]
    by_seed = {r["seed"]: r for r in loaded[0]["runs"] if "error" not in r}
    lines = [
        "| campaign | feed | runs | CPA >= 0.9 D_b | diff, pp | time loss p50 / p90 / p99 | "
        "diff p50 / p90 | same seed, 0.9 verdict differs |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, c in zip(names, loaded, strict=True):
        s = c["summary"]
        f, f0 = s["fraction_cpa_at_least_0_9_d_b"], base["fraction_cpa_at_least_0_9_d_b"]
        t, t0 = s["time_loss_s"], base["time_loss_s"]
        rel = ["-" if not t0.get(q) else f"{100 * (t[q] - t0[q]) / t0[q]:+.1f} %" for q in ("p50", "p90")]
        flips = sum(
            (r["cpa_over_d_b"] >= 0.9) != (by_seed[r["seed"]]["cpa_over_d_b"] >= 0.9)
            for r in c["runs"]
            if "error" not in r and r["seed"] in by_seed
        )
        lines.append(
            f"| {name} | {_feed_name(s)} | {s['runs']} | {100 * f:.2f} % | {100 * (f - f0):+.2f} | "
            f"{t['p50']:.1f} / {t['p90']:.1f} / {t['p99']:.1f} s | {' / '.join(rel)} | {flips} |"
        )
    return lines
