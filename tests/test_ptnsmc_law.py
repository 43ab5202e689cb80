"""PTNSMC math (paper eqs. 19-21 as corrected in DESIGN §5) and the finite-time baseline."""
import math

import numpy as np
import pytest

from controller.feasibility import ideal_response
from controller.laws.ftsmc import Ftsmc
from controller.laws.ptnsmc import (Ptnsmc, phi, phi_jacobian, phi_jacobian_times, reaching_term,
                                    surface_gain)

A, T, EPS = 0.5, 20.0, 1e-3
rng = np.random.default_rng(42)
POINTS = [rng.normal(size=6) * s for s in (0.01, 0.3, 1.0, 3.0, 10.0) for _ in range(4)]


@pytest.mark.parametrize("e", POINTS)
def test_jacobian_matches_finite_differences(e):
    """Phi(e) = d phi / d e (eq. 20 corrected), away from the patch."""
    J = phi_jacobian(e, A, T, EPS)
    h = 1e-7 * max(1.0, np.linalg.norm(e))
    fd = np.column_stack([(phi(e + h * v, A, T, EPS) - phi(e - h * v, A, T, EPS)) / (2 * h)
                          for v in np.eye(6)])
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-8 * np.abs(J).max())
    x = rng.normal(size=6)
    np.testing.assert_allclose(phi_jacobian_times(e, x, A, T, EPS), J @ x, rtol=1e-12, atol=1e-14)


def test_surface_value_matches_eq19():
    e = np.array([3.0, -1.0, 0.5, 0.1, 0.0, 0.2])
    r = np.linalg.norm(e)
    np.testing.assert_allclose(phi(e, A, T, EPS), e * math.exp(r ** A) / (A * T * r ** A))


def test_nonsingular_patch_is_linear_and_continuous():
    e_in = np.array([2e-4, -3e-4, 1e-4, 0, 0, 0])
    g = surface_gain(EPS, A, T, EPS)
    np.testing.assert_allclose(phi_jacobian(e_in, A, T, EPS), g * np.eye(6))
    np.testing.assert_allclose(phi(e_in, A, T, EPS), g * e_in)
    d = np.ones(6) / math.sqrt(6)
    inside, outside = phi(d * EPS * (1 - 1e-9), A, T, EPS), phi(d * EPS * (1 + 1e-9), A, T, EPS)
    np.testing.assert_allclose(inside, outside, rtol=1e-6)
    # At e = 0 nothing is singular.
    assert np.all(np.isfinite(phi_jacobian(np.zeros(6), A, T, EPS)))


def test_reaching_term_vanishes_continuously():
    assert np.all(reaching_term(np.zeros(6), 2.0, 0.25, 10.0) == 0.0)
    small = reaching_term(np.full(6, 1e-8), 2.0, 0.25, 10.0)
    assert np.linalg.norm(small) < 1e-3


@pytest.mark.parametrize("r0", [0.1, 1.0, 5.0, 30.0])
def test_sliding_phase_settles_in_predefined_time(r0):
    """On s = 0, ||e|| obeys V' = -exp(V^a) V^(1-a) / (aT), so exp(-V^a) grows at 1/T:
    r0 -> r takes T (exp(-r^a) - exp(-r0^a)), and reaching 0 takes T (1 - exp(-r0^a)) < T."""
    e = np.zeros(6)
    e[0] = r0
    r_end = 1e-3
    expected = T * (math.exp(-r_end ** A) - math.exp(-r0 ** A))
    dt, t = 1e-4, 0.0
    while np.linalg.norm(e) > r_end:
        k1 = -phi(e, A, T, 1e-9)
        k2 = -phi(e + 0.5 * dt * k1, A, T, 1e-9)
        e = e + dt * k2
        t += dt
    assert t == pytest.approx(expected, abs=2e-3 * T)
    assert T * (1.0 - math.exp(-r0 ** A)) < T


def test_ideal_closed_loop_meets_the_bound_for_any_initial_error():
    law = Ptnsmc(T=20.0, T2=5.0, k=0.05, switch="sign")
    for scale in (0.1, 1.0, 3.0, 10.0):
        e0 = np.array([1.0, -0.5, 0.3, 0.1, 0.0, 0.2]) * scale
        t, E, _, _ = ideal_response(e0, np.zeros(6), law, dt=0.001, t_end=law.bound * 1.05)
        r = np.linalg.norm(E, axis=1)
        assert r[t >= law.bound].max() < 1e-3        # reached 0 (to the patch) by T2 + T


@pytest.mark.parametrize("kwargs,match", [({"a": 1.0}, "0 < a < 1"), ({"T": 0.0}, "T and T2"),
                                          ({"c": 2.0, "d": 0.6}, "d <= 1/c"),
                                          ({"c": 1.0, "d": 1.0}, "c d < 1")])
def test_invalid_designs_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Ptnsmc(**kwargs)


def test_ftsmc_surface_time_grows_with_error():
    law = Ftsmc()
    times = [law.settling_time_on_surface(e0) for e0 in (0.1, 1.0, 10.0)]
    assert times[0] < times[1] < times[2]
    # Check the closed form against the surface dynamics e_dot = -sig(e / beta)^(1/gamma).
    e, t, dt = 1.0, 0.0, 1e-4
    while e > 0 and t < 100:
        e -= dt * (e / law.beta) ** (1 / law.gamma)
        t += dt
    assert t == pytest.approx(times[1], rel=0.01)


def test_ftsmc_command_has_no_singularity():
    law = Ftsmc()
    v, s = law.command(np.zeros(6), np.zeros(6))
    assert np.all(np.isfinite(v)) and np.all(v == 0)
    v, _ = law.command(np.full(6, 1e-12), np.full(6, -1e-12))
    assert np.all(np.isfinite(v))


@pytest.mark.parametrize("switch", ["sign", "sat", "tanh"])
def test_command_equals_composition_of_the_equations(switch):
    """The expanded hot-path command equals -Phi(e) e_dot - k sw(s) - rho(s) built from the
    separate functions (eqs. 19-20 corrected and the reaching law), inside and outside the patch."""
    from controller.laws.switching import switching
    law = Ptnsmc(k=0.3, switch=switch)
    for scale in (1e-5, 0.01, 1.0, 5.0):
        e, ed = rng.normal(size=6) * scale, rng.normal(size=6)
        v, s = law.command(e, ed)
        s_ref = ed + phi(e, law.a, law.T, law.eps)
        v_ref = (-phi_jacobian(e, law.a, law.T, law.eps) @ ed
                 - law.k * switching(s_ref, switch, law.boundary)
                 - reaching_term(s_ref, law.c, law.d, law.T2))
        np.testing.assert_allclose(s, s_ref, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(v, v_ref, rtol=1e-10, atol=1e-12)
