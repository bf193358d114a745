"""``ukwial bench tracking``: the tracker against the posterior Cramer-Rao bound, consistency and cost.

Standard scenario: the own vehicle runs north at 1 m/s; one contact crosses ahead from port to starboard
(start 120 m north, 30 m west; course 100 deg, 0.6 m/s), scanned every 3 s while inside the sonar's
+-60 deg, 130 m sector. Range sigma 0.3 m, bearing sigma 1 deg, heading sigma 0.2 deg. Clean case:
P_d = 1, no clutter; cluttered case: P_d = 0.8 and Poisson clutter (mean 2 per scan) uniform over
the sector. Fixed seeds. Reported after convergence (scan 10 on):

- RMSE of D, N, V, psi over sqrt(PCRLB) computed for the same moving-sensor geometry;
- the fraction of scans with the run-averaged NEES (4-state) and NIS (2-D, prior innovation) inside
  their two-sided 95 % chi-square bands;
- confirmation latency (scans), false confirmed tracks per hour, GOSPA (c = 10 m, p = 2, alpha = 2);
- milliseconds per scan at 1, 10 and 30 contacts, ours and (when installed) Stone Soup's GNN-EKF
  tracker fed the same detections, side by side in one run.
"""

from __future__ import annotations

import importlib.util
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2

from drivers import strict_json
from estimation.angles import wrap
from estimation.contacts import estimate, relative_kinematics
from estimation.filters import FILTERS
from estimation.models import Detection, initial_state, transition
from estimation.params import TrackerParams
from estimation.pcrlb import information_recursion, kinematics_bound
from estimation.sweep import MeasurementNoise, PingPose, detection
from estimation.tracker import Tracker
from ukwial.lab.synthetic import CROWD_NOISE, seen_ahead


@dataclass(frozen=True)
class BenchScenario:
    scans: int = 30
    period_s: float = 3.0
    range_sigma_m: float = 0.3
    bearing_sigma_rad: float = math.radians(1.0)
    heading_sigma_rad: float = math.radians(0.2)
    max_range_m: float = 130.0
    half_sector_rad: float = math.radians(60.0)
    p_detect: float = 1.0
    clutter_per_scan: float = 0.0
    converged_from: int = 10

    @property
    def noise(self) -> MeasurementNoise:
        return MeasurementNoise(self.range_sigma_m, self.bearing_sigma_rad, self.heading_sigma_rad)


def own_state(t: float) -> np.ndarray:
    return np.array([1.0 * t, 0.0, 1.0, 0.0])


def contact_state(t: float, start=(120.0, -30.0), course_deg=100.0, speed=0.6) -> np.ndarray:
    c = math.radians(course_deg)
    v = np.array([speed * math.cos(c), speed * math.sin(c)])
    return np.array([start[0] + v[0] * t, start[1] + v[1] * t, v[0], v[1]])


def trajectory(sc: BenchScenario, rng) -> list[np.ndarray]:
    """The contact's truth, drawn from the filter's own motion model (nearly-constant velocity with
    white acceleration of the same density): the condition under which NEES and NIS can be consistent
    and the PCRLB with the same Q is the bound."""
    F, Q = transition(sc.period_s, TrackerParams().accel_noise_mps2)
    x = contact_state(0.0)
    out = [x]
    for _ in range(1, sc.scans):
        x = F @ x + rng.multivariate_normal(np.zeros(4), Q)
        out.append(x)
    return out


def detect(truth: np.ndarray, own: np.ndarray, t: float, sc: BenchScenario, rng) -> Detection | None:
    dn, de = truth[0] - own[0], truth[1] - own[1]
    r, b = math.hypot(dn, de), math.atan2(de, dn)  # heading 0: bearing relative = true bearing
    if r > sc.max_range_m or abs(b) > sc.half_sector_rad:
        return None
    noisy_b = b + rng.normal(0, sc.bearing_sigma_rad) + rng.normal(0, sc.heading_sigma_rad)
    return detection(
        PingPose(own[0], own[1]),
        sc.noise,
        stamp_s=t,
        range_m=r + rng.normal(0, sc.range_sigma_m),
        bearing_rad=wrap(noisy_b),
        strength=1.0,
    )


def clutter(own: np.ndarray, t: float, sc: BenchScenario, rng) -> list[Detection]:
    out = []
    for _ in range(rng.poisson(sc.clutter_per_scan)):
        out.append(
            detection(
                PingPose(own[0], own[1]),
                sc.noise,
                stamp_s=t,
                range_m=rng.uniform(5.0, sc.max_range_m),
                bearing_rad=rng.uniform(-sc.half_sector_rad, sc.half_sector_rad),
                strength=0.5,
            )
        )
    return out


def gospa(estimates: list[np.ndarray], truths: list[np.ndarray], c: float = 10.0, p: float = 2.0) -> float:
    """GOSPA (alpha = 2) on positions: assignment cost min(d, c)^p, c^p / 2 per miss or false track."""
    if not estimates and not truths:
        return 0.0
    cost = np.array([[min(np.linalg.norm(e[:2] - g[:2]), c) ** p for g in truths] for e in estimates])
    total = 0.0
    if estimates and truths:
        rows, cols = linear_sum_assignment(cost)
        total = float(cost[rows, cols].sum())
        unassigned = len(estimates) + len(truths) - 2 * len(rows)
    else:
        unassigned = len(estimates) + len(truths)
    return float((total + c**p / 2 * unassigned) ** (1 / p))


def one_run(
    seed: int, sc: BenchScenario, params: TrackerParams | None = None, threat_distance_m: float | None = None
) -> dict[str, Any]:
    """Our tracker on one run; the truth-originated track is followed from its first detection. With
    ``threat_distance_m``, tracks that would pass that close to the own ship confirm sooner."""
    rng = np.random.default_rng(seed)
    path = trajectory(sc, rng)
    tracker = Tracker(params or TrackerParams())
    err, nees, nis, gos = [], [], [], []
    confirmed_at = None
    ever_truth: set[int] = set()
    confirmed_ids: set[int] = set()
    gate4 = float(chi2.ppf(0.999, 4))
    for k in range(sc.scans):
        t = k * sc.period_s
        own, truth = own_state(t), path[k]
        d = detect(truth, own, t, sc, rng)
        seen = d is not None and rng.random() < sc.p_detect
        dets = ([d] if seen else []) + clutter(own, t, sc, rng)
        confirmed = tracker.step(t, dets, None, own, threat_distance_m)
        # The track that is the truth's: the confirmed one closest to it in NEES, inside a 99.9 % gate;
        # before any is confirmed, the closest tentative one (a fresh tentative track's wide velocity
        # covariance would otherwise win against a converged track after one outlying detection).
        ours = None
        for pool in ([tr for tr in tracker.tracks if tr.confirmed], tracker.tracks):
            best = gate4
            for tr in pool:
                x_err = tr.x - truth
                v = float(x_err @ np.linalg.solve(tr.cov, x_err))
                if v < best:
                    ours, best = tr, v
            if ours is not None:
                break
        if ours is not None:
            ever_truth.add(ours.track_id)
            if ours.confirmed and confirmed_at is None:
                confirmed_at = k
        confirmed_ids |= {tr.track_id for tr in confirmed}
        gos.append(gospa([tr.x for tr in confirmed], [truth] if d is not None else []))
        if ours is None:
            err.append(None)
            nees.append(None)
            nis.append(None)
            continue
        e = estimate(ours, own)
        true_k = relative_kinematics(truth, own)
        got = np.array([e.distance_m, e.bearing_rad, e.speed_mps, e.course_rad])
        diff = got - true_k[:4]
        diff[1], diff[3] = wrap(diff[1]), wrap(diff[3])
        err.append(diff)
        x_err = ours.x - truth
        nees.append(float(x_err @ np.linalg.solve(ours.cov, x_err)))
        nis.append(ours.last_nis)
    return {
        "err": err,
        "nees": nees,
        "nis": nis,
        "gospa": gos,
        "confirmed_at": confirmed_at,
        "false_tracks": len(confirmed_ids - ever_truth),
        "truth": path,
    }


def bound(sc: BenchScenario, truth: list[np.ndarray]) -> list[np.ndarray]:
    """PCRLB variances of (D, N, V, psi) per scan along one truth trajectory (from its first detection)."""
    times = [k * sc.period_s for k in range(sc.scans)]
    own = [own_state(t) for t in times]
    dets = []
    for t, x, o in zip(times, truth, own, strict=True):
        dn, de = x[0] - o[0], x[1] - o[1]
        dets.append(
            detection(
                PingPose(o[0], o[1]),
                sc.noise,
                stamp_s=t,
                range_m=math.hypot(dn, de),
                bearing_rad=math.atan2(de, dn),
                strength=1,
            )
        )
    _, P0 = initial_state(dets[0], Tracker().params.initial_speed_sigma_mps)
    visible = [
        dets[k].range_m <= sc.max_range_m and abs(dets[k].bearing_rad) <= sc.half_sector_rad
        for k in range(sc.scans)
    ]
    covs = []
    J_inv = P0
    covs.append(J_inv)
    for k in range(1, sc.scans):
        # One step of the recursion at a time, so invisible scans add no information.
        step = information_recursion(
            truth[k - 1 : k + 1],
            dets[k - 1 : k + 1],
            times[k - 1 : k + 1],
            J_inv,
            Tracker().params.accel_noise_mps2,
            sc.p_detect if visible[k] else 0.0,
        )
        J_inv = step[-1]
        covs.append(J_inv)
    return [kinematics_bound(c, x, o) ** 2 for c, x, o in zip(covs, truth, own, strict=True)]


STONESOUP_MISSING = "Stone Soup is not installed: pip install -e '.[bench]' (make bench-deps)"
BOOTSTRAP = 200  # resamples of the runs for each ratio's interval


def rmse_ratios(
    results: list[dict[str, Any]], run_bounds: list[list[np.ndarray]], k0: int, scans: int
) -> tuple[dict[str, float], list[Any], list[np.ndarray]]:
    """RMSE / sqrt(PCRLB) of (D, N, V, psi) over the scans from ``k0``, with the per-scan RMSE and
    bound. The PCRLB is an expectation over trajectories: the per-trajectory bounds are averaged."""
    bounds = list(np.sqrt(np.mean(run_bounds, axis=0)))
    ratios = {}
    per_step: list[Any] = []
    for k in range(scans):
        errs = [r["err"][k] for r in results if r["err"][k] is not None]
        if not errs:
            per_step.append(None)
            continue
        rmse = np.sqrt(np.mean(np.square(errs), axis=0))
        per_step.append((rmse, bounds[k], len(errs)))
    after = [(rm, b) for k, s in enumerate(per_step) if s is not None and k >= k0 for rm, b, _ in [s]]
    for i, name in enumerate(("D", "N", "V", "psi")):
        num = np.sqrt(np.mean([rm[i] ** 2 for rm, _ in after]))
        den = np.sqrt(np.mean([b[i] ** 2 for _, b in after]))
        ratios[name] = float(num / den)
    return ratios, per_step, bounds


def evaluate(
    sc: BenchScenario,
    runs: int,
    seed0: int,
    params: TrackerParams | None = None,
    threat_distance_m: float | None = None,
) -> dict[str, Any]:
    results = [one_run(seed0 + i, sc, params, threat_distance_m) for i in range(runs)]
    run_bounds = [bound(sc, r["truth"]) for r in results]
    k0 = sc.converged_from
    ratios, per_step, bounds = rmse_ratios(results, run_bounds, k0, sc.scans)
    ratios = {name: round(v, 3) for name, v in ratios.items()}
    # The Monte Carlo interval of each ratio: the runs resampled with replacement (bootstrap).
    boot_rng = np.random.default_rng(seed0 + 777)
    draws = []
    for _ in range(BOOTSTRAP):
        pick = boot_rng.integers(0, runs, runs)
        draws.append(rmse_ratios([results[i] for i in pick], [run_bounds[i] for i in pick], k0, sc.scans)[0])
    intervals = {
        name: [round(float(np.percentile([d[name] for d in draws], q)), 3) for q in (2.5, 97.5)]
        for name in ratios
    }

    def band_fraction(key: str, dof: int) -> tuple[float, list[float], list[float]]:
        """The fraction of scans whose average over the runs that have a value lies in the two-sided
        95 % band of that average. The band is the one for the number of values averaged at that
        scan: with P_d = 0.8 about 80 of 100 runs have a NIS at a scan, and the band for 80 is wider
        than the one for 100 (skipping those scans, as before, left the cluttered ANIS undefined)."""
        lo_all, hi_all = chi2.ppf([0.025, 0.975], dof * runs) / runs
        means, inside = [], 0
        steps = 0
        for k in range(k0, sc.scans):
            vals = [r[key][k] for r in results if r[key][k] is not None]
            if len(vals) < 0.5 * runs:
                continue
            n = len(vals)
            lo, hi = chi2.ppf([0.025, 0.975], dof * n) / n
            m = float(np.mean(vals))
            means.append(m)
            steps += 1
            inside += lo <= m <= hi
        return (inside / steps if steps else 0.0), [round(float(lo_all), 3), round(float(hi_all), 3)], means

    nees_frac, nees_band, nees_means = band_fraction("nees", 4)
    nis_frac, nis_band, nis_means = band_fraction("nis", 2)
    latency = [r["confirmed_at"] for r in results if r["confirmed_at"] is not None]
    hours = runs * sc.scans * sc.period_s / 3600.0
    return {
        "rmse_over_sqrt_pcrlb": ratios,
        "rmse_over_sqrt_pcrlb_95_interval": intervals,
        "anees_in_band_fraction": round(nees_frac, 3),
        "anees_band": nees_band,
        "anis_in_band_fraction": round(nis_frac, 3),
        "anis_band": nis_band,
        "confirmation_latency_scans": {
            "mean": round(float(np.mean(latency)) + 1, 2) if latency else None,
            "max": int(max(latency)) + 1 if latency else None,
            "never": runs - len(latency),
        },
        "false_confirmed_tracks_per_hour": round(sum(r["false_tracks"] for r in results) / hours, 2),
        "gospa_mean_m": round(float(np.mean([g for r in results for g in r["gospa"][k0:]])), 3),
        "per_step": {
            "rmse": [None if s is None else [round(float(v), 4) for v in s[0]] for s in per_step],
            "sqrt_pcrlb": [[round(float(v), 4) for v in b] for b in bounds],
            "anees": [round(m, 3) for m in nees_means],
            "anis": [round(m, 3) for m in nis_means],
        },
    }


def many_contacts(n: int, scans: int, rng) -> list[list[Detection]]:
    """n contacts on a grid ahead, each moving, all detected; the scans' detections."""
    out = []
    starts = [(40.0 + 12.0 * (i // 6), -40.0 + 16.0 * (i % 6)) for i in range(n)]
    for k in range(scans):
        t = k * 3.0
        own = own_state(t)
        dets = []
        for i, s in enumerate(starts):
            x = contact_state(t, start=(s[0] + 60.0, s[1]), course_deg=90.0 + 7.0 * i, speed=0.5)
            dets.append(seen_ahead(x, own, t, CROWD_NOISE, rng))
        out.append(dets)
    return out


def time_ours(scans: list[list[Detection]], params: TrackerParams | None = None) -> float:
    tracker = Tracker(params or TrackerParams())
    t0 = time.perf_counter()
    for dets in scans:
        tracker.step(dets[0].stamp_s, dets)
    return (time.perf_counter() - t0) / len(scans) * 1e3


def run_tracking_bench(
    out: Path, *, runs: int, seed: int, contact_counts: tuple[int, ...] = (1, 10, 30)
) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    clean = evaluate(BenchScenario(), runs, seed)
    in_clutter = BenchScenario(p_detect=0.8, clutter_per_scan=2.0)
    cluttered = evaluate(in_clutter, runs, seed + 10_000)
    # The same cluttered runs as the autopilot runs them: tracks that would pass inside a safe
    # distance of 25 m confirm on weaker evidence. What that costs is the false contacts per hour.
    threat = evaluate(in_clutter, runs, seed + 10_000, None, 25.0)
    rng = np.random.default_rng(seed)
    # "ours": the default filter (the IMM); the others by name, "ours_ekf" and so on.
    timing: dict[str, dict[str, float | None]] = {"ours": {}, "stonesoup": {}}
    from ukwial.lab import bench_stonesoup

    others = {k: TrackerParams(filter=k) for k in FILTERS if k != TrackerParams().filter}
    for k in others:
        timing[f"ours_{k}"] = {}
    for n in contact_counts:
        scans = many_contacts(n, 20, rng)
        timing["ours"][str(n)] = round(time_ours(scans), 3)
        for k, params in others.items():
            timing[f"ours_{k}"][str(n)] = round(time_ours(scans, params), 3)
        timing["stonesoup"][str(n)] = bench_stonesoup.time_per_scan(scans)
    # The filter choice: the other filters on the same clean and cluttered runs (accuracy,
    # consistency, false contacts), and the EKF against the IMM on a contact that turns.
    alternatives = {}
    for k, params in others.items():
        alt_clean = evaluate(BenchScenario(), runs, seed, params)
        alt_cluttered = evaluate(in_clutter, runs, seed + 10_000, params)
        alternatives[k] = {
            "rmse_over_sqrt_pcrlb_clean": alt_clean["rmse_over_sqrt_pcrlb"],
            "anees_in_band_fraction": alt_clean["anees_in_band_fraction"],
            "anis_in_band_fraction": alt_clean["anis_in_band_fraction"],
            "cluttered": {
                key: alt_cluttered[key]
                for key in ("confirmation_latency_scans", "false_confirmed_tracks_per_hour")
            },
        }
    turning = {
        kind: manoeuvring_contact(max(20, 2 * runs), seed + 30_000, TrackerParams(filter=kind))
        for kind in ("ekf", "imm")
    }
    versus = accuracy_against_stonesoup(runs, seed)
    stonesoup_run = importlib.util.find_spec("stonesoup") is not None
    if not stonesoup_run:
        print(f"bench tracking: {STONESOUP_MISSING}; its columns are null", file=sys.stderr)
    swaps = crossing_swaps(max(10, runs // 2), seed + 20_000)
    shallow = crossing_swaps(max(10, runs // 2), seed + 20_000, crossing_deg=30.0, bisector_deg=90.0)
    result = {
        "runs": runs,
        "seed": seed,
        "rmse_over_sqrt_pcrlb": {
            "clean": clean.pop("rmse_over_sqrt_pcrlb"),
            "cluttered": cluttered.pop("rmse_over_sqrt_pcrlb"),
        },
        "rmse_over_sqrt_pcrlb_95_interval": {
            "clean": clean.pop("rmse_over_sqrt_pcrlb_95_interval"),
            "cluttered": cluttered.pop("rmse_over_sqrt_pcrlb_95_interval"),
        },
        "anees_in_band_fraction": clean["anees_in_band_fraction"],
        "anis_in_band_fraction": clean["anis_in_band_fraction"],
        "ms_per_scan": timing,
        "filter": TrackerParams().filter,
        "other_filters": alternatives,
        "manoeuvring_contact": turning,
        "versus_stonesoup": versus,
        "stonesoup_comparison": {
            "run": stonesoup_run,
            "why_not": None if stonesoup_run else STONESOUP_MISSING,
        },
        "crossing_track_swaps": swaps,
        "shallow_crossing_track_swaps": shallow,
        "clean": clean,
        "cluttered": cluttered,
        "cluttered_threat_confirmation_d_b_25": {
            k: threat[k] for k in ("confirmation_latency_scans", "false_confirmed_tracks_per_hour")
        },
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    (out / "tracking.json").write_text(strict_json.dumps(result, indent=1) + "\n")
    _plot(out, clean, BenchScenario())
    print(
        strict_json.dumps(
            {
                k: result[k]
                for k in (
                    "runs",
                    "rmse_over_sqrt_pcrlb",
                    "anees_in_band_fraction",
                    "anis_in_band_fraction",
                    "rmse_over_sqrt_pcrlb_95_interval",
                    "ms_per_scan",
                    "manoeuvring_contact",
                    "stonesoup_comparison",
                )
            },
            indent=1,
        )
    )
    return result


def _plot(out: Path, clean: dict[str, Any], sc: BenchScenario) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = clean["per_step"]
    t = [k * sc.period_s for k in range(sc.scans)]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for i, (ax, name, scale) in enumerate(
        zip(
            axes.flat,
            ("D [m]", "N [deg]", "V [m/s]", "psi [deg]"),
            (1, 180 / math.pi, 1, 180 / math.pi),
            strict=True,
        )
    ):
        rm = [None if r is None else r[i] * scale for r in steps["rmse"]]
        ax.plot(t, rm, "b.-", label="RMSE")
        ax.plot(t, [b[i] * scale for b in steps["sqrt_pcrlb"]], "k--", label="sqrt(PCRLB)")
        ax.set_ylabel(name)
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend()
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    fig.suptitle("Tracker RMSE against the posterior Cramer-Rao bound (clean case)")
    fig.savefig(out / "rmse_vs_pcrlb.png", dpi=100, bbox_inches="tight")
    plt.close(fig)


CROSSING_MEET = np.array([94.8, 0.0])  # where the two contacts meet at t = 60 s, 35 m ahead
UNAMBIGUOUS_M = 10.0  # truths at least this far apart: a track near one is that one's


def crossing_swaps(
    runs: int,
    seed: int,
    params: TrackerParams | None = None,
    crossing_deg: float = 160.0,
    bisector_deg: float = 180.0,
) -> dict[str, float]:
    """Two contacts at 0.5 m/s whose courses, either side of ``bisector_deg``, cross at ``crossing_deg``
    (160 about south: the X, one heading east and one west; 30 about east: a shallow crossing that keeps
    them within 10 m of each other for 40 s), meeting 35 m ahead at t = 60 s: how often
    a confirmed track changes from one contact to the other (a swap), by nearest-truth assignment.

    A track's contact is judged only while the truths are ``UNAMBIGUOUS_M`` apart: as they pass
    within a metre or two, the truth nearest a track that follows its own contact flips with the
    noise, and counting those flips (0.44 per run in the X) measured the bench, not the tracker."""
    sc = BenchScenario()
    courses = (bisector_deg - crossing_deg / 2, bisector_deg + crossing_deg / 2)
    starts = [
        tuple(CROSSING_MEET - 60.0 * 0.5 * np.array([math.cos(math.radians(c)), math.sin(math.radians(c))]))
        for c in courses
    ]
    swaps = 0
    for i in range(runs):
        rng = np.random.default_rng(seed + i)
        tracker = Tracker(params or TrackerParams())
        owner: dict[int, int] = {}
        for k in range(40):
            t = k * sc.period_s
            own = own_state(t)
            truths = [
                contact_state(t, start=st, course_deg=c, speed=0.5)
                for st, c in zip(starts, courses, strict=True)
            ]
            dets = [d for x in truths if (d := detect(x, own, t, sc, rng)) is not None]
            rng.shuffle(dets)
            if math.hypot(*(truths[0][:2] - truths[1][:2])) < UNAMBIGUOUS_M:
                tracker.step(t, dets)
                continue
            for tr in tracker.step(t, dets):
                j = int(np.argmin([np.hypot(*(tr.x[:2] - x[:2])) for x in truths]))
                if np.hypot(*(tr.x[:2] - truths[j][:2])) > 5.0:
                    continue  # too far from both to say which it is
                if owner.setdefault(tr.track_id, j) != j:
                    swaps += 1
                    owner[tr.track_id] = j
    return {
        "runs": runs,
        "crossing_deg": crossing_deg,
        "swaps": swaps,
        "swaps_per_run": round(swaps / runs, 3),
    }


def turning_contact(t: float, turn_s: float, turn_deg: float) -> np.ndarray:
    """A contact closing from ahead at 0.8 m/s (start 150 m north, 40 m east, course 200 deg) that
    turns by ``turn_deg`` at ``turn_s``, instantly, as the campaign's manoeuvring contacts do."""
    before = contact_state(min(t, turn_s), start=(150.0, 40.0), course_deg=200.0, speed=0.8)
    if t <= turn_s:
        return before
    return contact_state(t - turn_s, start=(before[0], before[1]), course_deg=200.0 + turn_deg, speed=0.8)


def manoeuvring_contact(runs: int, seed: int, params: TrackerParams) -> dict[str, Any]:
    """The turning contact swept every 8 s (the campaign's sonar), P_d 0.85, one false echo per scan,
    turning 20-45 deg either way at 40-70 s. Per run: whether its track was lost after the turn (no
    confirmed track within 10 m of it on a scan from two scans after the turn while it is inside the
    sector, or a change of track), and the position errors of its track from the turn on."""
    sc = BenchScenario(period_s=8.0, p_detect=0.85, clutter_per_scan=1.0, max_range_m=160.0)
    lost, errors = 0, []
    for i in range(runs):
        rng = np.random.default_rng(seed + i)
        turn_s = float(rng.uniform(40.0, 70.0))
        turn_deg = float(rng.choice([-1.0, 1.0]) * rng.uniform(20.0, 45.0))
        tracker = Tracker(params)
        ids: set[int] = set()
        gone = False
        for k in range(16):
            t = k * sc.period_s
            own, truth = own_state(t), turning_contact(t, turn_s, turn_deg)
            d = detect(truth, own, t, sc, rng)
            dets = ([d] if d is not None and rng.random() < sc.p_detect else []) + clutter(own, t, sc, rng)
            near = [tr for tr in tracker.step(t, dets) if math.hypot(*(tr.x[:2] - truth[:2])) < 10.0]
            if t >= turn_s:
                if near:
                    ids.add(near[0].track_id)
                    errors.append(math.hypot(*(near[0].x[:2] - truth[:2])))
                elif t >= turn_s + 2 * sc.period_s and d is not None:
                    gone = True  # inside the sector and range, and no track on it
        lost += gone or len(ids) != 1
    return {
        "runs": runs,
        "lost_after_turn_fraction": round(lost / runs, 3),
        "position_rmse_after_turn_m": round(float(np.sqrt(np.mean(np.square(errors)))), 2),
        "position_error_p90_after_turn_m": round(float(np.percentile(errors, 90)), 2),
    }


def accuracy_against_stonesoup(runs: int, seed: int) -> dict[str, Any]:
    """The clean runs' detections through both trackers: mean GOSPA per scan after convergence, and the
    position RMSE of the track nearest the truth."""
    from ukwial.lab import bench_stonesoup

    sc = BenchScenario()
    ours_g, ss_g, ours_e, ss_e = [], [], [], []
    for i in range(runs):
        rng = np.random.default_rng(seed + i)
        path = trajectory(sc, rng)
        scans, truths = [], []
        for k in range(sc.scans):
            t = k * sc.period_s
            own = own_state(t)
            d = detect(path[k], own, t, sc, rng)
            scans.append([d] if d is not None else [])
            truths.append(path[k] if d is not None else None)
        ss_tracks = bench_stonesoup.track_states(scans, sc.period_s)
        if ss_tracks is None:
            return {"stonesoup": None}
        tracker = Tracker()
        for k, dets in enumerate(scans):
            ours = [tr.x for tr in tracker.step(k * sc.period_s, dets)]
            if k < sc.converged_from or truths[k] is None:
                continue
            g = [truths[k]]
            ours_g.append(gospa(ours, g))
            ss_g.append(gospa(ss_tracks[k], g))
            # The RMSE is of the track nearest the truth among every track each tracker holds: Stone
            # Soup's MultiTargetTracker here has no confirmation and reports all of its tracks, so
            # taking only our confirmed ones would charge us, and not it, for the scans a restarted
            # track spends tentative (GOSPA above is where unconfirmed and false tracks count).
            ours_all = [tr.x for tr in tracker.tracks]
            for est, sink in ((ours_all, ours_e), (ss_tracks[k], ss_e)):
                if est:
                    sink.append(min(float(np.hypot(*(e[:2] - truths[k][:2]))) for e in est))
    return {
        "gospa_mean_m": {
            "ours": round(float(np.mean(ours_g)), 4),
            "stonesoup": round(float(np.mean(ss_g)), 4),
        },
        "position_rmse_m": {
            "ours": round(float(np.sqrt(np.mean(np.square(ours_e)))), 4),
            "stonesoup": round(float(np.sqrt(np.mean(np.square(ss_e)))), 4),
        },
    }
