"""Feasibility check of the predefined-time design (DESIGN §5, "practical limits").

With an unbounded wrench the bound T2 + T holds whatever the initial error; with real
actuators it cannot, because phi(e) commands a velocity of about
    ||phi(e0)|| = r0^(1-a) exp(r0^a) / (a T)      (weighted units)
at the start of the sliding phase. This module computes, for an initial error and a
design (T, T2, a, c, d, k, Lambda), the *ideal* closed-loop error response (the error
dynamics the law imposes, e_ddot = v(e, e_dot), which do not depend on the vehicle), the
peak velocity, acceleration and wrench it demands of the vehicle, and the smallest T
that keeps the velocity (and optionally the wrench) within given limits.
"""
from __future__ import annotations

import math

import numpy as np

from .laws.ptnsmc import Ptnsmc, surface_gain
from .vehicle.nominal import NominalModel


def ideal_response(e0, edot0, law: Ptnsmc, dt: float = 0.01, t_end: float | None = None,
                   settled: float = 0.0):
    """Integrate e_ddot = v(e, e_dot) of the law (RK4, weighted units).

    Returns ``(t, e, edot, eddot)`` arrays; ``t_end`` defaults to 1.2 (T2 + T). With
    ``settled > 0`` the integration stops once ||e|| and ||e_dot|| are both below it
    (the peaks of the demand are all behind by then).
    """
    e = np.asarray(e0, dtype=float).copy()
    ed = np.asarray(edot0, dtype=float).copy()
    t_end = 1.2 * law.bound if t_end is None else t_end
    n = int(math.ceil(t_end / dt))
    ts = np.arange(n + 1) * dt
    E, ED, EDD = np.empty((n + 1, e.size)), np.empty((n + 1, e.size)), np.empty((n + 1, e.size))

    def f(e_, ed_):
        return law.command(e_, ed_)[0]

    for i in range(n + 1):
        a1 = f(e, ed)
        E[i], ED[i], EDD[i] = e, ed, a1
        if i == n:
            break
        if settled > 0.0 and float(e @ e) < settled ** 2 and float(ed @ ed) < settled ** 2:
            return ts[:i + 1], E[:i + 1], ED[:i + 1], EDD[:i + 1]
        k1e, k1v = ed, a1
        k2e, k2v = ed + 0.5 * dt * k1v, f(e + 0.5 * dt * k1e, ed + 0.5 * dt * k1v)
        k3e, k3v = ed + 0.5 * dt * k2v, f(e + 0.5 * dt * k2e, ed + 0.5 * dt * k2v)
        k4e, k4v = ed + dt * k3v, f(e + dt * k3e, ed + dt * k3v)
        e = e + dt / 6.0 * (k1e + 2 * k2e + 2 * k3e + k4e)
        ed = ed + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return ts, E, ED, EDD


def check(e0_si, lam, T: float, T2: float, a: float = 0.5, c: float = 2.0, d: float = 0.25,
          k: float = 0.05, eps: float = 1e-3, reference_velocity=None, initial_velocity=None,
          v_max: float | None = None,
          tau_max=None, band: float = 0.05, dt: float = 0.02, boundary: float = 0.02,
          T_cap: float = 1000.0) -> dict:
    """Peak demand of a design for one initial error, and the smallest feasible T.

    Parameters
    ----------
    e0_si : 6 floats
        Initial error eta0 - eta_d(0) in SI units (m, rad).
    lam : 6 floats
        The diagonal of Lambda.
    reference_velocity : 6 floats, optional
        eta_d_dot(0).
    initial_velocity : 6 floats, optional
        eta_dot(0) of the vehicle (default at rest): e_dot(0) = Lambda (eta_dot(0) - eta_d_dot(0)).
    v_max : float, optional
        Speed limit of the vehicle (m/s) for the smallest-T search.
    tau_max : 6 floats, optional
        Wrench limits (N, N m; 0 = no limit on that axis); the wrench demand is
        estimated as |M a + D v| per axis with the nominal model (a, v the SI
        acceleration and velocity of the ideal error response).
    """
    lam = np.asarray(lam, dtype=float)
    e0 = lam * np.asarray(e0_si, dtype=float)
    vd = np.zeros(6) if reference_velocity is None else np.asarray(reference_velocity, dtype=float)
    v0 = np.zeros(6) if initial_velocity is None else np.asarray(initial_velocity, dtype=float)
    edot0 = lam * (v0 - vd)
    nominal = NominalModel()

    def demand(T_):
        law = Ptnsmc(T_, T2, a, c, d, k, eps, "sat", boundary)
        # Resolve the fastest time scales of the law: the patch gain g(eps) ~ 1/(a T eps^a)
        # and the boundary layer's k / Phi_b.
        step = min(dt, 0.1 / surface_gain(eps, a, T_, eps), 0.2 * boundary / max(k, 1e-9))
        t, E, ED, EDD = ideal_response(e0, edot0, law, step, settled=0.1 * band)
        vel = ED / lam + vd            # SI velocity of the vehicle (reference + error rate)
        acc = EDD / lam
        speed = np.linalg.norm(vel[:, :3], axis=1)
        wrench = np.abs(acc @ nominal.M.T + vel @ nominal.D.T)
        above = np.nonzero(np.linalg.norm(E, axis=1) >= band)[0]
        settle = float(t[above[-1] + 1]) if len(above) and above[-1] + 1 < len(t) else (
            0.0 if not len(above) else math.inf)
        return {"peak_speed_m_s": float(speed.max()),
                "peak_acceleration": [float(x) for x in np.abs(acc).max(axis=0)],
                "peak_wrench": [float(x) for x in wrench.max(axis=0)],
                "ideal_settling_time_s": settle, "bound_s": T2 + T_}

    r0 = float(np.linalg.norm(e0))
    report = {
        "r0_weighted": r0,
        "analytic_peak_sliding_rate_weighted": r0 * surface_gain(r0, a, T, eps),
        "analytic_sliding_time_s": T * (1.0 - math.exp(-r0 ** a)),
        "design": {"T": T, "T2": T2, "a": a, "c": c, "d": d, "k": k, "Lambda": lam.tolist()},
        **demand(T),
    }

    def feasible(T_):
        try:
            dem = demand(T_)
        except (OverflowError, FloatingPointError, ValueError):
            return False          # the ideal response itself blows up: certainly infeasible
        ok = math.isfinite(dem["peak_speed_m_s"])
        if v_max is not None:
            ok &= dem["peak_speed_m_s"] <= v_max
        if tau_max is not None:
            lim = np.asarray(tau_max, dtype=float)
            ok &= bool(np.all((lim <= 0) | (np.asarray(dem["peak_wrench"]) <= lim)))
        return ok

    if v_max is not None or tau_max is not None:
        report["limits"] = {"v_max": v_max, "tau_max": None if tau_max is None else list(tau_max)}
        report["feasible"] = bool(feasible(T))
        # Bisection on T between an infeasible and a feasible value (demand falls with T).
        lo, hi = 0.0, max(T, 1.0)
        while not feasible(hi):
            lo, hi = hi, 2.0 * hi
            if hi > T_cap:
                # The sliding phase is not what breaks the limit: the reaching phase
                # (T2 and k) or the reference itself demands more than allowed.
                report["smallest_feasible_T_s"] = None
                report["infeasible_reason"] = (f"limits not met for any T <= {T_cap:g} s: the "
                                               "reaching phase (T2, k) or the reference itself "
                                               "demands more")
                return report
        while hi - lo > 0.01 * hi:
            mid = 0.5 * (lo + hi)
            if feasible(mid):
                hi = mid
            else:
                lo = mid
        report["smallest_feasible_T_s"] = hi
    return report
