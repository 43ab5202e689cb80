"""The guarantee on the true state with an observer (issue 16 item 1; controller/estimate_bound.py,
docs/controller.md "With an observer: the guarantee on the true state")."""
import json
import math

import numpy as np
import pytest

from controller.cosim.inprocess import run_library_loop
from controller.cosim.metrics import settling_time
from controller.cosim.montecarlo import run_case
from controller.cosim.scenario import Scenario
from controller.estimate_bound import estimate_basis
from controller.params import ParamSet
from controller.tracking import CONTROLLER_PARAMETERS, TrackingController
from controller.vehicle.kinematics import wrap_errors
from controller.vehicle.plant import Plant
from controller.vehicle.sensors import SENSOR_SUITES

LAM = [0.1, 0.1, 0.1, 1.0, 1.0, 1.0]          # the paper design's weights
SUITES = {name: {s for s in ("pos", "depth", "att", "rate", "vel") if suite["plant"][f"{s}_enabled"]}
          for name, suite in SENSOR_SUITES.items()}


def _params(**kw):
    return ParamSet(CONTROLLER_PARAMETERS, kw).as_dict()


def test_basis_from_the_declared_noise():
    """b_eta = 3 sigma of the best sensor of the component + the velocity bound's drift over
    one interval of that sensor; T_o declared for a filter, derived for ptobs; the initial
    box: the fixes' 3 sigma and the declared velocity box."""
    b = estimate_basis(_params(), "ukf_dist", SUITES["auv_nav"], LAM)
    drift_lin = math.sqrt(3) * 3 * 0.02                  # DVL 0.02 m/s, 3 sigma, norm over u v w
    drift_ang = math.sqrt(3) * 3 * math.radians(0.3)
    assert b["supported"] and b["T_o"] == 10.0
    assert b["b_eta"][0] == pytest.approx(1.5 + drift_lin / 1.0)           # USBL 0.5 m at 1 Hz
    assert b["b_eta"][2] == pytest.approx(0.15 + drift_lin / 10.0)         # the 10 Hz depth sensor
    assert b["b_eta"][5] == pytest.approx(3 * math.radians(0.5) + drift_ang / 50.0)
    want = np.linalg.norm(np.array(LAM) * np.array(b["b_eta"]))
    assert b["estimate_band"] == pytest.approx(want) and 0.2 < want < 0.25
    assert b["d_eta"][0] == pytest.approx(1.5) and b["d_eta"][2] == pytest.approx(0.15)
    assert b["d_nu"] == pytest.approx([3.0] * 3 + [0.3] * 3)              # 3 sqrt(obs_p0_vel/rate)
    # a finer fix narrows the band in proportion; the declared noise is the observer's own
    fine = estimate_basis(_params(**{f"obs_r_pos[{i}]": 0.05 for i in (1, 2, 3)}), "ekf",
                          SUITES["auv_nav"], LAM)
    assert fine["b_eta"][0] == pytest.approx(0.15 + drift_lin) and fine["estimate_band"] < 0.1 * want + 0.03
    pt = estimate_basis(_params(observer="ptobs"), "ptobs", SUITES["auv_nav"], LAM)
    assert pt["T_o"] == 60.0 and pt["d_nu"] == pytest.approx([1.0] * 3 + [0.5] * 3)


@pytest.mark.parametrize("suite, missing", [("no_velocity", ("DVL", "gyro")), ("lbl", ("DVL", "gyro")),
                                            ("rtk", ("DVL",))])
def test_suites_without_velocity_sensors_give_no_band(suite, missing):
    b = estimate_basis(_params(), "ukf_dist", SUITES[suite], LAM)
    assert not b["supported"]
    for m in missing:
        assert m in b["reason"]
    assert ("gyro" in b["reason"]) == ("gyro" in missing)
    assert math.isfinite(b["estimate_band"])                 # an FMU output stays finite


def _paper_observed(suite: str, **controller) -> Scenario:
    sc = Scenario.load("paper")
    with open(sc.source) as fh:
        data = json.load(fh)
    data["laws"] = {"ptnsmc": {"law": "ptnsmc"}}
    data["sensors"] = suite
    data["controller"].update({"observer": "ukf_dist", "nn_s_norm": 0.0, **controller})
    return Scenario.from_dict(data)


def test_first_step_verdict_names_the_suite_and_the_box():
    """The paper start: accepted with DVL and gyro, bound T_o + T2/lambda + T; refused without
    them (the reason names the suite's gap); refused from a declared initial velocity box the
    design cannot absorb (the reason names the box's corner)."""
    ok = run_case(_paper_observed("auv_nav"), {}, stop_time=0.1)
    assert ok["error"] is None and ok["feasible"] is True
    assert ok["bound_s"] == pytest.approx(10.0 + 51.748, abs=0.01)   # envelope_check: lambda over every roll
    no = run_case(_paper_observed("no_velocity"), {}, stop_time=0.1)
    assert no["feasible"] is False and "no DVL" in no["reason"], no["reason"]
    box = run_case(_paper_observed("auv_nav", obs_p0_vel=100.0), {}, stop_time=0.1)
    assert box["feasible"] is False and box["reason"].startswith("from the corner"), box["reason"]


def test_paper_start_keeps_the_promise_on_the_true_state():
    """The paper scenario with ukf_dist on the auv_nav suite (90 s): after T_o the weighted pose
    estimation error stays within estimate_band (the declared obs_T_conv's evidence), and the
    TRUE error settles within bound_s into the widened band (and here into the scenario's own)."""
    sc = _paper_observed("auv_nav")
    plant, ctl = Plant(dict(sc.plant)), TrackingController(sc.controller_params("ptnsmc"))
    lam = np.array(LAM)
    est_err, true_err, ts = [], [], []

    def record(k, t, p, out):
        eta = np.array(p.eta)
        est_err.append(np.linalg.norm(lam * wrap_errors(np.array(out["eta_hat"]) - eta)))
        true_err.append(np.linalg.norm(lam * wrap_errors(eta - np.array(out["eta_ref"]))))
        ts.append(t)
    n = int(round(sc.stop_time / sc.step))
    run_library_loop(plant, ctl, sc.step, n, record)
    t, est_err, true_err = np.array(ts), np.array(est_err), np.array(true_err)
    band, T_o = ctl.out["estimate_band"], ctl.params["obs_T_conv"]
    assert ctl.out["bound_guaranteed"] == 1.0
    after = t >= T_o
    assert est_err[after].max() <= band, (est_err[after].max(), band)
    assert est_err[after].max() > 0.05 * band                  # not vacuous
    settle = settling_time(t, true_err, sc.settling_band + band)
    assert settle <= ctl.out["bound_s"]
    assert settling_time(t, true_err, sc.settling_band) <= ctl.out["bound_s"]


def test_ptobs_premise_on_the_reaching_phase():
    """ptobs's A1 (the model error in the acceleration at most L) along the check's reaching
    phase: the paper design's roll demand with the declared 20 % added-mass error is beyond
    ptobs_L_ang = 0.5 rad/s2, so the verdict is refused with the premise named (2 of 20 such
    starts diverged when they were guaranteed); declared large enough, it is accepted with
    the observer's derived time on top: bound max(ptobs_T, ptobs_T_pos) + T2/lambda + T."""
    pt = run_case(_paper_observed("auv_nav", observer="ptobs"), {}, stop_time=0.05)
    assert pt["feasible"] is False and pt["reason"].startswith("ptobs premise A1"), pt["reason"]
    ok = run_case(_paper_observed("auv_nav", observer="ptobs", ptobs_L_ang=20.0, ptobs_L_lin=5.0),
                  {}, stop_time=0.05)
    assert ok["feasible"] is True, ok["reason"]
    assert ok["bound_s"] == pytest.approx(60.0 + 51.748, abs=0.01)


def test_paper_nav_through_the_fmus_reports_the_true_state(fmu_dir, tmp_path):
    """The main job's output-feedback scenario (paper-nav) through both FMUs, shortened: the
    summary states the verdict on the true state (settling_on, the widened band from the FMU's
    estimate_band output, guaranteed, the bound with T_o) and its table says so."""
    from controller.cosim.scenario import run_scenario, summary_table
    sc = Scenario.load("paper-nav")
    with open(sc.source) as fh:
        data = json.load(fh)
    data["stop_time"] = 1.0
    summary = run_scenario(Scenario.from_dict(data), tmp_path, fmu_dir, progress=False, figures=False)
    m = summary["laws"]["ptnsmc"]
    assert m["settling_on"] == "true_state" and m["guaranteed"] is True
    assert m["band_true"] == pytest.approx(0.05 + 0.2295, abs=1e-3)      # test_basis_from_the_declared_noise
    assert m["bound_s"] == pytest.approx(10.0 + 51.748, abs=0.01)
    assert m["settling_time_s"] is None and m["within_bound"] is False     # 1 s: not yet
    assert "| ptnsmc | true state | 0.279 |" in summary_table(summary)
