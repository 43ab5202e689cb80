"""The optimized controller step against the frozen oracle of the code before it (issue 20).

tests/controller_oracle/ is the controller package at commit 3680038, loaded under the
private name ``_controller_oracle``. Two classes of comparison:

* **bit-identical**: the array APIs whose operations did not change, only their number of
  numpy calls (kinematics.jacobian_terms, wrap_errors, Ptnsmc.command / _surface, the RBF
  features / output / update, NominalModel.bias, Allocator.allocate). The feasibility check
  runs on these, so its reports (and the Monte Carlo's predictions) are unchanged.
* **re-associated, 1e-12 relative**: the float kernels the step uses, where a numpy BLAS
  call (matrix-vector products, dot products: summed in another order, with fused
  multiply-adds) became a left-to-right sum in Python floats: J nu, J^-1 x, J^T x, M x, e . e_dot,
  s . s and the learning direction s^T (Lambda J Lambda^-2 M) = M^T (J^T (Lambda s) / Lambda^2);
  and the network's step kernels (RbfNetwork.features_squashed, estimate, adapt, frobenius):
  the RBF exponent -(||mu||^2 - 2 mu . z + ||z||^2) / (2 sigma^2) as one augmented
  matrix-vector product, W^T h and h . h as one product with [W | h], the leak and the
  learning term as one product [W | h] [[d I, 0], [g s^T A, 0]] (the gain on s^T A before the
  outer product), ||W||_F by BLAS's dot instead of einsum.
* **bit-identical float forms** of the step (the same operations, fewer calls): the
  trajectories' ``lists``, kinematics.euler_floats, the allocator's written-out propeller,
  fin and box solver, ActuatorModel.forces_at_rest (signed zeros dropped from sums where
  the result is provably the same), and the whole step with the network off against the
  same step of the commit before (the oracle's outputs equal to the last bit there, below).
  The whole step's outputs are compared with this tolerance (normwise per output:
  ||new - old||_inf <= 1e-12 ||old||_inf), since the network's weights carry those
  differences from step to step.
"""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from controller.allocation import Allocator
from controller.cosim.scenario import Scenario
from controller.laws.ptnsmc import DemandCaps, Ptnsmc
from controller.rbf import RbfNetwork
from controller.tracking import TrackingController
from controller.vehicle import kinematics
from controller.vehicle.nominal import NominalModel

ORACLE_DIR = Path(__file__).resolve().parent / "controller_oracle"
RTOL = 1e-12


def _load_oracle():
    spec = importlib.util.spec_from_file_location("_controller_oracle_loader", ORACLE_DIR / "loader.py")
    loader = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(loader)
    return loader.load()


oracle = _load_oracle()
import _controller_oracle.allocation as o_allocation  # noqa: E402  (registered by load())
import _controller_oracle.laws.ptnsmc as o_ptnsmc  # noqa: E402
import _controller_oracle.rbf as o_rbf  # noqa: E402
import _controller_oracle.vehicle.kinematics as o_kin  # noqa: E402
import _controller_oracle.vehicle.nominal as o_nominal  # noqa: E402

rng = np.random.default_rng(20)


def _states(n, scale_pos=5.0, scale_att=0.1, scale_nu=0.3, seed=0):
    """bench_controller's seeded states."""
    r = np.random.default_rng(seed)
    etas = [np.r_[r.normal(size=3) * scale_pos, r.normal(size=3) * scale_att] for _ in range(n)]
    nus = [r.normal(size=6) * scale_nu for _ in range(n)]
    return etas, nus


def _same_bits(a, b):
    """Equal to the last bit (signed zeros included)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


def _close(new, old, rtol=RTOL):
    new, old = np.asarray(new, dtype=float), np.asarray(old, dtype=float)
    scale = float(np.max(np.abs(old))) if old.size else 0.0
    return new.shape == old.shape and float(np.max(np.abs(new - old), initial=0.0)) <= rtol * scale


# --------------------------------------------------------------------- bit-identical APIs
def test_kinematics_bit_identical():
    for guard in (None, kinematics.PITCH_GUARD):
        for _ in range(300):
            eta = np.r_[rng.normal(size=3) * 10, rng.uniform(-3.2, 3.2, 3)]
            if guard is None:
                eta[4] = rng.uniform(-1.4, 1.4)
            nu = rng.normal(size=6)
            for new, old in zip(kinematics.jacobian_terms(eta, nu, guard),
                                o_kin.jacobian_terms(eta, nu, guard)):
                assert _same_bits(new, old)
            de = rng.normal(size=6) * 10
            assert _same_bits(kinematics.wrap_errors(de), o_kin.wrap_errors(de))


def _law_pairs():
    lam = [0.1, 0.1, 0.1, 1.0, 1.0, 1.0]
    caps = DemandCaps(tuple(1.0 / x for x in lam), 3.0, 0.5, 1.0, math.inf)
    o_caps = o_ptnsmc.DemandCaps(tuple(1.0 / x for x in lam), 3.0, 0.5, 1.0, math.inf)
    for switch in ("sat", "sign", "tanh"):
        yield Ptnsmc(40.0, 10.0, 0.5, 2.0, 0.25, 0.5, 1e-3, switch, 0.02, caps), \
            o_ptnsmc.Ptnsmc(40.0, 10.0, 0.5, 2.0, 0.25, 0.5, 1e-3, switch, 0.02, o_caps)
        yield Ptnsmc(20.0, 10.0, 0.5, 2.0, 0.25, 0.5, 1e-3, switch, 0.02, None), \
            o_ptnsmc.Ptnsmc(20.0, 10.0, 0.5, 2.0, 0.25, 0.5, 1e-3, switch, 0.02, None)


def test_law_bit_identical_and_float_kernel_close():
    """command / _surface (arrays) bit for bit; command_list without the arrays within
    1e-12 (only e . e_dot re-associated) and with the same cap decisions."""
    seen = set()
    for law, old in _law_pairs():
        for scale in (1e-4, 1e-2, 0.3, 3.0, 30.0):
            for _ in range(60):
                e, ed = rng.normal(size=6) * scale, rng.normal(size=6) * scale
                v, s = law.command(e, ed)
                vo, so = old.command(e, ed)
                assert _same_bits(v, vo) and _same_bits(s, so)
                capped = old.capped
                assert law.capped == capped
                seen.add(capped)
                vl, sl, ns = law.command_list(e.tolist(), ed.tolist())
                assert _close(vl, vo) and _close(sl, so) and law.capped == capped
                assert law._surface(e, ed) == old._surface(e, ed)
                assert ns == math.hypot(*so.tolist())
    # Every branch was exercised: uncapped, each speed cap, the acceleration cap.
    assert {"", "speed", "rate", "accel"} <= {c.split("+")[0] for c in seen} | {
        c.split("+")[-1] for c in seen}


@pytest.mark.parametrize("bias", [True, False])
def test_network_bit_identical(bias):
    new = RbfNetwork(48, 12, 2.0, 1.0, 0.1, 5.0, 3, bias)
    old = o_rbf.RbfNetwork(48, 12, 2.0, 1.0, 0.1, 5.0, 3, bias)
    for _ in range(200):
        z = np.r_[rng.normal(size=6), np.tanh(rng.normal(size=6) * 3)]
        h, ho = new.features(z), old.features(z)
        assert _same_bits(h, ho)
        s, A = rng.normal(size=6), rng.normal(size=(6, 6)) * 1e3
        new.update(h, s, A, 0.01, 1.3)
        old.update(ho, s, A, 0.01, 1.3)
        assert _same_bits(new.W, old.W) and _same_bits(new.output(h), old.output(ho))
        assert new.weight_norm == old.weight_norm


@pytest.mark.parametrize("kw", [dict(), dict(damping="scheduled"), dict(coriolis="paper"),
                                dict(vehicle="bluerov2"), dict(vehicle="boat"),
                                dict(compensate_restoring=False, damping="scheduled")])
def test_nominal_bias_bit_identical_and_float_kernel_close(kw):
    new, old = NominalModel(**kw), o_nominal.NominalModel(**kw)
    for _ in range(200):
        eta, nu = rng.normal(size=6), rng.normal(size=6) * rng.uniform(0.1, 3)
        b = new.bias(eta, nu)
        assert _same_bits(b, old.bias(eta, nu))
        assert _same_bits(new.coriolis_force(nu), old.coriolis_force(nu))
        assert _close(new.bias_list(eta.tolist(), nu.tolist()), b)
        x = rng.normal(size=6)
        assert _close(new.M_times(x.tolist()), new.M @ x)


@pytest.mark.parametrize("kw", [dict(), dict(damping="scheduled"), dict(vehicle="otter"),
                                dict(vehicle="bluerov2", damping="scheduled"),
                                dict(compensate_restoring=False, damping="scheduled")])
def test_nominal_fused_bias_list_equals_the_method_bit_for_bit(kw):
    """The generated bias_list (physical Coriolis: M_c nu, C nu, D nu, D_q, g in one body)
    gives the floats of the method it stands for, signed zeros and both sides of the damping
    schedule's u0 included, with and without the caller's trigonometry."""
    model = NominalModel(**kw)
    assert "bias_list" in vars(model)                   # the fused function is in use
    for k in range(300):
        eta = (rng.normal(size=6) * rng.choice([0.01, 1.0, 100.0])).tolist()
        nu = (rng.normal(size=6) * rng.choice([0.01, 0.5, 1.0, 3.0])).tolist()
        if k % 5 == 0:
            nu[k % 6] = -0.0
        if k % 7 == 0:
            nu[0] = 1.0                                 # exactly at the schedule's u0
        trig = None if k % 2 else (math.cos(eta[3]), math.sin(eta[3]), math.cos(eta[4]),
                                   math.sin(eta[4]))
        got, want = model.bias_list(eta, nu, trig), NominalModel.bias_list(model, eta, nu, trig)
        assert _same_bits(np.array(got), np.array(want))


def test_allocation_bit_identical():
    new, old = Allocator(), o_allocation.Allocator()
    for _ in range(300):
        tau = rng.normal(size=6) * np.array([300, 3000, 3000, 300, 3000, 3000]) * rng.uniform(0.1, 30)
        nu = rng.normal(size=6) * 0.5
        nu[0] = rng.choice([0.0, 0.01, 0.5, 1.5, -1.0])
        for a, b in zip(new.allocate(tau, nu[0], nu), old.allocate(tau, nu[0], nu)):
            assert _same_bits(a, b)


def test_kinematics_float_kernels_close():
    for _ in range(300):
        eta = np.r_[rng.normal(size=3), rng.uniform(-3.2, 3.2, 3)]
        nu, x = rng.normal(size=6), rng.normal(size=6)
        K, Jdnu = kinematics.euler_terms(eta, nu, kinematics.PITCH_GUARD)
        J, Jinv, Jd = o_kin.jacobian_terms(eta, nu, kinematics.PITCH_GUARD)
        assert _same_bits(Jdnu, Jd)
        assert _close(kinematics.j_times(K, x.tolist()), J @ x)
        assert _close(kinematics.j_inv_times(K, x.tolist()), Jinv @ x)
        assert _close(kinematics.j_transpose_times(K, x.tolist()), J.T @ x)


import _controller_oracle.trajectory as o_trajectory  # noqa: E402
import _controller_oracle.vehicle.actuators as o_actuators  # noqa: E402
from controller import trajectory  # noqa: E402
from controller.vehicle.actuators import ActuatorModel  # noqa: E402


def test_trajectory_lists_bit_identical():
    kinds = [dict(kind="circle", radius=50.0), dict(kind="circle", radius=-20.0, heading0=1.0),
             dict(kind="line", heading0=0.3), dict(kind="station", heading0=-2.0)]
    for kw in kinds:
        kind = kw.pop("kind")
        for depth_change in (0.0, 10.0):
            args = dict(x0=1.5, y0=-2.0, z0=3.0, speed=1.5, depth_change=depth_change,
                        depth_time=60.0, **kw)
            new = trajectory.make_trajectory(kind, **args)
            old = o_trajectory.make_trajectory(kind, **args)
            for t in np.r_[0.0, rng.uniform(0.0, 200.0, 50), 60.0, 1e6]:
                lists = new.lists(float(t))
                for a, b, c in zip(lists, new(float(t)), old(float(t))):
                    assert type(a) is list and _same_bits(a, c) and _same_bits(b, c)


def test_euler_floats_bit_identical_at_the_guard_and_raising():
    guard = kinematics.PITCH_GUARD
    for theta in (guard, -guard, guard + 1e-12, 1.5, -1.5, 3.0, math.pi / 2, 0.0, -0.0):
        eta = np.array([0.0, 0.0, 0.0, 0.3, theta, -1.0])
        nu = rng.normal(size=6)
        K, Jd = kinematics.euler_floats(*eta[3:].tolist(), *nu.tolist(), guard)
        J, Jinv, Jdo = o_kin.jacobian_terms(eta, nu, guard)
        assert _same_bits(Jd, Jdo)
        R00, R01, R02, R10, R11, R12, R20, R21, R22, cphi, sphi, cth, sth, tth = K
        assert _same_bits(J[:3, :3], [[R00, R01, R02], [R10, R11, R12], [R20, R21, R22]])
        assert _same_bits(J[3:, 3:], [[1.0, sphi * tth, cphi * tth], [0.0, cphi, -sphi],
                                      [0.0, sphi / cth, cphi / cth]])
        assert _same_bits(Jinv[3:, 3:], [[1.0, 0.0, -sth], [0.0, cphi, cth * sphi],
                                         [0.0, -sphi, cth * cphi]])
    for theta in (math.pi / 2, float("nan")):
        with pytest.raises(kinematics.KinematicSingularityError):
            kinematics.euler_floats(0.1, theta, 0.2, *[0.1] * 6, None)
    with pytest.raises(kinematics.KinematicSingularityError):
        kinematics.euler_floats(0.1, float("nan"), 0.2, *[0.1] * 6, guard)


def test_generated_actuator_forces_bit_identical():
    """The per-model generated actuator_forces (coefficients as literals) equals the oracle's
    method to the last bit, commands, signed zeros, u = 0 and n = 0 included."""
    new, old = ActuatorModel(), o_actuators.ActuatorModel()
    assert "actuator_forces" in vars(new)               # the generated function is in use
    for k in range(3000):
        x = (rng.normal(size=12) * rng.choice([0.0, 1e-3, 0.5, 3.0, 100.0])).tolist()
        x[11] *= 100.0                                  # propeller rad/s
        if k % 3 == 0:
            x[6:11] = [0.0] * 5
        if k % 5 == 0:
            x[k % 12] = -0.0
        if k % 7 == 0:
            x[0] = x[11] = 0.0
        assert _same_bits(new.actuator_forces(*x), old.actuator_forces(*x))


def test_forces_at_rest_bit_identical_or_declined():
    """forces_at_rest equals actuator_forces at zero commands to the last bit (signed zeros
    included) whenever it answers, and declines (None) where its short form is not proven."""
    new, old = ActuatorModel(), o_actuators.ActuatorModel()
    specials = [0.0, -0.0, 1e-170, -1e-170, 1e-160, 5e-324, 1e99, -1e99, 1e101, 1e300, 1.0, -1.0]
    answered = declined = 0
    for k in range(20000):
        nu = rng.normal(size=6) * rng.choice([1e-3, 0.3, 3.0, 1e3])
        if k % 3 == 0:
            for i in range(6):
                if rng.random() < 0.3:
                    nu[i] = rng.choice(specials)
        nu = nu.tolist()
        short = new.forces_at_rest(*nu)
        full = old.actuator_forces(*nu, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        assert _same_bits(new.actuator_forces(*nu, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), full)
        if short is None:
            declined += 1
            continue
        answered += 1
        assert _same_bits(short, full), nu
    assert answered > 10000 and declined > 100
    assert new.forces_at_rest(0.0, 0.1, 0.1, 0.1, 0.1, 0.1) is None       # u = 0: eps u is not -u
    assert new.forces_at_rest(1.0, 0.0, 0.0, 0.0, 0.0, 0.0) is None       # Z = M = 0: signs of zeros


def test_box_solver_bit_identical():
    lim = 0.35
    for k in range(20000):
        A = rng.normal(size=4) * rng.choice([1e-3, 1.0, 1e3])
        if k % 5 == 0:
            A[rng.integers(4)] = 0.0
        if k % 7 == 0:
            A[:2] = 0.0
        if k % 11 == 0:
            A[:] = 0.0
        y = rng.normal(size=2) * rng.choice([1e-3, 1.0, 1e3, 1e6])
        args = (*A.tolist(), *y.tolist(), (-lim, -2 * lim), (lim, 2 * lim))
        assert _same_bits(Allocator._box_lsq_2x2(*args), o_allocation.Allocator._box_lsq_2x2(*args))


def test_allocation_edge_states_bit_identical():
    """allocate at the edges: zero and tiny surge speed, huge velocities, saturating demands."""
    new, old = Allocator(), o_allocation.Allocator()
    for _ in range(3000):
        tau = rng.normal(size=6) * 10.0 ** rng.uniform(-3, 7)
        nu = rng.normal(size=6) * 10.0 ** rng.uniform(-3, 3)
        nu[0] = rng.choice([0.0, -0.0, 1e-200, 0.049999, 0.05, -0.05, 1e150, float(nu[0])])
        if rng.random() < 0.2:
            nu[1:] = 0.0
        for a, b in zip(new.allocate(tau, nu[0], nu), old.allocate(tau, nu[0], nu)):
            assert _same_bits(a, b)
        for a, b in zip(new.allocate(tau, nu[0]), old.allocate(tau, nu[0])):
            assert _same_bits(a, b)


@pytest.mark.parametrize("bias", [True, False])
def test_network_step_kernels_close(bias):
    """features_squashed, estimate, adapt and frobenius within 1e-12 of features, output,
    update_direction and weight_norm (the oracle's), over a run whose weights carry the
    differences from step to step; the public array API stays bit for bit (above)."""
    for w_max, sigma_w in ((0.0, 0.1), (0.5, 0.1), (0.0, 0.0)):
        new = RbfNetwork(48, 12, 2.0, 1.0, sigma_w, w_max, 3, bias)
        old = o_rbf.RbfNetwork(48, 12, 2.0, 1.0, sigma_w, w_max, 3, bias)
        for k in range(300):
            lin = (rng.normal(size=6) * rng.choice([0.1, 1.0, 30.0])).tolist()
            sq = (rng.normal(size=6) * 3).tolist()
            if k % 17 == 0:
                lin, sq = old.centers[k % 48][:6].tolist(), np.arctanh(
                    np.clip(old.centers[k % 48][6:], -0.999, 0.999)).tolist()
            z = np.r_[lin, np.tanh(sq)]
            ho = old.features(z)
            h = new.features_squashed(lin, sq)
            # Elementwise: the exponent's rounding (1e-16 of its terms) is h's relative error,
            # down to h ~ 1e-40 (an exponent of -92); below that the unit contributes nothing.
            assert np.all(np.abs(h - ho) <= 1e-13 * np.maximum(ho, 1e-40))
            assert np.all(h >= 0.0) and np.all(h <= 1.0)
            h, tdh, hh = new.estimate(lin, sq)
            assert _close(tdh, old.output(ho)) and _close(hh, float(ho @ ho))
            sA = (rng.normal(size=6) * 10.0 ** rng.uniform(-2, 4)).tolist()
            gain = rng.uniform(1.0, 3.0)
            norm = new.adapt(h, hh, sA, 0.01, gain)
            old.update(ho, np.array(sA), np.eye(6), 0.01, gain)     # s @ I = s exactly
            assert _close(new.W, old.W) and math.isclose(norm, old.weight_norm, rel_tol=RTOL)
            assert new.frobenius() == norm and math.isclose(new.weight_norm, norm, rel_tol=RTOL)
            if w_max > 0.0:
                assert norm <= w_max * (1.0 + 1e-12)


def test_network_weights_setter_and_scratch_column():
    """W is a view of [W | scratch]: assigning copies, estimate's scratch write never shows in W,
    and a kept reference still rolls back (the controller's advance)."""
    net = RbfNetwork(8, 12, 2.0, 1.0, 0.1, 0.0, 1, True)
    W0 = rng.normal(size=net.W.shape)
    net.W = W0
    assert _same_bits(net.W, W0) and net.W is not W0
    kept = net.W
    h, _, hh = net.estimate([0.1] * 6, [0.2] * 6)
    assert _same_bits(net.W, W0)
    net.adapt(h, hh, [1.0] * 6, 0.01)
    assert not _same_bits(net.W, W0) and _same_bits(kept, W0)
    net.W = kept
    assert _same_bits(net.W, W0) and net.frobenius() == math.sqrt(float(np.vdot(W0, W0)))
    # A rolled-back adaptation retried (W assigned between estimate and adapt) is the same
    # adaptation as the first.
    once = RbfNetwork(8, 12, 2.0, 1.0, 0.1, 0.0, 1, True)
    once.W = W0
    h, _, hh = once.estimate([0.1] * 6, [0.2] * 6)
    first = once.adapt(h, hh, [1.0, -2.0, 3.0, 0.5, 0.0, 1e3], 0.01, 1.5)
    W1 = once.W
    once.W = W0
    assert once.adapt(h, hh, [1.0, -2.0, 3.0, 0.5, 0.0, 1e3], 0.01, 1.5) == first
    assert _same_bits(once.W, W1)
    # A deep copy (its views become separate arrays) computes as the original.
    import copy
    twin = copy.deepcopy(once)
    for net in (once, twin):
        net.features_squashed([0.3] * 6, [0.1] * 6)
    a, b = once.estimate([0.1] * 6, [0.2] * 6), twin.estimate([0.1] * 6, [0.2] * 6)
    assert _same_bits(a[0], b[0]) and a[1:] == b[1:]
    assert once.adapt(a[0], a[2], [1.0] * 6, 0.01) == twin.adapt(b[0], b[2], [1.0] * 6, 0.01)
    assert _same_bits(once.W, twin.W) and twin.W.base is twin._Wa


# --------------------------------------------------------------------- the whole step
SCENARIO = Scenario.load("paper")
BASE = {**SCENARIO.controller_params("ptnsmc"), "report_allocation": "on"}
CONFIGS = {
    "bounded": BASE,
    "unbounded": {**BASE, "demand_bounding": "off"},
    "trigger": {**BASE, "trigger": "relative", "et_delta": 0.2, "et_m": 0.02},
    "no allocation report": {**BASE, "report_allocation": "off"},
    "fins, tau_limit": {**BASE, "actuation": "fins", **{
        f"tau_limit[{i + 1}]": v for i, v in enumerate([2000, 5000, 5000, 500, 5000, 5000])}},
    "ftsmc": {**BASE, "law": "ftsmc"},
    "lqr": {**BASE, "law": "lqr"},
    "bluerov2": {**BASE, "vehicle": "bluerov2", "damping": "linear"},
    "boat (passive axes)": {**BASE, "vehicle": "boat"},
    "paper C, linear D, no restoring": {**BASE, "coriolis": "paper", "damping": "linear",
                                       "restoring": "ignore"},
    "network off": {**BASE, "nn": "off"},
    "network without bias, s_norm off": {**BASE, "nn_bias": "off", "nn_s_norm": 0.0},
    "projection, no leak": {**BASE, "nn_w_max": 0.5, "nn_sigma_w": 0.0},
    "tanh switching": {**BASE, "switching": "tanh"},
    "sign switching, unbounded": {**BASE, "switching": "sign", "demand_bounding": "off"},
    "line": {**BASE, "traj_type": "line"},
    "station": {**BASE, "traj_type": "station"},
    "los": {**BASE, "guidance": "los"},
    "fins, network off": {**BASE, "actuation": "fins", "nn": "off"},
}


#: Outputs whose timing issue 18 changed: published at evaluate (before the adaptation /
#: observer prediction of advance), where the oracle published them after.
SHIFTED = ("W_norm",)
#: Outputs added after the oracle was frozen (issue 16: the observer's estimate band, 0 without
#: an observer, as in every configuration here).
ADDED = {"estimate_band": 0.0}


def _params(cfg):
    return {k: v for k, v in cfg.items() if v is not None}


def _edge_states(n):
    """bench_controller's states with edges mixed in: zero surge speed, the pitch beyond the
    guard, fast velocities (3 m/s), an attitude wound up past pi. (Not velocities beyond the
    law's ceilings: there the nominal terms, ~1e6 N, cancel to wrenches of ~10 N, and any
    re-associated sum, the commit before this one's included, differs by ~1e-11 normwise
    while it is 1e-16 of the terms.)"""
    etas, nus = _states(n, seed=1)
    for k in range(0, n, 7):
        nus[k][0] = 0.0
    for k in range(3, n, 11):
        etas[k][4] = 1.5
    for k in range(5, n, 13):
        nus[k] = nus[k] * 10.0
    for k in range(2, n, 17):
        etas[k][3:] += 7.0
    return etas, nus


@pytest.mark.parametrize("edges", [False, True], ids=["bench states", "edge states"])
@pytest.mark.parametrize("name", list(CONFIGS))
def test_step_matches_oracle(name, edges):
    """400 of bench_controller's seeded states (or the edge states) through both
    controllers: every output within 1e-12 (normwise) of the oracle's, and the discrete
    outputs equal; with the network off (no re-associated kernel but M x, J x, e . e_dot
    on the path) likewise."""
    params = _params(CONFIGS[name])
    # the oracle predates the attitude envelope's verdict (envelope.py, on by default since):
    # the step is compared with it off
    new = TrackingController({**params, "envelope_check": "off"})
    old = oracle.tracking.TrackingController(params)
    etas, nus = _edge_states(400) if edges else _states(400)
    worst = 0.0
    for k, (eta, nu) in enumerate(zip(etas, nus)):
        a = new.step(0.01 * k, 0.01, eta, nu)
        b = old.step(0.01 * k, 0.01, eta, nu)
        assert set(a) == set(b) | set(ADDED)
        assert all(a[key] == value for key, value in ADDED.items())
        for key, vb in b.items():
            va = a[key]
            if key in SHIFTED:
                continue
            if key in ("saturated", "capped", "event", "events", "fin_authority",
                       "bound_guaranteed", "T_used", "T2_used", "bound_s"):
                assert va == vb, (name, k, key)
                continue
            assert _close(va, vb), (name, k, key, va, vb)
            vb_ = np.asarray(vb, dtype=float)
            if np.max(np.abs(vb_), initial=0.0) > 0.0:
                worst = max(worst, float(np.max(np.abs(np.asarray(va) - vb_)) / np.max(np.abs(vb_))))
    assert new.feasibility == old.feasibility
    if new.network is not None:
        assert _close(new.network.W, old.network.W)
    print(f"{name}: worst normwise relative difference {worst:.2e}")


def test_refused_advance_retried_is_the_clean_step():
    """An advance refused for non-finite weights (dt = nan) leaves everything as before it;
    advancing the same evaluation again then gives the clean step's weights to the last bit
    (the network's scratch column is rewritten after the rollback)."""
    etas, nus = _states(30)
    clean, retried = TrackingController(BASE), TrackingController(BASE)
    for k in range(30):
        clean.step(0.01 * k, 0.01, etas[k], nus[k])
        retried.evaluate(0.01 * k, etas[k], nus[k])
        if k % 3 == 1:
            W = retried.network.W
            with pytest.raises(ValueError):
                retried.advance(float("nan"))
            assert _same_bits(retried.network.W, W)
        retried.advance(0.01)
        assert _same_bits(retried.network.W, clean.network.W)
        assert all(_same_bits(retried.out[key], clean.out[key]) for key in clean.out)


def test_trigger_decisions_match_oracle():
    """decide (written out, max over the pairs instead of abs) decides as the oracle's for
    every rule, signed zeros and NaN included; transmit's held command bit for bit."""
    import _controller_oracle.trigger as o_trigger
    from controller.trigger import EventTrigger
    scale = [100.0, 200.0, 300.0, 10.0, 20.0, 30.0]
    specials = [0.0, -0.0, float("nan"), 1e300, -1e-300]
    for rule in ("fixed", "relative", "switching", "periodic", "none"):
        new = EventTrigger(rule, 0.2, 0.05, 1.0, 0.1, scale)
        old = o_trigger.EventTrigger(rule, 0.2, 0.05, 1.0, 0.1, scale)
        for k in range(3000):
            u = rng.normal(size=6) * np.array(scale) * rng.choice([0.01, 0.3, 3.0])
            if k % 4 == 0:
                u[rng.integers(6)] = rng.choice(specials)
            if k % 9 == 0 and new.held is not None:
                u = np.array(new.held) * np.array(scale)      # no change at all
            t = 0.01 * k
            a, b = new.decide(t, u.tolist()), old.decide(t, u)
            assert a == b, (rule, k, u)
            if a and rng.random() < 0.5:
                new.transmit(t, u.tolist())
                old.transmit(t, u)
                assert _same_bits(new.held, old.held)


def test_network_rollback_and_trigger_transmit_of_decide_s_list():
    """RbfNetwork.checkpoint / rollback (the advance's rollback) give back the weights and their
    norm to the last bit, and the step retried after it is the step without it; the weight view
    made on the first read after adapt is the [W | h] array's. EventTrigger.transmit of the list
    decide saw holds the values a fresh copy of it gives."""
    net = RbfNetwork(8, 12, 2.0, 1.0, 0.1, 0.0, 1, True)
    twin = RbfNetwork(8, 12, 2.0, 1.0, 0.1, 0.0, 1, True)
    for k in range(5):
        lin, sq = rng.normal(size=6).tolist(), rng.normal(size=6).tolist()
        sA = (rng.normal(size=6) * 100).tolist()
        h, _, hh = net.estimate(lin, sq)
        token, W0, n0 = net.checkpoint(), net.W.copy(), net.frobenius()
        net.adapt(h, hh, [1e3] * 6, 0.01)
        assert not _same_bits(net.W, W0) and net.W.base is net._Wa
        net.rollback(token)
        assert _same_bits(net.W, W0) and net.frobenius() == n0
        norm = net.adapt(h, hh, sA, 0.01, 1.5)
        ht, _, hht = twin.estimate(lin, sq)
        assert twin.adapt(ht, hht, sA, 0.01, 1.5) == norm and _same_bits(net.W, twin.W)
    from controller.trigger import EventTrigger
    scale = [100.0, 200.0, 300.0, 10.0, 20.0, 30.0]
    same, fresh = (EventTrigger("relative", 0.2, 0.05, 1.0, 0.1, scale) for _ in range(2))
    sent = 0
    for k in range(300):
        u = (rng.normal(size=6) * np.array(scale) * rng.choice([0.01, 0.3, 3.0])).tolist()
        t = 0.01 * k
        decided = same.decide(t, u)
        assert decided == fresh.decide(t, list(u))
        if decided:
            same.transmit(t, u)
            fresh.transmit(t, list(u))
            assert _same_bits(same.held, fresh.held)
            sent += 1
    assert 10 < sent < 300
