"""Predefined-time nonsingular sliding-mode control (paper eqs. 19-21, corrected: DESIGN §5).

All quantities are in the weighted error coordinates e = Lambda (eta - eta_d) (angles
wrapped), e_dot = Lambda (J nu - eta_d_dot). The law produces the weighted error
acceleration command v; the tracking controller turns it into a wrench with
tau = C nu + D nu + g + M J^-1 (eta_d_ddot - J_dot nu + Lambda^-1 v) - tau_d_hat (eq. 21).

* Sliding variable (eq. 19): s = e_dot + phi(e), phi(e) = e exp(r^a) / (a T r^a), r = ||e||.
  On s = 0, r settles in T (1 - exp(-r0^a)) < T for every r0.
* Its Jacobian (eq. 20, corrected):
  Phi(e) = exp(r^a)/(aT) [ r^-a (I - a e_hat e_hat^T) + a e_hat e_hat^T ].
  Phi ~ r^-a is singular at r = 0, so for r < eps phi is continued linearly:
  phi(e) = g(eps) e with g(eps) = exp(eps^a)/(aT eps^a), Phi = g(eps) I.
* Reaching law: s_dot = -k sw(s) - rho(s), rho(s) = s exp(||s||^(cd)) / (c d T2 ||s||^(cd)),
  c >= 1, 0 < d <= 1/c: s reaches 0 within T2 when k exceeds the network's residual.
  The error therefore settles within T2 + T.
"""
from __future__ import annotations

import math

import numpy as np

from .switching import switching


def surface_gain(r: float, a: float, T: float, eps: float) -> float:
    """g(r) = exp(r^a) / (a T r^a), frozen at g(eps) inside the nonsingular patch r < eps."""
    rr = max(r, eps)
    ra = rr ** a
    return math.exp(ra) / (a * T * ra)


def phi(e: np.ndarray, a: float, T: float, eps: float) -> np.ndarray:
    """phi(e) of the sliding variable (eq. 19), with the linear patch for ||e|| < eps."""
    return e * surface_gain(math.sqrt(float(e @ e)), a, T, eps)


def phi_jacobian(e: np.ndarray, a: float, T: float, eps: float) -> np.ndarray:
    """Phi(e) = d phi / d e (eq. 20 as corrected in DESIGN §5); g(eps) I inside the patch."""
    n = e.shape[0]
    r = math.sqrt(float(e @ e))
    if r < eps:
        return surface_gain(eps, a, T, eps) * np.eye(n)
    ra = r ** a
    eh = e / r
    P = np.outer(eh, eh)
    return (math.exp(ra) / (a * T)) * ((np.eye(n) - a * P) / ra + a * P)


def phi_jacobian_times(e: np.ndarray, x: np.ndarray, a: float, T: float, eps: float) -> np.ndarray:
    """Phi(e) x without forming Phi (eq. 20 corrected): same value as phi_jacobian(e) @ x."""
    r = math.sqrt(float(e @ e))
    if r < eps:
        return surface_gain(eps, a, T, eps) * x
    ra = r ** a
    eh = e / r
    ex = float(eh @ x)
    return (math.exp(ra) / (a * T)) * ((x - a * ex * eh) / ra + a * ex * eh)


def reaching_term(s: np.ndarray, c: float, d: float, T2: float) -> np.ndarray:
    """rho(s) = s exp(||s||^(cd)) / (c d T2 ||s||^(cd)); rho(0) = 0 (continuous, cd < 1)."""
    ns = math.sqrt(float(s @ s))
    if ns == 0.0:
        return np.zeros_like(s)
    p = ns ** (c * d)
    return s * (math.exp(p) / (c * d * T2 * p))


class Ptnsmc:
    """The paper's predefined-time law in weighted coordinates (DESIGN §5).

    Parameters
    ----------
    T, T2 : float
        Sliding-phase and reaching-phase time parameters (s); the bound is T2 + T.
    a : float
        Exponent of the surface, 0 < a < 1.
    c, d : float
        Reaching-law exponents, c >= 1, 0 < d <= 1/c.
    k : float
        Switching gain (weighted units per s^2); must exceed the network's residual.
    eps : float
        Radius of the nonsingular patch (weighted units).
    switch : {"sign", "sat", "tanh"}, boundary : float
        sgn or boundary layer of width ``boundary``.
    """

    name = "ptnsmc"

    def __init__(self, T=40.0, T2=10.0, a=0.5, c=2.0, d=0.25, k=0.05, eps=1e-3,
                 switch="sat", boundary=0.02):
        if not 0.0 < a < 1.0:
            raise ValueError(f"a must satisfy 0 < a < 1, got {a!r}")
        if not (T > 0.0 and T2 > 0.0):
            raise ValueError(f"T and T2 must be > 0, got T = {T!r}, T2 = {T2!r}")
        if not (c >= 1.0 and 0.0 < d <= 1.0 / c + 1e-12):
            raise ValueError(f"need c >= 1 and 0 < d <= 1/c, got c = {c!r}, d = {d!r}")
        if c * d >= 1.0:
            raise ValueError(f"need c d < 1 for a continuous reaching term, got c d = {c * d!r}")
        self.T, self.T2, self.a, self.c, self.d = float(T), float(T2), float(a), float(c), float(d)
        self.k, self.eps, self.switch, self.boundary = float(k), float(eps), switch, float(boundary)

    @property
    def bound(self) -> float:
        """Predefined settling-time bound T2 + T (DESIGN §5)."""
        return self.T2 + self.T

    def sliding_variable(self, e, edot) -> np.ndarray:
        """s = e_dot + phi(e) (eq. 19)."""
        return edot + phi(e, self.a, self.T, self.eps)

    def command(self, e: np.ndarray, edot: np.ndarray):
        """Weighted acceleration command v = -Phi(e) e_dot - k sw(s) - rho(s), and s.

        Same values as composing :func:`phi`, :func:`phi_jacobian_times` and
        :func:`reaching_term`, with the norms and exponentials computed once.
        """
        a, T, eps = self.a, self.T, self.eps
        r2 = float(e @ e)
        r = math.sqrt(r2)
        if r < eps:
            alpha = surface_gain(eps, a, T, eps)     # phi = alpha e, Phi = alpha I
            beta = 0.0
        else:
            # Phi(e) e_dot = alpha e_dot + beta e with alpha = g(r) = exp(r^a) / (a T r^a) and
            # beta = exp(r^a) / T (1 - r^-a) (e . e_dot) / r^2 (eq. 20 corrected, expanded).
            ra = r ** a
            ex = math.exp(ra)
            alpha = ex / (a * T * ra)
            beta = ex / T * (1.0 - 1.0 / ra) * float(e @ edot) / r2
        s = edot + alpha * e
        v = -alpha * edot - self.k * switching(s, self.switch, self.boundary)
        if beta != 0.0:
            v -= beta * e
        ns = math.sqrt(float(s @ s))
        if ns > 0.0:
            cd = self.c * self.d
            pw = ns ** cd
            v -= s * (math.exp(pw) / (cd * self.T2 * pw))
        return v, s
