"""Studies: cases, resumption, failures, and the process-pool and Dask back ends."""
import json

import pytest

from controller.studies import expand, run_study

STUDY = {"name": "tiny", "scenario": "paper",
         "variants": {"true": {"controller": {"observer": "none"}},
                      "ukf": {"controller": {"observer": "ukf", "obs_q_vel": 0.5}}},
         "sweeps": {"plant.pos_noise": [0.2, 0.5]},
         "seeds": [0, 1], "seeded": ["plant.sensor_seed"], "stop_time": 2.0,
         "initial_error": {"position_m": 1.0}}


def test_expand_is_deterministic_and_complete():
    cases = expand(STUDY)
    assert len(cases) == 2 * 2 * 2
    assert len({c["id"] for c in cases}) == 8
    assert [c["id"] for c in cases] == [c["id"] for c in expand(STUDY)]
    c = cases[-1]
    assert c["plant"]["pos_noise[1]"] == c["plant"]["pos_noise[3]"] == 0.5
    assert c["plant"]["sensor_seed"] == c["seed"] and c["controller"]["observer"] == "ukf"
    with pytest.raises(ValueError, match="unknown parameter"):
        expand({**STUDY, "sweeps": {"plant.no_such": [1]}})


def _table(path):
    return (path / "results.csv").read_text()


def test_pool_and_dask_give_identical_tables(fmu_dir, tmp_path):
    from distributed import Client, LocalCluster

    pool = run_study(STUDY, tmp_path / "pool", workers=2, fmu_dir=fmu_dir)
    assert pool["cases"] == 8 and pool["failed"] == 0 and pool["backend"] == "process pool"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        dask = run_study(STUDY, tmp_path / "dask", client=client, fmu_dir=fmu_dir)
    assert dask["backend"] == "dask" and dask["failed"] == 0
    assert _table(tmp_path / "pool") == _table(tmp_path / "dask")
    rows = _table(tmp_path / "pool").splitlines()
    assert len(rows) == 9 and rows[0].startswith("id,variant,seed,plant.pos_noise,error")
    assert (tmp_path / "pool" / "study.png").exists()


def test_failed_case_recorded_and_rerun_skips(fmu_dir, tmp_path):
    study = {**STUDY, "sweeps": {}, "seeds": [0],
             "variants": {"good": {}, "bad": {"controller": {"c": 4.0}}}}   # c d = 1: invalid
    first = run_study(study, tmp_path, workers=1, fmu_dir=fmu_dir)
    assert first["failed"] == 1 and first["ran"] == 2
    rows = [json.loads(line) for line in (tmp_path / "results.jsonl").read_text().splitlines()]
    bad = [r for r in rows if r["variant"] == "bad"][0]
    assert "c d < 1" in bad["error"] or "d <= 1/c" in bad["error"]
    again = run_study(study, tmp_path, workers=1, fmu_dir=fmu_dir)
    assert again["ran"] == 0 and again["skipped"] == 2
