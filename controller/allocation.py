"""Thrust allocation tau -> [delta_r delta_s delta_b delta_bp delta_bs n_rpm] (DESIGN §5).

The NPS AUV's actuator forces (model spec §5) are linearized in the inputs at the present
relative surge speed u (fin forces scale with u^2) and inverted with the saturation limits:

* propeller: thrust r2 Cd0 a|a|, a = 0.012 n (rad/s), inverted exactly for n; the
  propeller's own drag -r2 Cd0 u|u| acts whatever n is, so it is not the allocator's
  to cancel (the wrench and fin modes then see the same hull);
* rudder delta_r drives sway Y = r2 Ydr u^2 delta_r and yaw N = r3 Ndr u^2 delta_r:
  one input, two axes: weighted least squares, clipped (exact for one variable). By
  default the sway weight is 0: the rudder serves yaw, and its sway force is a side
  effect (sway is underactuated; weighting it makes the rudder fight the heading);
* stern planes delta_s and the bow-plane pair b = delta_bp + delta_bs drive heave Z and
  pitch M (2 x 2, with the propeller-induced eps terms): solved exactly, and when a
  limit binds, by the exact box-constrained least squares (edges of the box), in which
  pitch weighs ``1 / heave_weight`` times more than heave: a saturated stern plane
  that chases heave pitches the vehicle the wrong way (non-minimum phase) and loses it;
* delta_b (top/bottom bow planes) only adds drag in the legacy model: commanded 0; roll
  has no fin authority (Kdb2 = 0): its demand is always residual.

Below ``u_min`` the fins have no authority: they are commanded to 0 and the whole fin
demand is reported as residual (no division by zero).
"""
from __future__ import annotations

import math

import numpy as np

from .vehicle.actuators import ActuatorModel
from .vehicle.npsauv import FIN_LIMIT_RAD, RPM_LIMIT, NpsAuvParameters


def _edge(c0, c1, d0, d1, y0, y1, bound, lo, hi):
    """One edge of the 2 x 2 box least squares: the variable of column (c0, c1) fixed at
    ``bound``, the other (column (d0, d1)) by least squares, clipped to [lo, hi] (min(max(x,
    lo), hi) as the comparisons make it, lo <= hi); returns (that variable, the cost)."""
    denom = d0 * d0 + d1 * d1
    r0, r1 = y0 - c0 * bound, y1 - c1 * bound
    xj = (d0 * r0 + d1 * r1) / denom if denom > 0.0 else 0.0
    xj = lo if xj < lo else (hi if xj > hi else xj)
    e0, e1 = r0 - d0 * xj, r1 - d1 * xj
    return xj, e0 * e0 + e1 * e1


class Allocator:
    """Weighted, saturating allocation for the NPS AUV II (paper Figs. 8-12).

    Parameters
    ----------
    u_min : float
        Relative surge speed (m/s) below which the fins are considered ineffective.
    sway_weight : float
        Weight of the sway demand relative to yaw in the rudder's least squares.
    heave_weight : float
        Weight of the heave demand relative to pitch in the planes' least squares.
    """

    def __init__(self, params: NpsAuvParameters = NpsAuvParameters(), u_min: float = 0.05,
                 sway_weight: float = 0.0, heave_weight: float = 0.1):
        self.params = params
        self.model = ActuatorModel(params)      # pure Python: the controller FMU compiles nothing
        c, r2, r3 = params.coefficients, params.r2, params.r3
        self.u_min = float(u_min)
        self._thrust = r2 * params.Cd0                     # N per (m/s)^2 of a|a|
        self._y_dr, self._n_dr = r2 * c["Ydr"], r3 * c["Ndr"]
        self._z = (r2 * c["Zds"], r2 * c["Zdb2"], r2 * c["Zdsn"])
        self._m = (r3 * c["Mds"], r3 * c["Mdb2"], r3 * c["Mdsn"])
        # Nondimensional weighting (forces / r2, moments / r3); sway relative to yaw.
        self._wy, self._wn = 1.0 / r2, 1.0 / r3
        self._wy_rudder = sway_weight / r2
        self._wz_planes = heave_weight / r2
        self._k1 = 1.0 / (math.sqrt(0.004 * params.L ** 2 + 1.0) - 1.0)
        self._ct = 0.004 * params.L ** 2
        # Per-design products of allocate_list (the values its expressions give each call).
        self._wy2, self._wn2 = self._wy_rudder ** 2, self._wn ** 2
        self._wz_zb = self._wz_planes * self._z[1]
        self._wm_mb = self._wn * self._m[1]
        # allocate_list's constants in one tuple (one attribute look-up per call).
        self._consts = (self._thrust, self.u_min, self._y_dr, self._n_dr, self._wy2, self._wn2,
                        self._ct, self._k1, self._z[0], self._z[2], self._m[0], self._m[2],
                        self._wz_planes, self._wn, self._wz_zb, self._wm_mb)

    def _propeller(self, x_force: float) -> float:
        """rpm whose thrust r2 Cd0 a|a| equals x_force (clipped at +-1500 rpm)."""
        q = x_force / self._thrust
        a = math.copysign(math.sqrt(abs(q)), q)
        return min(max(a / 0.012 * 30.0 / math.pi, -RPM_LIMIT), RPM_LIMIT)

    def _eps_u(self, u: float, n_rpm: float) -> float:
        """eps * u of the propeller model at (u, n), product form (model spec §5)."""
        an = 0.012 * n_rpm * math.pi / 30.0
        q = self._ct * an * abs(an) + u * u
        sq = math.sqrt(q) if q > 0.0 else 0.0
        sgn = 1.0 if n_rpm > 0.0 else (-1.0 if n_rpm < 0.0 else 0.0)
        return -u + sgn * (sq - abs(u)) * self._k1

    @staticmethod
    def _box_lsq_2x2(a00, a01, a10, a11, y0, y1, lo, hi):
        """argmin ||A x - y|| over the box lo <= x <= hi (2 unknowns, exact).

        Unconstrained solution if it lies in the box; otherwise the optimum lies on an
        edge: fix each variable at each bound, solve for the other and clip.
        """
        det = a00 * a11 - a01 * a10
        if det != 0.0:
            x0 = (y0 * a11 - a01 * y1) / det
            x1 = (a00 * y1 - a10 * y0) / det
            if lo[0] <= x0 <= hi[0] and lo[1] <= x1 <= hi[1]:
                return x0, x1
        return Allocator._box_edges(a00, a01, a10, a11, y0, y1, lo[0], lo[1], hi[0], hi[1])

    @staticmethod
    def _box_edges(a00, a01, a10, a11, y0, y1, lo0, lo1, hi0, hi1):
        """The edge search of :meth:`_box_lsq_2x2`: x0 at lo0, hi0, then x1 at lo1, hi1, the
        other variable by least squares and clipped; the first edge of least cost kept."""
        best, best_cost = (0.0, 0.0), math.inf
        for bound in (lo0, hi0):
            xj, cost = _edge(a00, a10, a01, a11, y0, y1, bound, lo1, hi1)
            if cost < best_cost:
                best_cost, best = cost, (bound, xj)
        for bound in (lo1, hi1):
            xj, cost = _edge(a01, a11, a00, a10, y0, y1, bound, lo0, hi0)
            if cost < best_cost:
                best_cost, best = cost, (xj, bound)
        return best

    @staticmethod
    def at_limit(ui) -> bool:
        """Whether any command of ``ui`` sits at its saturation limit."""
        return any(abs(u) >= 0.999999 * lim for u, lim in zip(
            (ui[0], ui[1], ui[3], ui[4], ui[5]),
            (FIN_LIMIT_RAD, FIN_LIMIT_RAD, FIN_LIMIT_RAD, FIN_LIMIT_RAD, RPM_LIMIT)))

    def allocate(self, tau, u_rel: float, nu=None):
        """Allocate the wrench ``tau`` at relative surge speed ``u_rel`` (m/s).

        Returns ``(ui, achieved, residual, authority)``: the six commands
        [dr ds db dbp dbs (rad) n (rpm)], the wrench they produce according to the
        vehicle's actuator model at ``nu`` (change from zero commands), the residual
        tau - achieved, and whether the fins had authority (|u_rel| >= u_min).
        """
        tau = tau.tolist() if isinstance(tau, np.ndarray) else [float(x) for x in tau]
        nu = (None if nu is None else nu.tolist() if isinstance(nu, np.ndarray)
              else [float(x) for x in nu])
        ui, achieved, residual, authority = self.allocate_list(tau, u_rel, nu)
        return np.array(ui), np.array(achieved), np.array(residual), authority

    def allocate_list(self, tau: list, u_rel: float, nu: list | None = None):
        """:meth:`allocate` on lists of floats, returning lists (the same arithmetic).

        _propeller, _eps_u and the box solver (:meth:`_box_lsq_2x2`, its edges
        :meth:`_box_edges` and :func:`_edge`) written out with the same operations, in the
        same order (min(max(x, lo), hi) as the comparisons builtins min and max make): one
        call instead of up to seven on the controller's step (issue 20)."""
        t0, t1, t2, t3, t4, t5 = tau
        u_rel = float(u_rel)  # numpy scalars would make every operation below slow
        (thrust, u_min, y_dr, n_dr, wy2, wn2, ct, k1, zs, zsn, ms, msn, wz, wm, wz_zb,
         wm_mb) = self._consts
        q = t0 / thrust
        a = math.copysign(math.sqrt(abs(q)), q)
        n = a / 0.012 * 30.0 / math.pi
        n = -RPM_LIMIT if n < -RPM_LIMIT else (RPM_LIMIT if n > RPM_LIMIT else n)
        lim = FIN_LIMIT_RAD
        dr = ds = b = 0.0
        authority = abs(u_rel) >= u_min
        if authority:
            uu = u_rel * u_rel
            ey, en = y_dr * uu, n_dr * uu
            dr = (wy2 * ey * t1 + wn2 * en * t5) / (wy2 * ey * ey + wn2 * en * en)
            dr = -lim if dr < -lim else (lim if dr > lim else dr)
            an = 0.012 * n * math.pi / 30.0
            qa = ct * an * abs(an) + u_rel * u_rel
            sq = math.sqrt(qa) if qa > 0.0 else 0.0
            sgn = 1.0 if n > 0.0 else (-1.0 if n < 0.0 else 0.0)
            eu = -u_rel + sgn * (sq - abs(u_rel)) * k1
            a00, a01 = wz * (zs * uu + zsn * eu * u_rel), wz_zb * uu
            a10, a11 = wm * (ms * uu + msn * eu * u_rel), wm_mb * uu
            y0, y1 = wz * t2, wm * t4
            det = a00 * a11 - a01 * a10
            inside = False
            if det != 0.0:
                ds = (y0 * a11 - a01 * y1) / det
                b = (a00 * y1 - a10 * y0) / det
                inside = -lim <= ds <= lim and -2 * lim <= b <= 2 * lim
            if not inside:
                # _box_edges: ds at -lim, lim (b by least squares in [-2 lim, 2 lim]), then b
                # at -2 lim, 2 lim (ds in [-lim, lim]); the first edge of least cost is kept.
                lo0, lo1, hi0, hi1 = -lim, -2 * lim, lim, 2 * lim
                best0 = best1 = 0.0
                best_cost = math.inf
                denom = a01 * a01 + a11 * a11
                for bound in (lo0, hi0):
                    r0, r1 = y0 - a00 * bound, y1 - a10 * bound
                    xj = (a01 * r0 + a11 * r1) / denom if denom > 0.0 else 0.0
                    xj = lo1 if xj < lo1 else (hi1 if xj > hi1 else xj)
                    e0, e1 = r0 - a01 * xj, r1 - a11 * xj
                    cost = e0 * e0 + e1 * e1
                    if cost < best_cost:
                        best_cost, best0, best1 = cost, bound, xj
                denom = a00 * a00 + a10 * a10
                for bound in (lo1, hi1):
                    r0, r1 = y0 - a01 * bound, y1 - a11 * bound
                    xj = (a00 * r0 + a10 * r1) / denom if denom > 0.0 else 0.0
                    xj = lo0 if xj < lo0 else (hi0 if xj > hi0 else xj)
                    e0, e1 = r0 - a00 * xj, r1 - a10 * xj
                    cost = e0 * e0 + e1 * e1
                    if cost < best_cost:
                        best_cost, best0, best1 = cost, xj, bound
                ds, b = best0, best1
        hb = 0.5 * b
        ui = [dr, ds, 0.0, hb, hb, n]
        if nu is None:
            nu = [u_rel, 0.0, 0.0, 0.0, 0.0, 0.0]
        u, v, w, p, q, r = nu
        n_rad = n * math.pi / 30.0
        model = self.model
        w0, w1, w2, w3, w4, w5 = model.actuator_forces(u, v, w, p, q, r, dr, ds, 0.0, hb, hb, n_rad)
        z0, z1, z2, z3, z4, z5 = (model.forces_at_rest(u, v, w, p, q, r)
                                  or model.actuator_forces(u, v, w, p, q, r, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        a0, a1, a2, a3, a4, a5 = achieved = [w0 - z0, w1 - z1, w2 - z2, w3 - z3, w4 - z4, w5 - z5]
        return ui, achieved, [t0 - a0, t1 - a1, t2 - a2, t3 - a3, t4 - a4, t5 - a5], authority


class OtterAllocator:
    """Differential-thrust allocation for the Otter's twin fixed propellers (issue 17 item 3).

    The propellers sit at y = -+y_p (port, starboard) and push along the body x axis, so
    X = T_l + T_r, N = y_p (T_l - T_r): surge and yaw only (no sway, heave, roll or pitch
    force). Each thrust is T = k n|n| with k = k_pos ahead and k_neg astern (the asymmetric
    bollard curves, Fossen 2021 / MSS ``otter.m``), n within [n_min, n_max] (rad/s), so a
    propeller gives T in [T_min, T_max] = [-k_neg n_min^2, k_pos n_max^2]: the reachable
    (X, N) is the parallelogram |N| / y_p <= T_max - T_min, 2 T_min + |N| / y_p <= X <=
    2 T_max - |N| / y_p. Every number comes from ``otter.nominal_matrices()`` (otter.json).

    Saturation, ``priority``:

    * ``yaw`` (default): the differential d = N / y_p is clipped first to +-(T_max - T_min),
      then the common mode X to what that d leaves, [2 T_min + |d|, 2 T_max - |d|]: the
      heading keeps its moment and the surge gives way. Why yaw first: an underactuated
      vessel steers its cross-track error out through its heading (LOS); a lost yaw
      moment at full thrust would let the error grow, a lost surge force only slows it;
    * ``surge``: X clipped first to [2 T_min, 2 T_max], then d to what X leaves.

    Either rule is the exact solution of its lexicographic problem (the reachable set is
    convex and the two coordinates decouple on its edges), not an approximation.
    """

    def __init__(self, par=None, priority: str = "yaw"):
        from .vehicle.otter import OtterParameters, nominal_matrices
        if priority not in ("yaw", "surge"):
            raise ValueError(f"priority must be 'yaw' or 'surge', got {priority!r}")
        par = par or OtterParameters()
        mats = nominal_matrices(par)
        self.priority = priority
        self.k_pos, self.k_neg = float(par.k_pos), float(par.k_neg)
        self.y_p = float(mats["B_prop"][1][0]) / self.k_pos
        self.n_min, self.n_max = float(mats["n_min"]), float(mats["n_max"])
        self.T_max = self.k_pos * self.n_max * self.n_max
        self.T_min = -self.k_neg * self.n_min * self.n_min
        self.d_max = self.T_max - self.T_min          # largest |T_l - T_r|

    # ------------------------------------------------------------ thrust curves
    def thrust(self, n: float) -> float:
        """T(n) of one propeller (N), n saturated at [n_min, n_max]."""
        n = self.n_min if n < self.n_min else (self.n_max if n > self.n_max else n)
        return (self.k_pos if n > 0.0 else self.k_neg) * n * abs(n)

    def speed(self, T: float) -> float:
        """The inverse thrust map n(T) (rad/s), T clipped at [T_min, T_max]."""
        T = self.T_min if T < self.T_min else (self.T_max if T > self.T_max else T)
        if T >= 0.0:
            return math.sqrt(T / self.k_pos)
        return -math.sqrt(-T / self.k_neg)

    # ------------------------------------------------------------ wrench <-> thrusts
    def thrusts(self, X: float, N: float) -> tuple:
        """(T_l, T_r) for the demand (X, N), saturated by the priority rule."""
        d, dm = N / self.y_p, self.d_max
        lo2, hi2 = 2.0 * self.T_min, 2.0 * self.T_max
        if self.priority == "yaw":
            d = -dm if d < -dm else (dm if d > dm else d)
            lo, hi = lo2 + abs(d), hi2 - abs(d)
            X = lo if X < lo else (hi if X > hi else X)
        else:
            X = lo2 if X < lo2 else (hi2 if X > hi2 else X)
            room = min(X - lo2, hi2 - X)               # |d| <= this keeps both in range
            d = -room if d < -room else (room if d > room else d)
        return 0.5 * (X + d), 0.5 * (X - d)

    def wrench(self, n_left: float, n_right: float) -> tuple:
        """(X, N) of the propellers at shaft speeds (n_left, n_right)."""
        tl, tr = self.thrust(n_left), self.thrust(n_right)
        return tl + tr, self.y_p * (tl - tr)

    def reachable(self, X: float, N: float, tol: float = 1e-9) -> bool:
        """Whether the propellers can give (X, N) (the parallelogram of the class docstring)."""
        d = abs(N) / self.y_p
        return d <= self.d_max + tol and 2.0 * self.T_min + d - tol <= X <= 2.0 * self.T_max - d + tol

    def limits(self) -> dict:
        """What the two propellers give: surge ahead / astern at N = 0, yaw at X = 0 and at
        the given surge (N_max(X) = y_p min(d_max, X - 2 T_min, 2 T_max - X))."""
        return {"X_max": 2.0 * self.T_max, "X_min": 2.0 * self.T_min,
                "N_max": self.y_p * self.d_max, "T_max": self.T_max, "T_min": self.T_min,
                "n_min": self.n_min, "n_max": self.n_max, "y_p": self.y_p}

    def at_limit(self, ui) -> bool:
        """Whether a propeller command sits at its saturation limit."""
        lo, hi = 0.999999 * self.n_min, 0.999999 * self.n_max
        return ui[0] <= lo or ui[0] >= hi or ui[1] <= lo or ui[1] >= hi

    def allocate(self, tau, u_rel: float = 0.0, nu=None):
        """:meth:`allocate_list` on arrays (the Allocator's interface)."""
        ui, achieved, residual, authority = self.allocate_list([float(x) for x in tau], u_rel, nu)
        return np.array(ui), np.array(achieved), np.array(residual), authority

    def allocate_list(self, tau: list, u_rel: float = 0.0, nu=None):
        """(ui, achieved, residual, authority) as :class:`Allocator` returns them: ui =
        [n_left, n_right, 0, 0, 0, 0] (rad/s), achieved = [X, 0, 0, 0, 0, N] through the thrust
        curves, residual = tau - achieved; the propellers' authority does not depend on the
        speed (bollard curves), so authority is True."""
        tl, tr = self.thrusts(tau[0], tau[5])
        nl, nr = self.speed(tl), self.speed(tr)
        X, N = self.wrench(nl, nr)
        achieved = [X, 0.0, 0.0, 0.0, 0.0, N]
        residual = [a - b for a, b in zip(tau, achieved)]
        return [nl, nr, 0.0, 0.0, 0.0, 0.0], achieved, residual, True

