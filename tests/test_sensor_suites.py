"""Navigation sensor suites (scenarios, CLI) and the Monte Carlo's settling on the true state
(issue 16, items 3 and 5)."""
import json
import math

import numpy as np
import pytest

from controller.cli import main as cli_main
from controller.cosim.inprocess import run_library_loop
from controller.cosim.metrics import settling_time
from controller.cosim.montecarlo import run_case, summarize
from controller.cosim.scenario import Scenario
from controller.params import ParamSet
from controller.tracking import TrackingController
from controller.vehicle.kinematics import wrap_errors
from controller.vehicle.plant import PLANT_PARAMETERS, Plant
from controller.vehicle.sensors import SENSOR_SUITES, SENSORS, sensor_suite

ENABLED = {"full": {"pos", "depth", "att", "rate", "vel"}, "auv_nav": {"pos", "depth", "att", "rate", "vel"},
           "no_velocity": {"pos", "depth", "att"}, "rtk": {"pos", "att", "rate"},
           "lbl": {"pos", "depth", "att"}}
FIX = {"full": (0.5, 1.0), "auv_nav": (0.5, 1.0), "no_velocity": (0.5, 1.0), "rtk": (0.05, 5.0),
       "lbl": (0.1, 1.0)}


def _paper(**changes) -> dict:
    with open(Scenario.load("paper").source) as fh:
        data = json.load(fh)
    data["laws"] = {"ptnsmc": {"law": "ptnsmc"}}
    for key, value in changes.items():
        if key in ("plant", "controller"):
            data[key].update(value)
        else:
            data[key] = value
    return data


def test_suites_are_presets_of_the_plant_sensors():
    assert list(SENSOR_SUITES) == ["full", "auv_nav", "no_velocity", "rtk", "lbl"]
    defaults = ParamSet(PLANT_PARAMETERS, {})
    for name, (noise, rate) in FIX.items():
        suite = sensor_suite(name)
        p = ParamSet(PLANT_PARAMETERS, suite["plant"])
        assert {s for s in SENSORS if p[f"{s}_enabled"]} == ENABLED[name]
        assert [p[f"pos_noise[{i}]"] for i in (1, 2, 3)] == [noise] * 3 and p["pos_rate"] == rate
        # the observer is told the noise the suite declares
        assert [suite["controller"][f"obs_r_pos[{i}]"] for i in (1, 2, 3)] == [noise] * 3
        # nothing else than the sensors' own parameters
        assert all(k.split("[")[0].rsplit("_", 1)[0] in SENSORS for k in suite["plant"])
    full = ParamSet(PLANT_PARAMETERS, sensor_suite("full")["plant"])
    assert full.as_dict() == defaults.as_dict()                      # today's default
    with pytest.raises(ValueError, match="suites: full, auv_nav, no_velocity, rtk, lbl"):
        sensor_suite("usbl")


def test_a_suite_runs_on_the_plant_with_its_sensors_and_rates():
    plant = Plant({**sensor_suite("rtk")["plant"], "nu0[1]": 1.0, "sensor_seed": 4})
    for _ in range(200):
        plant.step(0.01)
    assert set(plant.sensor_readings()) == ENABLED["rtk"]
    c = plant.sensors.counts
    assert c["pos"] == 11 and c["depth"] == 0 and c["vel"] == 0      # 5 Hz over 2 s, the first at 0
    err = np.array(plant.sensors.values["pos"]) - np.array(plant.eta[:3])
    assert np.all(np.abs(err) < 0.05 * 5)                             # the RTK fix, not the USBL's


def test_scenario_key_cli_flag_and_bad_combinations(tmp_path, monkeypatch, capsys):
    sc = Scenario.from_dict(_paper(sensors="lbl", plant={"pos_rate": 2.0}))
    assert sc.plant["pos_noise[1]"] == 0.1 and sc.plant["vel_enabled"] == 0
    assert sc.plant["pos_rate"] == 2.0                                # the scenario's own key wins
    assert sc.controller["obs_r_pos[1]"] == 0.1 and sc.plant["eta0[1]"] == 10.0
    sc.use_sensors("rtk")                                             # replaces the suite
    assert sc.plant["pos_noise[1]"] == 0.05 and sc.plant["depth_enabled"] == 0
    assert sc.plant["pos_rate"] == 2.0 and sc.sensors == "rtk"
    with pytest.raises(ValueError, match="unknown sensor suite 'gps'; suites: full, auv_nav"):
        Scenario.from_dict(_paper(sensors="gps"))
    # a suite's position fix taken away, or an observer without one: refused, with the reason
    with pytest.raises(ValueError, match="sensor suite 'no_velocity' with pos_enabled = 0 has no position source"):
        Scenario.from_dict(_paper(sensors="no_velocity", plant={"pos_enabled": 0}))
    with pytest.raises(ValueError, match="the observer of ptnsmc could not estimate x and y"):
        Scenario.from_dict(_paper(plant={"pos_enabled": 0}, controller={"observer": "ekf"}))
    Scenario.from_dict(_paper(plant={"pos_enabled": 0}))              # the true state: no fix needed
    with pytest.raises(SystemExit) as exc:
        cli_main(["montecarlo", "paper", "--out", str(tmp_path), "--sensors", "usbl"])
    assert exc.value.code == 2
    assert "invalid choice: 'usbl' (choose from 'full', 'auv_nav', 'no_velocity', 'rtk', 'lbl')" in capsys.readouterr().err
    # simulate: the suite reaches the scenario it co-simulates
    seen = {}

    def fake_run(scenario, out, fmu_dir=None, progress=None):
        seen["plant"] = dict(scenario.plant)
        return {"laws": {}}
    monkeypatch.setattr("controller.cosim.scenario.run_scenario", fake_run)
    assert cli_main(["simulate", "paper", "--out", str(tmp_path), "--fmus", str(tmp_path),
                     "--sensors", "no_velocity"]) == 0
    assert seen["plant"]["rate_enabled"] == 0 and seen["plant"]["vel_enabled"] == 0


def test_true_error_norm_is_the_controllers_e_norm_on_the_true_state():
    """Without an observer the controller measures the true state: the Monte Carlo's own
    measure must then give its e_norm exactly, plain, with LOS guidance and masked axes."""
    for name in ("paper", "fins", "sitl_boat"):
        sc = Scenario.load(name)
        law = next(iter(sc.laws))
        off = {"eta0[2]": sc.plant.get("eta0[2]", 0.0) + 3.0, "eta0[6]": 0.2}   # off the path
        plant = Plant({**sc.plant, **off})
        ctl = TrackingController(sc.controller_params(law))
        pairs = []
        run_library_loop(plant, ctl, sc.step, 30,
                         lambda k, t, p, out: pairs.append((out["e_norm"], ctl.error_norm(p.eta))))
        got, ours = np.array(pairs).T
        assert np.all(got > 0.0)
        np.testing.assert_allclose(ours, got, rtol=1e-12, err_msg=name)


def _observed(bias: float) -> Scenario:
    # A short design (bound 10.3 s + the declared 3 s of the filter) from 3 m off the
    # reference, RTK fix with a constant bias along x, and a DVL (without one no band on the
    # true error follows: refused): the observer's estimate then settles while the true pose
    # stays off by the bias, which the declared noise does not cover.
    return Scenario.from_dict(_paper(stop_time=16.0, step=0.04, sensors="rtk",
                                     plant={"pos_bias[1]": bias, "vel_enabled": 1},
                                     controller={"observer": "ekf", "nn_s_norm": 0.0,
                                                 "T_pre": 8.0, "T2": 2.0, "obs_T_conv": 3.0}))


START = {"eta0[1]": 3.0, "eta0[2]": 0.0, "eta0[3]": 1.0, "nu0[1]": 1.0}


def test_montecarlo_settling_is_measured_on_the_true_state():
    """A Monte Carlo that measured the estimate (the controller's e_norm) would report the
    estimate's settling: this fails then."""
    sc = _observed(0.3)
    row = run_case(sc, START)
    assert row["error"] is None and row["settling_on"] == "true_state"
    # the same loop again, the true pose recorded and measured here
    plant, ctl = Plant({**sc.plant, **START}), TrackingController(sc.controller_params("ptnsmc"))
    lam = np.array(ctl.params.vector("Lambda", 6))
    true, est = [], []

    def record(k, t, p, out):
        true.append(np.linalg.norm(lam * wrap_errors(np.array(p.eta) - np.array(out["eta_ref"]))))
        est.append(out["e_norm"])
    n = int(round(sc.stop_time / sc.step))
    run_library_loop(plant, ctl, sc.step, n, record)
    t = sc.step * np.arange(n + 1)
    # the promise's band: the scenario's widened by the estimate's bound (estimate_bound.py)
    assert 0.0 < ctl.out["estimate_band"] < 0.1 and row["band_true"] == pytest.approx(
        sc.settling_band + ctl.out["estimate_band"])
    ts_true = settling_time(t, np.array(true), row["band_true"])
    ts_est = settling_time(t, np.array(est), sc.settling_band)
    assert math.isfinite(ts_true) and math.isfinite(ts_est) and abs(ts_true - ts_est) >= sc.step
    assert row["settling_time_s"] == pytest.approx(ts_true, abs=1e-9)
    assert row["settling_time_estimate_s"] == pytest.approx(ts_est, abs=1e-9)
    assert row["r0"] == pytest.approx(true[0]) and row["final_e_norm"] == pytest.approx(true[-1])
    assert row["final_e_norm_estimate"] == pytest.approx(est[-1])


def test_guaranteed_late_counts_the_broken_promise_on_the_true_state():
    """Accepted at the first step, the estimate settles early, the true pose (1.5 m off, 0.15
    weighted against the promise's band of 0.05 + 0.04) never does within a horizon past the
    bound: late on the true state, in time on the estimate."""
    row = run_case(_observed(1.5), START)
    assert row["feasible"] is True and row["bound_s"] == pytest.approx(3.0 + 10.345, abs=0.01)
    assert row["settling_time_s"] is None and row["settling_time_estimate_s"] < row["bound_s"]
    m = summarize([row])
    assert m["settling_on"] == "true_state"
    assert m["guaranteed_late"] == 1 and m["within_bound_feasible"] == 0 and m["not_settled"] == 1
    assert m["estimate"]["guaranteed_late"] == 0 and m["estimate"]["within_bound_feasible"] == 1
    # the full state measured: "state", no estimate figures
    plain = summarize([run_case(_observed(1.5), START, overrides={"observer": "none"},
                                stop_time=0.4)])
    assert plain["settling_on"] == "state" and "estimate" not in plain


def test_montecarlo_cli_with_a_suite_reports_what_it_measured(tmp_path, capsys):
    assert cli_main(["montecarlo", "paper", "--n", "1", "--radius", "2", "--law", "ptnsmc",
                     "--stop-time", "0.4", "--workers", "1", "--quiet", "--out", str(tmp_path),
                     "--sensors", "rtk", "--set", "observer=ekf", "--set", "T_pre=30"]) == 0
    assert "sensor suite rtk; settling measured on the true state" in capsys.readouterr().out
    s = json.loads((tmp_path / "montecarlo.json").read_text())
    assert s["sensors"] == "rtk" and s["settling_on"] == "true_state"
    assert s["overrides"] == {"observer": "ekf", "T_pre": 30.0}
    m = s["laws"]["ptnsmc"]
    assert m["settling_on"] == "true_state" and "guaranteed_late" in m and m["estimate"]["n"] == 1
    row = json.loads((tmp_path / "results.jsonl").read_text().splitlines()[0])
    assert row["T_used"] == 30.0 and "settling_time_estimate_s" in row
    header = (tmp_path / "starts.csv").read_text().splitlines()[0]
    assert "settling_on" in header and "settling_time_estimate_s" in header
