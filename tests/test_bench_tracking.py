"""``ukwial bench tracking`` runs end to end and writes the keys the estimation issue names (a few runs)."""

import math

from drivers import strict_json
from ukwial.lab.bench_tracking import run_tracking_bench


def test_tracking_bench_smoke(tmp_path):
    result = run_tracking_bench(tmp_path, runs=4, seed=3, contact_counts=(1, 3))
    saved = strict_json.loads((tmp_path / "tracking.json").read_text())
    assert saved["runs"] == 4
    for case in ("clean", "cluttered"):
        assert set(saved["rmse_over_sqrt_pcrlb"][case]) == {"D", "N", "V", "psi"}
        assert all(math.isfinite(v) and v > 0 for v in saved["rmse_over_sqrt_pcrlb"][case].values())
    assert 0.0 <= saved["anees_in_band_fraction"] <= 1.0 and 0.0 <= saved["anis_in_band_fraction"] <= 1.0
    assert set(saved["ms_per_scan"]["ours"]) == {"1", "3"}
    for case in ("clean", "cluttered"):
        for name, (lo, hi) in saved["rmse_over_sqrt_pcrlb_95_interval"][case].items():
            assert lo <= saved["rmse_over_sqrt_pcrlb"][case][name] <= hi, (case, name)
    comparison = saved["stonesoup_comparison"]
    assert comparison["run"] == (saved["ms_per_scan"]["stonesoup"]["1"] is not None)
    assert comparison["run"] or "pip install" in comparison["why_not"]
    assert (tmp_path / "rmse_vs_pcrlb.png").stat().st_size > 1000
    assert result["clean"]["confirmation_latency_scans"]["never"] == 0
    assert saved["filter"] == "imm" and set(saved["other_filters"]) == {"ekf", "ukf"}
    assert set(saved["ms_per_scan"]["ours_ekf"]) == {"1", "3"} and set(saved["ms_per_scan"]["ours_ukf"]) == {
        "1",
        "3",
    }
    assert 0.0 <= saved["other_filters"]["ekf"]["anees_in_band_fraction"] <= 1.0
    for kind in ("ekf", "imm"):
        turning = saved["manoeuvring_contact"][kind]
        assert turning["runs"] == 20 and 0.0 <= turning["lost_after_turn_fraction"] <= 1.0
        assert turning["position_rmse_after_turn_m"] > 0


def test_the_x_crossing_keeps_identities_where_the_contacts_are_told_apart():
    """Issue 25's X crossing: at most 0.05 swaps per run. Judged only while the truths are 10 m apart;
    the flips of the nearest truth as they pass within a metre are not the tracker's."""
    from ukwial.lab.bench_tracking import crossing_swaps

    x = crossing_swaps(20, 20_000)
    assert x["crossing_deg"] == 160.0 and x["swaps_per_run"] <= 0.05
