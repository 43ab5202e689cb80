"""The headline evidence of DESIGN §5 in closed loop with the truth plant, on the README's
design (the paper scenario's PTNSMC, demand-bounded), not on a softer one."""
import json

import numpy as np
import pytest

from controller.cosim.inprocess import run_library_loop
from controller.cosim.metrics import settling_time
from controller.cosim.montecarlo import run_case, run_montecarlo, scenario_start
from controller.cosim.scenario import Scenario
from controller.tracking import TrackingController
from controller.vehicle.plant import Plant

PAPER = Scenario.load("paper")


def test_bound_holds_on_the_first_50_starts_of_seed_2023(tmp_path):
    """`ptnsmc montecarlo paper --n 50 --seed 2023 --radius 50` (positions and depth within
    50 m, angles within 30 deg, random velocities, current 0-0.5 m/s in a random direction,
    +-20 % added mass and damping): nothing crashes, at least 80 % of the starts are feasible,
    every feasible one settles within the honest bound it reported at its first step."""
    summary = run_montecarlo("paper", tmp_path, n=50, seed=2023, radius=50.0, laws=["ptnsmc"],
                             workers=2, progress=False)
    m = summary["laws"]["ptnsmc"]
    assert m["n"] == 50 and m["crashed"] == 0 and m["not_settled"] == 0
    assert m["feasible"] >= 40
    assert m["within_bound_feasible"] == m["feasible"]
    assert m["max_settling_over_bound_feasible"] < 1.0
    rows = [json.loads(line) for line in (tmp_path / "results.jsonl").read_text().splitlines()]
    design = [r for r in rows if r["variant"] == "design"]
    assert len(design) == 50
    # The starts really are large and varied: weighted r0 up to ~8, settling times spread.
    assert max(r["r0"] for r in design) > 6.0 and min(r["r0"] for r in design) < 3.0
    bound = design[0]["bound_s"]
    assert all(r["bound_s"] == bound for r in design)           # T_mode fixed: one bound
    assert bound == pytest.approx(PAPER.bound("ptnsmc"))
    assert (tmp_path / "starts.csv").read_text().count("\n") >= 51
    assert (tmp_path / "settling.png").exists()
    # Re-running resumes: nothing left to run, the same summary.
    again = run_montecarlo("paper", tmp_path, n=50, seed=2023, radius=50.0, laws=["ptnsmc"],
                           workers=2, progress=False)
    assert again["laws"]["ptnsmc"] == m


def _settle(law, scale, stop=70.0, dt=0.02):
    """Settling time of ``law`` from the paper start scaled by ``scale`` (position error)."""
    eta0 = [10.0 * scale, 30.0 * scale, -3.0 * scale, 0.0, 0.0, 0.0]
    plant = Plant({**PAPER.plant, **{f"eta0[{i + 1}]": v for i, v in enumerate(eta0)}})
    ctl = TrackingController(PAPER.controller_params(law))
    n = int(stop / dt)
    e = np.empty(n + 1)
    run_library_loop(plant, ctl, dt, n, lambda k, t, p, out: e.__setitem__(k, out["e_norm"]))
    return settling_time(dt * np.arange(n + 1), e, PAPER.settling_band), e[0], ctl.bound


def test_ptnsmc_stays_within_its_bound_as_the_error_grows_while_ftsmc_slows():
    """The contrast of the comparison: from weighted r0 = 0.32 to 3.2 (the paper start),
    PTNSMC settles within its honest bound every time; the finite-time baseline's settling
    time grows with the initial error."""
    scales = (0.1, 0.3162, 1.0)
    pt = [_settle("ptnsmc", s) for s in scales]
    ft = [_settle("ftsmc", s) for s in scales]
    assert [round(r0, 2) for _, r0, _ in pt] == [0.32, 1.0, 3.18]
    assert all(ts <= bound for ts, _, bound in pt)
    assert ft[0][0] < ft[1][0] < ft[2][0]


def test_network_weights_stay_bounded_over_a_long_run():
    """sigma-modification: ||W_hat|| stays at its plateau (~300) over 600 s with a sea state;
    without the leak it reaches ~15 000 in the same run (measured), so this can fail."""
    plant = Plant({**PAPER.plant, "disturbance_level": 1.0, "disturbance_seed": 4})
    ctl = TrackingController(PAPER.controller_params("ptnsmc"))
    dt, n = 0.02, 30000
    w = np.empty(n + 1)
    out = run_library_loop(plant, ctl, dt, n, lambda k, t, p, o: w.__setitem__(k, o["W_norm"]))
    assert np.all(np.isfinite(w))
    assert w[n] < 1000.0
    assert abs(w[n] - w[n // 2]) < 0.2 * w[n // 2]
    assert out["e_norm"] < 0.05           # and it still tracks at the end


def test_fin_scenario_settles_with_los_and_the_aggressive_design_is_flagged():
    """The fin-actuated loop (fins.json): the design the check accepts (T_mode auto) settles
    and stays settled, cross-track error included; the paper's T = 40 s is rejected at the
    first step (bound_guaranteed = 0). The check is sufficient, not necessary: with heave
    passive and the vertical LOS, that design happens to settle from this start (measured
    41.4 s), without a guarantee; before the vertical LOS it lost the depth."""
    sc = Scenario.load("fins")
    dt = sc.step
    results = {}
    for law in sc.laws:
        plant = Plant(sc.plant)
        ctl = TrackingController(sc.controller_params(law))
        n = int(150.0 / dt)
        e, ct = np.empty(n + 1), np.empty(n + 1)

        def rec(k, t, p, out):
            e[k], ct[k] = out["e_norm"], out["cross_track"]
        out = run_library_loop(plant, ctl, dt, n, rec)
        results[law] = (settling_time(dt * np.arange(n + 1), e, sc.settling_band), out, ct)
    ts, out, ct = results["feasible"]
    print(f"feasible: T {out['T_used']:.1f} s, bound {out['bound_s']:.1f} s, settled {ts:.2f} s; "
          f"aggressive settled {results['aggressive'][0]:.2f} s")
    assert out["bound_guaranteed"] == 1.0 and 150.0 < out["T_used"] < 300.0
    assert ts < out["bound_s"] and ts < 100.0
    assert np.abs(ct[-1000:]).max() < 0.01
    ts, out, _ = results["aggressive"]
    assert out["bound_guaranteed"] == 0.0 and out["T_used"] == 40.0


def test_auto_mode_lengthens_T2_where_the_reaching_phase_asks_too_much():
    """Fin Monte Carlo start 13 (seed 2023): the reaching phase with the design's T2 asks 214 N of
    surge against the fins' 190 N for every T <= T_max, so the check rejected the start
    although the vehicle settles. T_mode = auto then lengthens T2 (at T = T_max) to the
    smallest feasible one: measured T2 81.3 s, bound 695.3 s, settled 161.7 s. With T2_max
    no larger than T2 the start is rejected as before."""
    sc = Scenario.load("fins")
    start = scenario_start(sc, 2023, 13)
    dt, n = sc.step, int(400.0 / sc.step)
    results = {}
    T2 = sc.controller_params("feasible")["T2"]
    for t2_max in (T2, 120.0):
        ctl = TrackingController({**sc.controller_params("feasible"), "T2_max": t2_max})
        e = np.empty(n + 1)

        def rec(k, t, p, out):
            e[k] = out["e_norm"]
        out = run_library_loop(Plant({**sc.plant, **start}), ctl, dt, n, rec)
        results[t2_max] = (ctl.feasibility, out, settling_time(dt * np.arange(n + 1), e, sc.settling_band))
    rejected, _, _ = results[T2]
    assert not rejected["feasible"] and rejected["T2_s"] == T2
    assert any("tau_limit[1]" in r for r in rejected["reasons"])
    report, out, ts = results[120.0]
    assert report["feasible"] and out["bound_guaranteed"] == 1.0
    assert T2 < out["T2_used"] == report["T2_s"] < 120.0 and out["T_used"] == 600.0
    assert out["bound_s"] == pytest.approx(report["bound_s"]) and ts < out["bound_s"]


def test_scheduled_damping_keeps_the_roll_of_a_fast_design_from_running_away():
    """T = 20 s start 155 of seed 2023 (accepted, predicted 27.2 s, bound 31.7 s). With the
    paper's constant D the law compensates roll damping the vehicle does not have at low surge
    speed (K_p u p): the roll spins during the reaching phase and the error settles at 41.6 s,
    after the bound. With the damping scheduled on the surge speed it settles at 26.6 s."""
    sc = Scenario.load("paper")
    start = scenario_start(sc, 2023, 155)
    rows = {d: run_case(sc, start, "ptnsmc", {"T_pre": 20.0, "damping": d}) for d in ("scheduled", "linear")}
    for row in rows.values():
        assert row["error"] is None and row["feasible"] and row["settled"]
        assert row["bound_s"] == pytest.approx(31.748, abs=0.01)   # lambda over every roll (envelope_check)
    assert rows["scheduled"]["within_bound"] and rows["scheduled"]["settling_time_s"] < 0.9 * rows["scheduled"]["bound_s"]
    assert rows["linear"]["settling_time_s"] > rows["linear"]["bound_s"]


def test_damping_schedule_follows_the_surge_speed_and_never_exceeds_D():
    from controller.vehicle.nominal import NominalModel

    linear, sched = NominalModel(), NominalModel(damping="scheduled")
    D = np.diag(linear.D)
    for u, f in ((-1.0, 0.0), (0.0, 0.0), (0.25, 0.25), (1.0, 1.0), (2.5, 1.0)):
        np.testing.assert_allclose(linear.damping_diagonal(u), D)
        np.testing.assert_allclose(sched.damping_diagonal(u), np.r_[D[0], f * D[1:]])
    nu = np.array([0.3, 0.4, -0.2, 0.5, -0.1, 0.2])
    eta = np.zeros(6)
    gap = linear.bias(eta, nu) - sched.bias(eta, nu)
    np.testing.assert_allclose(gap, 0.7 * D * nu * np.r_[0.0, np.ones(5)], atol=1e-9)
    # A vehicle file without a schedule (the ROV) is the same either way.
    rov, rov_s = NominalModel(vehicle="bluerov2"), NominalModel(vehicle="bluerov2", damping="scheduled")
    np.testing.assert_allclose(rov.bias(eta, nu), rov_s.bias(eta, nu))
    with pytest.raises(ValueError, match="damping"):
        NominalModel(damping="quadratic")
