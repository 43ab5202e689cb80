"""The Monte Carlo machinery: seeded starts, back ends, resumption, statistics, the CLI."""
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from controller.cosim.montecarlo import clopper_pearson_upper, draw_cases, draw_start, run_montecarlo

ROOT = Path(__file__).resolve().parents[1]


def test_starts_are_seeded_per_index_and_below_the_surface():
    a, b = draw_cases(20, 2023), draw_cases(50, 2023)
    assert a == b[:20]                               # start i does not depend on n
    assert draw_cases(5, 2024) != draw_cases(5, 2023)
    for s in b:
        # depth |0 + U(-50, 50) - 1| + 1: below the surface (z down), reflected at 1 m, and
        # never beyond the radius past that plane (a draw left unreflected goes negative)
        assert 1.0 <= s["eta0[3]"] <= 52.0
        assert abs(s["eta0[1]"]) <= 50.0 and abs(s["eta0[2]"]) <= 50.0
        assert all(abs(s[f"eta0[{i}]"]) <= math.radians(30.0) for i in (4, 5, 6))
        assert 0.0 <= s["current_speed"] <= 0.5 and 0.8 <= s["added_mass_scale"] <= 1.2
    depths = [s["eta0[3]"] for s in b]
    assert min(depths) < 10.0 and max(depths) > 40.0          # the range is drawn, not pinned
    assert len({round(d, 9) for d in depths}) == len(depths)  # no pile-up at a clamp
    # a reference that starts above the surface (the paper's z0 = -3 m): the draw around it
    # is reflected below 1 m, never left above the surface
    above = [draw_start(2023, i, radius=5.0, origin=(0.0, 0.0, -3.0))["eta0[3]"] for i in range(200)]
    assert min(above) >= 1.0 and max(above) <= 1.0 + 9.0 and max(above) > 5.0
    near = draw_start(7, 3, radius=2.0, angles_deg=1.0, origin=(100.0, -50.0, 10.0))
    assert abs(near["eta0[1]"] - 100.0) <= 2.0 and 8.0 <= near["eta0[3]"] <= 12.0


def test_clopper_pearson_upper_bound():
    assert clopper_pearson_upper(0, 500) == pytest.approx(1.0 - 0.05 ** (1 / 500), rel=1e-9)
    assert clopper_pearson_upper(0, 500) < 0.006
    assert 0.01 < clopper_pearson_upper(1, 100) < 0.05
    assert clopper_pearson_upper(3, 3) == 1.0 and clopper_pearson_upper(0, 0) is None


def test_prediction_summary_measures_the_check_against_the_runs():
    from controller.cosim.montecarlo import prediction_summary

    def row(actual, predicted, feasible, bound=30.0):
        return {"settling_time_s": actual, "predicted_settling_s": predicted, "feasible": feasible,
                "bound_s": bound, "within_bound": actual is not None and actual <= bound}
    rows = [row(20.0, 22.0, True), row(25.0, 24.0, True), row(29.0, 31.0, False),
            row(33.0, 32.5, False), row(None, 40.0, False), row(10.0, math.inf, True)]
    pr = prediction_summary(rows)
    assert pr["n"] == 4                       # unsettled and non-finite predictions are left out
    assert pr["measured_minus_predicted_s"] == {"median": pytest.approx(-0.75), "min": -2.0, "max": 1.0}
    assert pr["rejected"] == 2 and pr["rejected_within_bound_anyway"] == 1
    assert pr["rejected_predicted_over_bound_s"] == [pytest.approx(1.0), pytest.approx(2.5)]
    assert prediction_summary([row(None, 10.0, True)]) is None


def test_pool_and_dask_give_the_same_rows_and_resume(tmp_path):
    from distributed import Client, LocalCluster

    kw = dict(n=3, seed=11, radius=5.0, laws=["ptnsmc"], stop_time=4.0, progress=False)
    pool = run_montecarlo("paper", tmp_path / "pool", workers=2, **kw)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        dask = run_montecarlo("paper", tmp_path / "dask", client=client, **kw)
    strip = ("wall_s",)

    def rows(d):
        out = {}
        for line in (d / "results.jsonl").read_text().splitlines():
            r = json.loads(line)
            out[r["id"]] = {k: v for k, v in r.items() if k not in strip}
        return out
    assert rows(tmp_path / "pool") == rows(tmp_path / "dask")
    assert pool["laws"] == dask["laws"]
    again = run_montecarlo("paper", tmp_path / "pool", workers=2, **kw)
    assert len((tmp_path / "pool" / "results.jsonl").read_text().splitlines()) == 3
    assert again["laws"] == pool["laws"]


def test_cli_reports_and_rejects_bad_overrides(tmp_path):
    cmd = [sys.executable, "-m", "controller.cli", "montecarlo", "paper", "--n", "2", "--law",
           "ptnsmc", "--stop-time", "3", "--workers", "1", "--quiet", "--out", str(tmp_path / "a"),
           "--set", "T_pre=30"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "ptnsmc: 2 starts, 0 crashed" in proc.stdout
    summary = json.loads((tmp_path / "a" / "montecarlo.json").read_text())
    assert summary["overrides"] == {"T_pre": 30.0} and summary["n"] == 2
    bad = subprocess.run(cmd[:-1] + ["T_pre=-1"], capture_output=True, text=True, cwd=ROOT,
                         timeout=600)
    assert bad.returncode == 2 and "T_pre must be" in bad.stderr


def test_rejected_starts_are_rerun_without_bounding_and_sorted_by_speed(tmp_path):
    """Rejected starts (±200 m: the 3 m/s closing-speed cap cannot cover the distance within
    the bound) are run again without demand bounding; those that then meet the bound are
    false rejections, and the ones that did so no faster than the demand-bounded starts flew
    are counted apart (the rest needed a speed the design does not fly)."""
    s = run_montecarlo("paper", tmp_path, n=3, seed=5, radius=200.0, laws=["ptnsmc"],
                       stop_time=60.0, workers=2, progress=False)
    m = s["laws"]["ptnsmc"]
    rows = [json.loads(line) for line in (tmp_path / "results.jsonl").read_text().splitlines()]
    design = [r for r in rows if r["variant"] != "unbounded"]
    again = [r for r in rows if r["variant"] == "unbounded"]
    rejected = [r for r in design if r["feasible"] is False]
    assert rejected and m["feasible"] == 3 - len(rejected)
    rr = m["rejected_rerun_unbounded"]
    assert rr["n"] == len(again) == len(rejected)
    assert {r["index"] for r in again} == {r["index"] for r in rejected}
    assert rr["speed_envelope_m_s"] == max(r["peak_speed_m_s"] for r in design)
    fast = [r for r in again if r["within_bound"] and r["peak_speed_m_s"] > rr["speed_envelope_m_s"]]
    assert rr["within_bound"] == sum(r["within_bound"] for r in again)
    assert rr["within_bound_inside_envelope"] == rr["within_bound"] - len(fast)
    assert rr["false_rejection_rate"] == pytest.approx(rr["within_bound"] / rr["n"])
    # without the caps the surface asks for far more than the bounded design's speed
    assert max(r["peak_speed_m_s"] for r in again) > rr["speed_envelope_m_s"]
