"""Nominal model, allocation, feasibility, network and the tracking controller in closed loop."""
import math

import numpy as np
import pytest

from controller.allocation import Allocator
from controller.feasibility import check
from controller.params import ParameterError
from controller.rbf import RbfNetwork, latin_hypercube
from controller.tracking import TrackingController
from controller.trajectory import CircleTrajectory, DepthProfile, make_trajectory
from controller.vehicle.kinematics import jacobian
from controller.vehicle.nominal import PAPER_C, NominalModel, coriolis_from_mass
from controller.vehicle.npsauv import FIN_LIMIT_RAD, NpsAuvModel


def test_physical_coriolis_is_skew_and_matches_fast_form():
    nom = NominalModel()
    rng = np.random.default_rng(0)
    for _ in range(20):
        nu = rng.normal(size=6)
        C = coriolis_from_mass(nom.M, nu)
        np.testing.assert_allclose(C, -C.T)
        assert abs(nu @ C @ nu) < 1e-9 * np.abs(C).max()
        np.testing.assert_allclose(nom.coriolis_force(nu), C @ nu, rtol=1e-12, atol=1e-9)
    paper = NominalModel("paper")
    nu = rng.normal(size=6)
    np.testing.assert_allclose(paper.coriolis_force(nu), PAPER_C @ nu)


def test_trajectory_derivatives_are_analytic():
    traj = CircleTrajectory(depth=DepthProfile(0.0, 10.0, 60.0))
    for t in (0.0, 13.7, 45.0, 80.0):
        eta, deta, ddeta = traj(t)
        h = 1e-5
        np.testing.assert_allclose(deta, (traj(t + h)[0] - traj(t - h)[0]) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(ddeta, (traj(t + h)[1] - traj(t - h)[1]) / (2 * h), atol=1e-6)
    assert np.linalg.norm(traj(20.0)[1][:2]) == pytest.approx(1.5)
    with pytest.raises(ValueError, match="traj_type"):
        make_trajectory("spiral")


def _nominal_closed_loop(params, eta, nu, t_end, dt=0.005):
    """The nominal model as the plant: the law's error dynamics must come out exactly."""
    ctl = TrackingController(params)
    nom = ctl.nominal

    def f(eta_, nu_, tau):
        return jacobian(eta_) @ nu_, nom.Minv @ (tau - nom.bias(eta_, nu_))

    errors = []
    for k in range(int(round(t_end / dt))):
        out = ctl.step(k * dt, dt, eta, nu)
        errors.append(out["e_norm"])
        tau = np.array(out["tau"])
        k1 = f(eta, nu, tau)
        k2 = f(eta + dt / 2 * k1[0], nu + dt / 2 * k1[1], tau)
        k3 = f(eta + dt / 2 * k2[0], nu + dt / 2 * k2[1], tau)
        k4 = f(eta + dt * k3[0], nu + dt * k3[1], tau)
        eta = eta + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        nu = nu + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return np.array(errors), ctl


def test_control_law_inverts_the_nominal_model():
    """With the nominal model as plant, ||e|| follows the law's ideal error dynamics (eq. 21)."""
    from controller.feasibility import ideal_response
    params = {"nn": "off", "T_pre": 30.0, "T2": 8.0, "k": 0.05, "switching": "tanh"}
    eta0 = np.array([5.0, -3.0, 2.0, 0.1, -0.05, 0.3])
    errors, ctl = _nominal_closed_loop(params, eta0, np.zeros(6), 20.0)
    eta_d, deta_d, _ = ctl.trajectory(0.0)
    e0, edot0 = ctl.errors(eta0, np.zeros(6), eta_d, deta_d)
    t, E, _, _ = ideal_response(e0, edot0, ctl.law, dt=0.005, t_end=20.0)
    ideal = np.linalg.norm(E, axis=1)[:len(errors)]
    np.testing.assert_allclose(errors, ideal, rtol=2e-3, atol=2e-4)


def test_allocation_inverts_propeller_and_planes():
    alloc = Allocator()
    model = NpsAuvModel()
    nu = np.array([1.5, 0, 0, 0, 0, 0])
    # A small, feasible demand in surge, heave and pitch is produced exactly.
    tau = np.array([80.0, 0.0, -150.0, 0.0, 300.0, 0.0])
    ui, achieved, residual, ok = alloc.allocate(tau, 1.5, nu)
    assert ok
    np.testing.assert_allclose(achieved[[0, 2, 4]], tau[[0, 2, 4]], rtol=0.02, atol=2.0)
    np.testing.assert_allclose(achieved + residual, tau)
    # The achieved wrench is the model's actuator force for these commands.
    direct = np.array(model.actuator_forces(*nu, *ui[:5], ui[5] * math.pi / 30)) - np.array(
        model.actuator_forces(*nu, 0, 0, 0, 0, 0, 0))
    np.testing.assert_allclose(achieved, direct)
    # The rudder serves yaw (sway is a side effect, weight 0 by default).
    ui, achieved, _, _ = alloc.allocate([0, 0, 0, 0, 0, 200.0], 1.5, nu)
    assert achieved[5] == pytest.approx(200.0, rel=1e-6)


def test_allocation_saturates_and_reports_residual():
    alloc = Allocator()
    ui, achieved, residual, ok = alloc.allocate([1e6, 0, -1e6, 5e4, 1e6, 1e6], 1.5)
    assert abs(ui[5]) == 1500.0
    assert all(abs(u) <= FIN_LIMIT_RAD + 1e-12 for u in ui[:5])
    assert residual[3] == pytest.approx(5e4)          # no roll authority at all
    assert np.linalg.norm(residual) > 1e5
    assert Allocator.at_limit(ui)


def test_box_least_squares_is_optimal():
    rng = np.random.default_rng(3)
    lo, hi = (-1.0, -2.0), (1.0, 2.0)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 201), np.linspace(-2, 2, 401)), -1).reshape(-1, 2)
    for _ in range(10):
        A = rng.normal(size=(2, 2))
        y = rng.normal(size=2) * 4
        x = np.array(Allocator._box_lsq_2x2(A[0, 0], A[0, 1], A[1, 0], A[1, 1], y[0], y[1], lo, hi))
        best = np.min(np.sum((grid @ A.T - y) ** 2, axis=1))
        assert np.sum((A @ x - y) ** 2) <= best + 1e-6


def test_no_fin_authority_at_rest():
    ui, achieved, residual, ok = Allocator().allocate([0, 100.0, 200.0, 0, 300.0, 400.0], 0.0)
    assert not ok
    assert np.all(ui[:5] == 0.0)
    np.testing.assert_allclose(residual[1:], [100.0, 200.0, 0.0, 300.0, 400.0])


def test_feasibility_check_smallest_T_is_tight():
    """Without demand bounding the paper start asks for more than 3 m/s of closing speed at
    T = 40 s: infeasible for that limit; the smallest feasible T is tight to 3 %. With demand
    bounding the same T is feasible: the capped response still fits the honest bound."""
    e0, lam = [10, 30, -3, 0, 0, 0], [0.1, 0.1, 0.1, 1, 1, 1]
    limits = {"v_max": 3.0, "accel_max": 0.0, "bounding": False}       # a speed limit only
    rep = check(e0, lam, T=40.0, T2=10.0, k=0.5, **limits)
    assert rep["feasible"] is False and any("caps" in r for r in rep["reasons"])
    t_min = rep["smallest_feasible_T_s"]
    assert t_min > 40.0
    at = check(e0, lam, T=t_min, T2=10.0, k=0.5, auto=False, **limits)
    below = check(e0, lam, T=0.95 * t_min, T2=10.0, k=0.5, auto=False, **limits)
    assert at["feasible"] and not below["feasible"]
    bounded = check(e0, lam, T=40.0, T2=10.0, k=0.5, v_max=3.0)
    assert bounded["feasible"] and bounded["predicted_settling_s"] < bounded["bound_s"]
    assert bounded["capped_sliding_s"] > 0.0        # the cap does bind for this start
    assert bounded["bound_s"] == pytest.approx(10.0 / bounded["lambda"] + 40.0)


def test_auto_search_with_the_capped_reaching_reused_is_tight_and_exact():
    """T_mode = auto with demand bounding: the search reuses the reaching phase where a speed
    cap binds throughout (it cannot depend on T there) and uses regula falsi on the margin.
    Its T must be feasible evaluated afresh (no reuse), with the same prediction, and 3 %
    below it must not be."""
    from controller.feasibility import FastCheck
    from controller.laws.ptnsmc import DemandCaps, Ptnsmc
    from controller.params import ParamSet
    from controller.tracking import CONTROLLER_PARAMETERS
    from controller.vehicle.nominal import NominalModel

    lam = np.array([0.1, 0.1, 0.1, 1, 1, 1])
    params = ParamSet(CONTROLLER_PARAMETERS, {"T_mode": "auto"})
    nominal = NominalModel.from_params(params)
    law = Ptnsmc(40.0, 10.0, 0.5, 2.0, 0.25, 0.5, 1e-3, "sat", 0.02, DemandCaps.from_params(params, lam))

    def trajectory(t):
        return np.zeros(6), np.zeros(6), np.zeros(6)
    rng = np.random.default_rng(5)
    reused = 0
    for _ in range(6):
        e0 = lam * np.r_[rng.uniform(-50, 50, 3), rng.uniform(-0.5, 0.5, 3)]
        edot0 = lam * np.r_[rng.uniform(-1, 1, 3), np.zeros(3)]
        search = FastCheck(params, nominal)
        best = search.run(e0, edot0, law, trajectory)
        reused += search._reach_cache is not None
        assert best["feasible"]
        T = best["T_s"]
        fresh = FastCheck(params, nominal).evaluate(e0, edot0, law.with_T(T), trajectory)
        assert fresh["feasible"] and fresh["predicted_settling_s"] == best["predicted_settling_s"]
        if T > params["T_min"] * 1.03:
            below = FastCheck(params, nominal).evaluate(e0, edot0, law.with_T(T / 1.03), trajectory)
            assert not below["feasible"]
    assert reused >= 3          # the reuse is exercised, not only the plain path
    # A reaching phase capped throughout at T = 5 s is not one for T = 600 s (no cap binds).
    e0 = lam * np.array([30.0, -20.0, 10.0, 0.2, 0.1, 0.3])
    edot0 = np.zeros(6)
    check_ = FastCheck(params, nominal)
    check_.evaluate(e0, edot0, law.with_T(5.0), trajectory)
    assert check_._reach_cache is not None and check_._reach_cache[1] == 5.0
    slow = check_.evaluate(e0, edot0, law.with_T(600.0), trajectory)
    fresh = FastCheck(params, nominal).evaluate(e0, edot0, law.with_T(600.0), trajectory)
    assert slow["reaching_s"] == fresh["reaching_s"] and slow["predicted_settling_s"] == fresh["predicted_settling_s"]


def test_rbf_layer_and_latin_hypercube():
    pts = latin_hypercube(20, 3, seed=1)
    for d in range(3):     # one point per stratum on every axis
        assert sorted(np.floor((pts[:, d] + 1) / 2 * 20).astype(int)) == list(range(20))
    np.testing.assert_array_equal(pts, latin_hypercube(20, 3, seed=1))
    net = RbfNetwork(n_centers=10, input_dim=3, width=0.5, seed=2)
    h = net.features(net.centers[4])
    assert h[4] == pytest.approx(1.0) and h[-1] == 1.0 and np.all(h <= 1.0)


def test_adaptive_law_cancels_cross_term_sign():
    """One update moves tau_d_hat along A^T s (the direction that reduces V)."""
    net = RbfNetwork(n_centers=8, input_dim=2, seed=0, sigma_w=0.0, gamma=0.1)
    h = net.features(np.zeros(2))
    s = np.array([0.1, 0, 0, 0, 0, -0.2])
    A = np.diag([1.0, 2, 3, 4, 5, 6])
    net.update(h, s, A, 0.01)
    direction = net.output(h)
    np.testing.assert_allclose(direction / np.linalg.norm(direction), (A.T @ s) / np.linalg.norm(A.T @ s))


def test_controller_parameters_are_validated():
    with pytest.raises(ParameterError, match="law must be one of"):
        TrackingController({"law": "pid"})
    ctl = TrackingController()
    ctl.set_parameter("c", 4.0)               # alone: 4 * 0.25 = 1, invalid together
    with pytest.raises(ParameterError, match="d <= 1/c|c d < 1"):
        ctl.build()
    ctl.set_parameter("d", 0.2)
    ctl.build()
    with pytest.raises(ParameterError, match="finite"):
        ctl.step(0.0, 0.01, [math.nan] * 6, [0.0] * 6)


def test_lqr_baseline_holds_station():
    """The linear baseline stabilizes the truth plant at a station (no integral action:
    a small steady offset from the model error remains)."""
    from controller.vehicle.plant import Plant
    plant = Plant({"eta0[1]": 3.0, "eta0[2]": -2.0, "eta0[6]": 0.3, "actuator_lag": 0.0})
    ctl = TrackingController({"law": "lqr", "traj_type": "station", "traj_depth_change": 0.0})
    assert np.all(ctl.law.poles.real < 0)
    for k in range(7500):
        out = ctl.step(k * 0.02, 0.02, plant.eta, plant.nu)
        plant.set_tau_ext(out["tau_ext"])
        plant.step(0.02)
    assert np.linalg.norm(plant.eta[:3]) < 0.5 and abs(plant.eta[5]) < 0.02
    assert np.linalg.norm(plant.nu) < 1e-2
