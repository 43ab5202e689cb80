"""Predefined-time neural sliding-mode control (paper eqs. 19-21, corrected: DESIGN §5).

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
  The error therefore settles within T2 + T (T2 / lambda + T under a mass error,
  controller.bounds).

Demand bounding (docs/controller.md, "Demand-bounded PTNSMC"). The surface asks for a
closing velocity ||phi(e)|| ~ r^(1-a) exp(r^a) / (aT) that no vehicle can fly for large r.
With caps on the closing speed (SI, per block: linear m/s, angular rad/s) the surface is
scaled by one scalar, phi_b(e) = kappa(e) phi(e), kappa = min(1, v_max / ||W_p phi||,
w_max / ||W_a phi||) with W = Lambda^-1, so phi_b stays parallel to e and, on s = 0, the
binding block closes at exactly its cap. The reaching acceleration -k sw(s) - rho(s) is
scaled the same way against acceleration caps. Where no cap binds, the law *is* the
paper's law, bit for bit; the feasibility check (controller.feasibility) says in advance
whether a start keeps the caps inactive long enough for the bound to hold.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import Param
from .switching import switching_list

#: exp() arguments are clamped here: exp(300) ~ 2e130 keeps every product finite, and no
#: physical design comes near it (it is a numerical ceiling, not a tuning).
EXP_CEIL = 300.0

PTNSMC_PARAMETERS = [
    Param("T_pre", 40.0, "s", "PTNSMC sliding-phase time T (eq. 19)", lo=0.0, lo_open=True),
    Param("T2", 10.0, "s", "PTNSMC reaching-phase time T2; settling bound T2 / lambda + T",
          lo=0.0, lo_open=True),
    Param("a", 0.5, "1", "PTNSMC surface exponent, 0 < a < 1", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    Param("c", 2.0, "1", "Reaching-law exponent c >= 1", lo=1.0, hi=10.0),
    Param("d", 0.25, "1", "Reaching-law exponent 0 < d <= 1/c", lo=0.0, hi=1.0, lo_open=True),
    Param("eps", 1e-3, "1", "Radius of the nonsingular patch of the surface (weighted)",
          lo=0.0, lo_open=True, hi=1.0),
    Param("demand_bounding", "on", "", "Demand-bounded PTNSMC: scale the surface and the "
          "reaching acceleration to the caps below (off: the paper's law unbounded)",
          kind="string", choices=("on", "off")),
    Param("cap_speed", 3.0, "m/s", "Cap on the closing speed the surface demands, "
          "||Lambda^-1 phi(e)|| over x y z (0 = none)", lo=0.0),
    Param("cap_rate", 0.5, "rad/s", "Cap on the closing rate the surface demands over "
          "phi theta psi (0 = none)", lo=0.0),
    Param("cap_accel", 1.0, "m/s2", "Cap on the reaching acceleration over x y z (0 = none)",
          lo=0.0),
    Param("cap_ang_accel", 0.0, "rad/s2", "Cap on the reaching acceleration over phi theta psi "
          "(0 = none)", lo=0.0),
]


def surface_gain(r: float, a: float, T: float, eps: float) -> float:
    """g(r) = exp(r^a) / (a T r^a), frozen at g(eps) inside the nonsingular patch r < eps."""
    rr = max(r, eps)
    ra = rr ** a
    return math.exp(min(ra, EXP_CEIL)) / (a * T * ra)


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
    return s * (math.exp(min(p, EXP_CEIL)) / (c * d * T2 * p))


def sliding_time(r0: float, a: float, T: float) -> float:
    """Time for ||e|| to reach 0 from r0 on s = 0, T (1 - exp(-r0^a)) (DESIGN §5)."""
    return T * (1.0 - math.exp(-(r0 ** a)))


@dataclass(frozen=True)
class DemandCaps:
    """SI caps of the demand-bounded law (inf = none), and Lambda^-1 to express them.

    ``scale`` is Lambda^-1 (6): SI units per weighted unit, per axis. Blocks: x y z
    (linear) and phi theta psi (angular).
    """

    scale: tuple = (1.0,) * 6
    speed: float = math.inf
    rate: float = math.inf
    accel: float = math.inf
    ang_accel: float = math.inf

    @classmethod
    def from_params(cls, params, lam) -> "DemandCaps":
        def cap(name):
            value = params[name]
            return value if value > 0.0 else math.inf
        return cls(tuple(1.0 / float(x) for x in lam), cap("cap_speed"), cap("cap_rate"),
                   cap("cap_accel"), cap("cap_ang_accel"))

    def block_norms(self, x) -> tuple:
        """(||W_p x_p||, ||W_a x_a||): the SI linear and angular magnitudes of weighted x."""
        w = self.scale
        x0, x1, x2, x3, x4, x5 = x.tolist() if isinstance(x, np.ndarray) else x
        return (math.hypot(w[0] * x0, w[1] * x1, w[2] * x2),
                math.hypot(w[3] * x3, w[4] * x4, w[5] * x5))

    def factor(self, x, lin_cap: float, ang_cap: float) -> float:
        """Largest kappa in (0, 1] with kappa x within both caps (1 when none binds)."""
        n_lin, n_ang = self.block_norms(x)
        k = 1.0
        if n_lin * k > lin_cap:
            k = lin_cap / n_lin
        if n_ang * k > ang_cap:
            k = ang_cap / n_ang
        return k

    def block_factors(self, x, lin_cap: float, ang_cap: float) -> tuple:
        """(kappa_lin, kappa_ang) in (0, 1]: each block of x scaled into its own cap.

        Used on the reaching acceleration, where one common factor would let a binding
        linear cap take away the attitude loop's authority (measured: the roll loop then
        loses a vehicle whose nominal roll damping is not there at zero speed)."""
        n_lin, n_ang = self.block_norms(x)
        return (lin_cap / n_lin if n_lin > lin_cap else 1.0,
                ang_cap / n_ang if n_ang > ang_cap else 1.0)


class Ptnsmc:
    """The paper's predefined-time law in weighted coordinates (DESIGN §5).

    Parameters
    ----------
    T, T2 : float
        Sliding-phase and reaching-phase time parameters (s); the bound is T2 + T
        (T2 / lambda + T under a mass error, :mod:`controller.bounds`).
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
    caps : DemandCaps, optional
        Demand bounding (module docstring); None is the paper's unbounded law.
    """

    name = "ptnsmc"

    def __init__(self, T=40.0, T2=10.0, a=0.5, c=2.0, d=0.25, k=0.05, eps=1e-3,
                 switch="sat", boundary=0.02, caps: DemandCaps | None = None):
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
        self.caps = caps
        self._log_aT = math.log(self.a * self.T)
        # Per-design constants of the step (the same values the expressions give each call).
        self._alpha_eps = surface_gain(self.eps, self.a, self.T, self.eps)
        self._cd = self.c * self.d
        self._cdT2 = self._cd * self.T2
        self._cap = None if caps is None else (*(float(x) for x in caps.scale), float(caps.speed),
                                               float(caps.rate))
        # command_list's acceleration caps (DemandCaps.block_factors written out): None when
        # neither is finite (every factor is then 1, whatever the norms).
        self._acc = None if caps is None or not (caps.accel < math.inf or caps.ang_accel < math.inf) \
            else (*(float(x) for x in caps.scale), float(caps.accel), float(caps.ang_accel))
        self._sat = switch == "sat"
        self._neg_k = -self.k
        #: Which cap bound in the last :meth:`command` ("" when none): diagnostics.
        self.capped = ""

    @property
    def bound(self) -> float:
        """Predefined settling-time bound T2 + T of the exact model (DESIGN §5)."""
        return self.T2 + self.T

    def with_T(self, T: float, T2: float | None = None) -> "Ptnsmc":
        """The same design with another sliding-phase time T, and optionally reaching-phase
        time T2 (T_mode = auto)."""
        return Ptnsmc(T, self.T2 if T2 is None else T2, self.a, self.c, self.d, self.k, self.eps,
                      self.switch, self.boundary, self.caps)

    def sliding_variable(self, e, edot) -> np.ndarray:
        """s = e_dot + phi_b(e) (eq. 19; phi_b = phi where no cap binds)."""
        alpha, _ = self._surface(e, edot)
        return edot + alpha * e

    def _surface(self, e: np.ndarray, edot: np.ndarray):
        """(alpha, beta) with phi_b(e) = alpha e and Phi_b(e) e_dot = alpha e_dot + beta e
        (see :meth:`surface_terms`; e . e_dot by numpy, as the array API always did)."""
        return self.surface_terms(e.tolist(), edot.tolist(), e, edot)

    def surface_terms(self, el: list, edl: list, e=None, edot=None):
        """(alpha, beta) of :meth:`_surface` from e, e_dot as lists of floats.

        Paper surface (eq. 20 corrected, expanded): alpha = g(r) = exp(r^a) / (a T r^a),
        beta = g(r) a (r^a - 1) (e . e_dot) / r^2. A binding speed cap on block b (linear or
        angular) gives phi_b = cap e / n_b(e), n_b(e) = ||W_b e_b||, hence alpha = cap / n_b
        and beta = -alpha (e_b . W_b^2 e_dot_b) / n_b^2 (its exact Jacobian).

        e . e_dot: with the arrays ``e``, ``edot`` given, numpy's dot (the array API's
        value, bit for bit); without them, summed left to right in floats (re-associated:
        within 1e-15 relative of numpy's, tests/test_speed_oracle.py).
        """
        e0, e1, e2, e3, e4, e5 = el
        a = self.a
        r = math.hypot(e0, e1, e2, e3, e4, e5)
        if r < self.eps:
            alpha = self._alpha_eps
            beta = 0.0
            ra = -1.0
        else:
            ra = r ** a
            # log g: compared with the caps before exp, so a huge error cannot overflow
            # (min(x, EXP_CEIL) as the comparison min makes).
            log_g = ra - self._log_aT - a * math.log(r)
            alpha = math.exp(EXP_CEIL if EXP_CEIL < log_g else log_g)
            beta = None
        self.capped = ""
        cap = self._cap
        if cap is not None:
            # DemandCaps.block_norms and the binding cap, written out (the same operations; a
            # block norm is computed only for a finite cap, the only case that reads it).
            w0, w1, w2, w3, w4, w5, speed, rate = cap
            best, which = math.inf, ""
            if speed < math.inf:
                n_lin = math.hypot(w0 * e0, w1 * e1, w2 * e2)
                if n_lin > 0.0:
                    best, which = speed / n_lin, "speed"
            if rate < math.inf:
                n_ang = math.hypot(w3 * e3, w4 * e4, w5 * e5)
                if n_ang > 0.0 and rate / n_ang < best:
                    best, which = rate / n_ang, "rate"
            if which and best < alpha:
                d0, d1, d2, d3, d4, d5 = edl
                # sum() of the three terms, from its start 0 (signed zeros as sum's).
                if which == "speed":
                    proj = 0 + w0 * w0 * e0 * d0 + w1 * w1 * e1 * d1 + w2 * w2 * e2 * d2
                    nb = n_lin
                else:
                    proj = 0 + w3 * w3 * e3 * d3 + w4 * w4 * e4 * d4 + w5 * w5 * e5 * d5
                    nb = n_ang
                self.capped = which
                return best, -best * proj / (nb * nb)
        if beta is None:
            if e is not None:
                dot = float(e @ edot)
            else:
                d0, d1, d2, d3, d4, d5 = edl
                dot = e0 * d0 + e1 * d1 + e2 * d2 + e3 * d3 + e4 * d4 + e5 * d5
            beta = alpha * a * (ra - 1.0) * dot / (r * r)
        return alpha, beta

    def command(self, e: np.ndarray, edot: np.ndarray):
        """Weighted acceleration command v = -Phi_b(e) e_dot + mu (-k sw(s) - rho(s)), and s.

        mu = 1 unless an acceleration cap binds (demand bounding); with no cap binding this
        is the paper's -Phi(e) e_dot - k sw(s) - rho(s), with the norms and exponentials
        computed once (same values as composing :func:`phi`, :func:`phi_jacobian_times` and
        :func:`reaching_term`). Arrays in and out (:meth:`command_list` does the work).
        """
        v, s, _ = self.command_list(e.tolist(), edot.tolist(), e, edot)
        return np.array(v), np.array(s)

    def command_list(self, el: list, edl: list, e=None, edot=None):
        """:meth:`command` on lists of floats: ``(v, s, ||s||)`` as lists and a float.

        Element-wise the same operations as numpy's (so the same bits); only e . e_dot is
        re-associated when the arrays ``e``, ``edot`` are not passed (:meth:`surface_terms`;
        tests/test_speed_oracle.py compares both with the oracle).
        """
        alpha, beta = self.surface_terms(el, edl, e, edot)
        capped = self.capped
        e0, e1, e2, e3, e4, e5 = el
        d0, d1, d2, d3, d4, d5 = edl
        s0, s1, s2, s3, s4, s5 = s = [d0 + alpha * e0, d1 + alpha * e1, d2 + alpha * e2,
                                      d3 + alpha * e3, d4 + alpha * e4, d5 + alpha * e5]
        k = self._neg_k
        if self._sat:
            # switching_list's sat written out: k * min(max(s_i / Phi_b, -1), 1), the same
            # comparisons (NaN and signed zeros as there).
            b = self.boundary
            x = s0 / b
            r0 = k * (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))
            x = s1 / b
            r1 = k * (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))
            x = s2 / b
            r2 = k * (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))
            x = s3 / b
            r3 = k * (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))
            x = s4 / b
            r4 = k * (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))
            x = s5 / b
            r5 = k * (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))
        else:
            r0, r1, r2, r3, r4, r5 = [k * x for x in switching_list(s, self.switch, self.boundary)]
        ns = math.hypot(s0, s1, s2, s3, s4, s5)
        if ns > 0.0:
            pw = ns ** self._cd
            g = math.exp(EXP_CEIL if EXP_CEIL < pw else pw) / (self._cdT2 * pw)
            r0, r1, r2, r3, r4, r5 = r0 - s0 * g, r1 - s1 * g, r2 - s2 * g, r3 - s3 * g, r4 - s4 * g, r5 - s5 * g
        acc = self._acc
        if acc is not None:
            # DemandCaps.block_factors (block_norms, then each block into its cap), written out.
            w0, w1, w2, w3, w4, w5, lin_cap, ang_cap = acc
            n_lin = math.hypot(w0 * r0, w1 * r1, w2 * r2)
            n_ang = math.hypot(w3 * r3, w4 * r4, w5 * r5)
            mu_lin = lin_cap / n_lin if n_lin > lin_cap else 1.0
            mu_ang = ang_cap / n_ang if n_ang > ang_cap else 1.0
            if mu_lin < 1.0 or mu_ang < 1.0:
                r0, r1, r2, r3, r4, r5 = (r0 * mu_lin, r1 * mu_lin, r2 * mu_lin, r3 * mu_ang,
                                          r4 * mu_ang, r5 * mu_ang)
                capped = (capped + "+accel") if capped else "accel"
        self.capped = capped
        if beta != 0.0:
            v = [r0 - alpha * d0 - beta * e0, r1 - alpha * d1 - beta * e1, r2 - alpha * d2 - beta * e2,
                 r3 - alpha * d3 - beta * e3, r4 - alpha * d4 - beta * e4, r5 - alpha * d5 - beta * e5]
        else:
            v = [r0 - alpha * d0, r1 - alpha * d1, r2 - alpha * d2, r3 - alpha * d3,
                 r4 - alpha * d4, r5 - alpha * d5]
        return v, s, ns
