"""The attitude envelope over the whole run (issue 16 item 1; controller/envelope.py,
docs/controller.md "The envelope over the run"): the bound derived for every roll angle, the
pitch predicted by flying the law on the nominal model at the declared corners, and guaranteed
runs replayed on the truth plant."""
import math

import numpy as np
import pytest

from controller.bounds import mass_gain
from controller.cosim.metrics import settling_time
from controller.cosim.montecarlo import scenario_start
from controller.cosim.scenario import Scenario
from controller.envelope import any_roll_gain
from controller.tracking import TrackingController
from controller.vehicle.nominal import NominalModel

PAPER = Scenario.load("paper")
SITL = Scenario.load("sitl_json_6dof")
ENVELOPE = math.radians(45.0)
THRUSTERS = [1e4, 1e4, 1e4, 1.5e4, 1.5e4, 1.5e4]      # ArduSub's full stick, per axis


def _params(scenario, **extra):
    return {"report_allocation": "off", **scenario.controller_params("ptnsmc"), **extra}


def _limited(**extra):
    p = _params(SITL, **extra)
    p.update({f"tau_limit[{i + 1}]": x for i, x in enumerate(THRUSTERS)})
    return p


def _fly(scenario, params, start, seconds):
    """The controller against the truth plant; (controller, max |phi|, max |theta|, settling)."""
    plant = scenario.plant_class()({**scenario.plant, **start})
    ctl = TrackingController(params)
    h = scenario.step
    n = int(round(seconds / h))
    phi = theta = 0.0
    e = []
    for k in range(n):
        out = ctl.step(k * h, h, plant.eta, plant.nu)
        e.append(out["e_norm"])
        plant.set_tau_ext(out["tau_ext"])
        plant.step(h)
        phi = max(phi, abs(math.remainder(plant.eta[3], 2.0 * math.pi)))
        theta = max(theta, abs(plant.eta[4]))
    ts = settling_time(h * np.arange(n), np.array(e), scenario.settling_band)
    return ctl, phi, theta, ts


def test_lambda_over_every_roll_angle():
    """J(phi, theta, psi) = J(0, theta, psi) Q_phi with Q_phi orthogonal: at theta = 0 lambda does
    not depend on the roll (the same as bounds.py's at a zero envelope); over +-45 deg of pitch and
    every roll it is the paper design's 0.8512 (0.8527 over +-45 deg of roll), never larger."""
    nom = NominalModel()
    for lam in ([0.1] * 3 + [1.0] * 3, [0.02] * 3 + [1.0] * 3):
        assert any_roll_gain(nom, lam, 0.2, 0.0)[0] == pytest.approx(mass_gain(nom, lam, 0.2, 0.0)[0], rel=1e-9)
        any_roll, env = any_roll_gain(nom, lam, 0.2, ENVELOPE), mass_gain(nom, lam, 0.2, ENVELOPE)
        assert any_roll[0] <= env[0] + 1e-12 and any_roll[1] >= env[1] - 1e-12
    assert any_roll_gain(nom, [0.1] * 3 + [1.0] * 3, 0.2, ENVELOPE)[0] == pytest.approx(0.8512, abs=1e-4)


def test_sitl_start_at_the_thruster_limits_rolls_out_of_45_deg_and_the_any_roll_bound_holds():
    """The sitl_json_6dof start with 10 kN / 15 kN m limits: the +-45 deg bound (83.5 s) was
    guaranteed and the true roll leaves +-45 deg within 10 s (121 deg at 5 s, sway clipped);
    with envelope_check = on the bound is derived for every roll, the predicted pitch stays
    inside, and the run settles within that bound (43.4 s)."""
    off = TrackingController(_limited(envelope_check="off"))
    plant = SITL.plant_class()(dict(SITL.plant))
    out = off.step(0.0, SITL.step, plant.eta, plant.nu)
    bound_45 = out["bound_s"]
    assert out["bound_guaranteed"] == 1.0 and bound_45 == pytest.approx(83.45, abs=0.05)
    ctl, phi, theta, ts = _fly(SITL, _limited(envelope_check="on"), {}, 50.0)
    rep = ctl.feasibility
    assert ctl.out["bound_guaranteed"] == 1.0, rep["reasons"]
    assert ctl.out["bound_s"] > bound_45 and ctl.out["bound_s"] == pytest.approx(bound_45, abs=0.1)
    assert rep["envelope"]["max_theta_rad"] < math.radians(5.0)
    assert phi > ENVELOPE                          # out of the old envelope, in roll
    assert theta < ENVELOPE and ts <= ctl.out["bound_s"]


def test_a_start_whose_predicted_pitch_leaves_the_envelope_is_refused():
    """theta0 = 43.6 deg pitching up at 0.15 rad/s (paper design, unbounded wrench): the ideal
    response peaks at 44.7 deg (accepted without the envelope check), the law on the x1.2 added
    mass corner at 45.1 deg: refused, the reason names the predicted pitch and the envelope."""
    start = {"eta0[5]": math.radians(43.6), "nu0[1]": 2.0, "nu0[3]": 1.0, "nu0[5]": 0.15}
    plant = PAPER.plant_class()({**PAPER.plant, **start})
    verdict = {}
    for mode in ("off", "on"):
        ctl = TrackingController(_params(PAPER, envelope_check=mode))
        verdict[mode] = ctl.step(0.0, PAPER.step, plant.eta, plant.nu)["bound_guaranteed"], ctl.feasibility
    assert verdict["off"][0] == 1.0 and verdict["off"][1]["max_attitude_rad"] < ENVELOPE
    guaranteed, rep = verdict["on"]
    assert guaranteed == 0.0
    reason = rep["reasons"][-1]
    assert reason.startswith("predicted pitch 45.") and "certified envelope 45.0 deg" in reason
    assert rep["envelope"]["left"] and rep["envelope"]["max_theta_rad"] > ENVELOPE


_D = math.radians
#: Seed-777-like starts of issue 16 on the paper design (paper plant: 0.5 m/s current, added
#: mass x1.15, damping x1.2 unless given): a large roll at the start, or heave and sway
#: velocity that pitch the vehicle; each flown 30 s on the truth plant.
REPLAYS = {
    "roll_27": ({"eta0[4]": _D(26.7)}, True),
    "roll_27_far": ({"eta0[1]": 40.0, "eta0[2]": -20.0, "eta0[3]": 20.0, "eta0[4]": _D(26.7)}, False),
    "heave_sway": ({"eta0[5]": _D(6.6), "nu0[1]": 0.58, "nu0[2]": -0.40, "nu0[3]": -0.45}, True),
    "heave_sway_35pct": ({"eta0[5]": _D(6.6), "nu0[1]": 0.58, "nu0[2]": -0.40, "nu0[3]": -0.45,
                          "added_mass_scale": 1.35, "damping_scale": 1.35}, True),
    "heave_sway_far": ({"eta0[1]": -30.0, "eta0[2]": 20.0, "eta0[3]": 25.0, "eta0[5]": _D(6.6),
                        "nu0[1]": 0.58, "nu0[2]": -0.40, "nu0[3]": -0.45}, False),
}


@pytest.mark.parametrize("name", sorted(REPLAYS))
def test_guaranteed_replays_keep_the_envelope_their_bound_assumes(name):
    """Every start still guaranteed keeps the true pitch within att_envelope over the run; its
    roll may go anywhere (the bound is derived for every roll angle), and on the starts marked
    it does leave +-45 deg (the case the old envelope did not cover)."""
    start, rolls_out = REPLAYS[name]
    ctl, phi, theta, _ = _fly(PAPER, _params(PAPER, envelope_check="on"), start, 30.0)
    if ctl.out["bound_guaranteed"] == 1.0:
        assert theta <= ENVELOPE, (name, math.degrees(theta))
    if rolls_out:
        assert phi > ENVELOPE


@pytest.mark.xfail(strict=True, reason="known miss (docs/controller.md): seed 777 start 25 of the "
                   "paper's +-50 m Monte Carlo is guaranteed, and the truth pitches through 90 deg "
                   "at 4.3 s: the law's Munk-moment compensation at u 3.5 m/s, w -2.5 m/s (118 kN m) "
                   "against a truth that has lift the nominal model lacks; its corners do not see it")
def test_seed_777_start_25_is_refused_or_keeps_its_pitch():
    ctl, _, theta, _ = _fly(PAPER, _params(PAPER, envelope_check="on"),
                            scenario_start(PAPER, 777, 25, 50.0), 6.0)
    assert ctl.out["bound_guaranteed"] == 0.0 or theta <= ENVELOPE


def test_paper_start_keeps_its_guarantee_with_the_any_roll_bound():
    """The paper start (unbounded wrench) rolls to 107 deg at 6 s on the truth, outside the
    +-45 deg the old bound assumed; with the envelope check it stays guaranteed, its bound is
    T2 / lambda_any_roll + T (51.75 s against 51.73 s), and its pitch stays level."""
    nom = NominalModel()
    lam = any_roll_gain(nom, [0.1] * 3 + [1.0] * 3, 0.2, ENVELOPE)[0]
    ctl, phi, theta, _ = _fly(PAPER, _params(PAPER, envelope_check="on"), {}, 8.0)
    assert ctl.out["bound_guaranteed"] == 1.0
    assert ctl.out["bound_s"] == pytest.approx(10.0 / lam + 40.0, rel=1e-9)
    off = TrackingController(_params(PAPER, envelope_check="off")).bound        # over +-45 deg
    assert ctl.out["bound_s"] - off == pytest.approx(0.021, abs=0.002)
    assert PAPER.bound("ptnsmc") == pytest.approx(ctl.out["bound_s"], rel=1e-12)   # the default: on
    assert ctl.feasibility["envelope"]["max_theta_rad"] < math.radians(1.0)
    assert phi > ENVELOPE and theta < math.radians(5.0)


def test_envelope_parameters_are_checked():
    from controller.params import ParameterError
    with pytest.raises(ParameterError, match="envelope_step"):
        TrackingController({"envelope_step": -0.1})
    with pytest.raises(ParameterError, match="envelope_check"):
        TrackingController({"envelope_check": "maybe"})


def test_montecarlo_counts_guaranteed_runs_that_leave_the_envelope():
    """montecarlo.json's guaranteed_left_envelope: a guaranteed run whose true pitch left
    att_envelope counts; its roll counts only where the bound was not derived for every roll
    (envelope_check off); refused runs never count."""
    from controller.cosim.montecarlo import summarize

    def row(feasible, roll, pitch, check):
        return {"error": None, "feasible": feasible, "within_bound": True, "settled": True,
                "settling_time_s": 30.0, "bound_s": 51.7, "r0": 1.0, "reason": "", "predicted_settling_s": 30.0,
                "peak_roll_deg": roll, "peak_pitch_deg": pitch, "att_envelope_deg": 45.0, "envelope_check": check}
    rows = [row(True, 80.0, 10.0, "on"), row(True, 10.0, 50.0, "on"), row(True, 80.0, 10.0, "off"),
            row(False, 10.0, 80.0, "on"), row(True, 44.0, 44.0, "off")]
    assert summarize(rows)["guaranteed_left_envelope"] == 2
