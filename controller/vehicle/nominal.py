"""The controller's nominal model M nu_dot + C(nu) nu + D nu + g(eta) = tau + tau_d (paper eq. 8).

DESIGN §4: M is the NPS AUV mass matrix (rigid body + added mass, rho = 1000,
m = 5454.54); D is the paper's diagonal (section 4.1; entries 3-6 are the legacy model
linearized at 1 m/s); C is either the paper's constant matrix (a faithful reproduction)
or, by default, the physically consistent C(nu) built from M with Fossen's
skew-symmetric construction; g(eta) is the restoring vector of the known zG W.
Everything this model misses is tau_d, left to the RBF network.

Other vehicles (the controller's ``vehicle`` parameter; files in nominal_models/): a
vehicle file gives the rigid body (m, inertia diagonal, r_G, r_B, W, B), the added mass
(diagonal, entered as positive -X_udot ...), the linear damping D and optionally a
quadratic one, D_q |nu| nu (Fossen's D_n(nu)), for a BlueROV2-class ROV and a small boat.
The Otter USV's file (``otter``, ``mass_matrix: otter``) holds no numbers: its 3-DOF model
(surge, sway, yaw) is built from ``otter.nominal_matrices()``, i.e. from the one data table
the C plant is generated from (:func:`otter_planar`).
"""
from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..smallmat import linear_map
from .kinematics import rotation_entries
from .npsauv import NpsAuvParameters, added_mass_matrix, mass_matrix

#: The paper's damping matrix D (section 4.1).
PAPER_D = np.diag([0.5434, 1436.5, 4213.8, 4339.8, 26829.0, 6313.5])

#: The paper's constant Coriolis matrix C (section 4.1), as printed.
PAPER_C = np.array([
    [0.0, 0.0, 0.0, 1.0541, 6.4737, 11.9362],
    [0.0, 0.0, 0.0, -6.4737, 1.0541, -85.9782],
    [0.0, 0.0, 0.0, -12.1241, 88.1113, 0.0],
    [-1.0541, 6.4737, 12.1241, 0.0, 15.7173, -138.4340],
    [-6.4737, -1.0541, -88.1113, -15.7173, 0.0, -0.7677],
    [-11.9362, 85.9782, 0.0, 138.4340, 0.7677, 0.0],
])


#: The bundled nominal vehicles. Named file by file: the controller FMU's builder carries
#: the data files the library names (controller/fmi/build.py).
VEHICLE_FILES = {"npsauv": "nominal_models/npsauv.json", "bluerov2": "nominal_models/bluerov2.json",
                 "boat": "nominal_models/boat.json", "otter": "nominal_models/otter.json"}


def vehicle_names() -> tuple:
    return tuple(VEHICLE_FILES)


@lru_cache(maxsize=16)
def load_vehicle(name: str) -> dict:
    """A bundled vehicle file (nominal_models/<name>.json), checked."""
    if name not in VEHICLE_FILES:
        raise ValueError(f"vehicle must be one of {', '.join(vehicle_names())}, got {name!r}")
    path = Path(__file__).resolve().parent / VEHICLE_FILES[name]
    spec = json.loads(path.read_text(encoding="utf-8"))
    if spec.get("mass_matrix") not in ("npsauv", "otter"):
        for key, n in (("inertia", 3), ("r_G", 3), ("r_B", 3), ("added_mass", 6), ("D", 6)):
            if len(spec.get(key, ())) != n:
                raise ValueError(f"vehicle file {path}: {key} needs {n} numbers")
        if spec["r_G"][:2] != [0.0, 0.0] or spec["r_B"][:2] != [0.0, 0.0]:
            raise ValueError(f"vehicle file {path}: only vertical r_G, r_B offsets are modelled")
    return spec


#: The Otter's axes the planar model keeps coupled (surge, sway, yaw).
PLANAR_AXES = (0, 1, 5)


def otter_planar() -> dict:
    """The Otter's 3-DOF nominal model from ``otter.nominal_matrices()`` (issue 17 item 3).

    M: the 6-DOF M (rigid body at the CO + added mass) restricted to surge, sway and yaw, with
    their couplings (M_26 = M_62 = m_t x_g); heave, roll and pitch keep their diagonal
    entries only and are decoupled: they are passive for the planar law (the pontoons'
    hydrostatics hold them), so their couplings would only carry the law's zero demand into
    the actuated axes. D: the linear damping diagonal (all six, >= 0), D_q: the quadratic yaw
    damping N_rr |r| r. No restoring is compensated (W = B floating; G acts on the passive
    axes). What this model misses (the cross-flow drag, the roll and pitch coupling) is the
    network's and the switching gain's.

    ``M_coriolis``: the rigid-body part M - M_A only. The law sees the ground velocity nu; the
    vessel's added-mass Coriolis acts on the velocity through the water, C_A(nu_r) nu_r. In
    a current the two differ by the crab: C_A(nu) nu then carries a Munk moment (M_22 -
    M_11) u v of a sway the water does not see (measured, 0.3 m/s current on the 'otter'
    circle: -15 N m of a 74 N m yaw authority, compensated by the law, holding a 110 deg
    heading error with the network off). C_RB(nu) nu is exact in either velocity (Fossen
    2021, property 8.1 for an irrotational current), so it is kept; C_A(nu_r) nu_r, small
    while the vessel crabs (v_r ~ 0), is left to the network."""
    from .otter import nominal_matrices
    mats = nominal_matrices()
    M6 = np.array(mats["M"], dtype=float)
    M = np.diag(np.diag(M6))
    for i in PLANAR_AXES:
        for j in PLANAR_AXES:
            M[i, j] = M6[i, j]
    M = 0.5 * (M + M.T)
    dq = [0.0] * 5 + [float(mats["Nrr"])]
    M_A = np.diag(np.asarray(mats["MA"], dtype=float))
    return {"M": M, "M_A": M_A, "M_coriolis": M - M_A,
            "D": [float(x) for x in mats["D"]], "D_quadratic": dq, "matrices": mats}


def skew(a) -> np.ndarray:
    """S(a) with S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def coriolis_from_mass(M: np.ndarray, nu) -> np.ndarray:
    """Fossen's C(nu) from a symmetric M (skew-symmetric, so nu^T C(nu) nu = 0).

    C = [[0, -S(M11 nu1 + M12 nu2)], [-S(M11 nu1 + M12 nu2), -S(M21 nu1 + M22 nu2)]].
    """
    nu = np.asarray(nu, dtype=float)
    Ms = 0.5 * (M + M.T)
    a = Ms[:3, :3] @ nu[:3] + Ms[:3, 3:] @ nu[3:]
    b = Ms[3:, :3] @ nu[:3] + Ms[3:, 3:] @ nu[3:]
    C = np.zeros((6, 6))
    Sa = skew(a)
    C[:3, 3:] = -Sa
    C[3:, :3] = -Sa
    C[3:, 3:] = -skew(b)
    return C


class NominalModel:
    """Nominal matrix model of the controller (DESIGN §4).

    Parameters
    ----------
    coriolis : {"physical", "paper"}
        C(nu) from M (default) or the paper's constant C.
    compensate_restoring : bool
        Include g(eta) of the known zG W in the model (it is then compensated).
    pitch_guard : float, optional
        Pitch (rad) beyond which the observers' Euler kinematics are evaluated at the guard
        (kinematics.guarded_pitch), so that no state makes them non-finite; None: exact.
    vehicle : str
        A bundled vehicle file (module docstring); ``npsauv`` (default) is the paper's model.
    """

    def __init__(self, coriolis: str = "physical", compensate_restoring: bool = True,
                 params: NpsAuvParameters = NpsAuvParameters(), pitch_guard: float | None = None,
                 vehicle: str = "npsauv", damping: str = "linear"):
        if coriolis not in ("physical", "paper"):
            raise ValueError(f"coriolis must be 'physical' or 'paper', got {coriolis!r}")
        if damping not in ("linear", "scheduled"):
            raise ValueError(f"damping must be 'linear' or 'scheduled', got {damping!r}")
        spec = load_vehicle(vehicle)
        self.vehicle = vehicle
        self.spec = spec
        self.coriolis = coriolis
        self.compensate_restoring = bool(compensate_restoring)
        if spec.get("mass_matrix") == "npsauv":
            self.M = mass_matrix(params)
            self.M_A = added_mass_matrix(params)     # what the declared mass uncertainty scales
            self._zgw = params.zG * params.W - params.zB * params.B
            self._wb = params.W - params.B
        elif spec.get("mass_matrix") == "otter":
            if coriolis == "paper":
                raise ValueError("coriolis = paper is the NPS AUV's constant C: use physical "
                                 f"for vehicle {vehicle!r}")
            planar = otter_planar()
            self.M, self.M_A = planar["M"], planar["M_A"]
            M_c = planar["M_coriolis"]
            spec = self.spec = {**spec, "D": planar["D"], "D_quadratic": planar["D_quadratic"]}
            self._zgw = self._wb = 0.0
        else:
            if coriolis == "paper":
                raise ValueError("coriolis = paper is the NPS AUV's constant C: use physical "
                                 f"for vehicle {vehicle!r}")
            m, (ix, iy, iz), rg = spec["m"], spec["inertia"], np.array(spec["r_G"], dtype=float)
            M_RB = np.zeros((6, 6))
            M_RB[:3, :3] = m * np.eye(3)
            M_RB[:3, 3:] = -m * skew(rg)
            M_RB[3:, :3] = m * skew(rg)
            M_RB[3:, 3:] = np.diag([ix, iy, iz])
            self.M_A = np.diag(np.asarray(spec["added_mass"], dtype=float))
            self.M = M_RB + self.M_A
            W, B = float(spec["W"]), float(spec["B"])
            self._zgw = spec["r_G"][2] * W - spec["r_B"][2] * B
            self._wb = W - B
        self.Minv = np.linalg.inv(self.M)
        # The mass matrix C(nu) is built from: M, or (the Otter: otter_planar) its rigid-body part.
        self.M_c = M_c if spec.get("mass_matrix") == "otter" else self.M
        spec = self.spec
        self.pitch_guard = pitch_guard
        self.D = np.diag(np.asarray(spec["D"], dtype=float))
        self._d = np.diag(self.D).copy()
        dq = spec.get("D_quadratic")
        self._dq = np.asarray(dq, dtype=float) if dq is not None and any(dq) else None
        # Speed-scheduled damping: the rows of D that are the linearization at surge speed
        # u0 of terms proportional to u (D_ii = -coefficient r u0) are scaled by
        # clip(u / u0, 0, 1) (docs/controller.md, "Damping compensation").
        sched = spec.get("D_schedule") if damping == "scheduled" else None
        self.damping = damping
        self._sched_u0 = float(sched["u0"]) if sched else None
        self._sched_rows = np.asarray(sched["rows"], dtype=bool) if sched else None
        self._d_sched = self._d * self._sched_rows if sched else None
        self._d_fixed = self._d * ~self._sched_rows if sched else None
        # The same numbers as floats and straight-line code, for bias_list (issue 20).
        self.M_times = linear_map(self.M, "M_times")
        self.Mc_times = self.M_times if self.M_c is self.M else linear_map(self.M_c, "Mc_times")
        self.MT_times = linear_map(self.M.T, "MT_times")
        self._d_list = self._d.tolist()
        self._d_fixed_list = self._d_fixed.tolist() if sched else None
        self._d_sched_list = self._d_sched.tolist() if sched else None
        self._dq_list = self._dq.tolist() if self._dq is not None else None
        fused = self._fused_bias()
        if fused is not None:
            self.bias_list = fused

    @classmethod
    def from_params(cls, p) -> "NominalModel":
        """The nominal model a controller parameter set describes (coriolis, restoring,
        pitch_guard, vehicle)."""
        return cls(p["coriolis"], p["restoring"] != "ignore", pitch_guard=p["pitch_guard"],
                   vehicle=p["vehicle"], damping=p["damping"])

    def C(self, nu) -> np.ndarray:
        return PAPER_C if self.coriolis == "paper" else coriolis_from_mass(self.M_c, nu)

    def g(self, eta) -> np.ndarray:
        """Restoring vector g(eta) (Fossen; x_G = y_G = 0 for the NPS AUV)."""
        if not self.compensate_restoring:
            return np.zeros(6)
        phi, theta = float(eta[3]), float(eta[4])
        cth, sth, cphi, sphi = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
        wb = self._wb
        return np.array([wb * sth, -wb * cth * sphi, -wb * cth * cphi,
                         self._zgw * cth * sphi, self._zgw * sth, 0.0])

    def coriolis_force(self, nu) -> np.ndarray:
        """C(nu) nu. For the physical C this is [w x a; v x a + w x b] with
        a = M11 v + M12 w, b = M21 v + M22 w (same value as ``C(nu) @ nu``, no 6x6 build)."""
        nu = np.asarray(nu, dtype=float)
        if self.coriolis == "paper":
            return PAPER_C @ nu
        return np.array(self._coriolis_list((self.M_c @ nu).tolist(), nu.tolist()))

    @staticmethod
    def _coriolis_list(Mnu, nu) -> list:
        """[w x a; v x a + w x b] from [a; b] = M nu, in floats."""
        a0, a1, a2, b0, b1, b2 = Mnu
        u, v, w, p, q, r = nu
        return [q * a2 - r * a1, r * a0 - p * a2, p * a1 - q * a0,
                v * a2 - w * a1 + q * b2 - r * b1,
                w * a0 - u * a2 + r * b0 - p * b2,
                u * a1 - v * a0 + p * b1 - q * b0]

    def damping_diagonal(self, u: float) -> np.ndarray:
        """The linear damping diagonal the law compensates at surge speed u.

        ``linear``: the constant D. ``scheduled``: the rows the vehicle file marks (for the
        NPS AUV, D_22..D_66 = -Y_v r2 u0, -Z_w r2 u0, -K_p r4 u0, -M_uq r4 u0, -N_r r4 u0 at
        u0 = 1 m/s: npsauv.md section 6) times clip(u / u0, 0, 1): the damping the vehicle has
        where it is slower than u0, and never more than D. Compensating damping the vehicle
        does not have is positive feedback: at zero surge speed the paper's D_44 = 4340 N m s
        drives the roll at 4340 / (I_x - K_pdot) ~ 1 1/s, faster than the reaching law brakes
        it once |p| exceeds ~0.5 rad/s (measured: T = 20 s starts 155 and 102 spun the roll
        and settled after the bound)."""
        if self._sched_rows is None:
            return self._d
        f = min(max(u / self._sched_u0, 0.0), 1.0)
        if f == 1.0:
            return self._d
        return self._d_fixed + f * self._d_sched      # exactly D_ii f on the scheduled rows

    def bias(self, eta, nu) -> np.ndarray:
        """C(nu) nu + D nu + g(eta): the nominal force the law cancels (M nu by numpy)."""
        nu = np.asarray(nu, dtype=float)
        nl = nu.tolist()
        Cnu = (PAPER_C @ nu).tolist() if self.coriolis == "paper" else \
            self._coriolis_list((self.M_c @ nu).tolist(), nl)
        return np.array(self._bias_from(Cnu, eta, nl))

    def bias_list(self, eta, nu: list, trig=None) -> list:
        """:meth:`bias` for nu a list of floats, as a list; M nu by :attr:`M_times` (the
        floats' left-to-right sums, re-associated against numpy's: smallmat.py). ``trig``:
        (cos phi, sin phi, cos theta, sin theta) of eta when the caller has them (the same
        values; the restoring terms then need no trigonometry of their own)."""
        if self.coriolis == "paper":
            Cnu = (PAPER_C @ np.array(nu)).tolist()
        else:
            Cnu = self._coriolis_list(self.Mc_times(nu), nu)
        return self._bias_from(Cnu, eta, nu, trig)

    def _fused_bias(self):
        """:meth:`bias_list` as one generated function, or None where it does not apply.

        For the physical Coriolis (the paper's constant C keeps the numpy product): M_c nu
        (:attr:`Mc_times`' rows), :meth:`_coriolis_list` and :meth:`_bias_from` written out
        in one body with this model's constants as literals (``repr`` round-trips floats):
        the same operations in the same order, so the same floats, without the three calls,
        their lists and attribute reads of the step's hot path (issue 20)."""
        if self.coriolis != "physical":
            return None
        sched = self._sched_rows is not None
        consts = (list(self._d_list) + [self._wb, self._zgw] + (self._dq_list or [])
                  + ([self._sched_u0] + self._d_fixed_list + self._d_sched_list if sched else []))
        Mc = np.asarray(self.M_c, dtype=float)
        if Mc.shape != (6, 6) or not np.all(np.isfinite(Mc)) or not all(map(math.isfinite, consts)):
            return None
        rows = []
        for row in Mc.tolist():         # the rows linear_map makes (non-zero entries, in order)
            terms = [f"{v!r} * n{j}" for j, v in enumerate(row) if v != 0.0]
            rows.append(" + ".join(terms) if terms else "0.0")
        d = self._d_list
        lines = [
            "def bias_list(eta, nu, trig=None):",
            "    n0, n1, n2, n3, n4, n5 = nu",
            f"    a0, a1, a2, b0, b1, b2 = {', '.join(rows)}",
            # _coriolis_list with (u v w p q r) = (n0 .. n5)
            "    c0, c1, c2 = n4 * a2 - n5 * a1, n5 * a0 - n3 * a2, n3 * a1 - n4 * a0",
            "    c3 = n1 * a2 - n2 * a1 + n4 * b2 - n5 * b1",
            "    c4 = n2 * a0 - n0 * a2 + n5 * b0 - n3 * b2",
            "    c5 = n0 * a1 - n1 * a0 + n3 * b1 - n4 * b0",
        ]
        plain = "    o0, o1, o2, o3, o4, o5 = (" + ", ".join(
            f"c{i} + {d[i]!r} * n{i}" for i in range(6)) + ")"
        if sched:
            # the schedule's clip(u / u0, 0, 1) and rows D_fixed + f D_sched, as _bias_from
            a, b = self._d_fixed_list, self._d_sched_list
            lines += [
                f"    f = n0 / {self._sched_u0!r}",
                "    f = 0.0 if f < 0.0 else (1.0 if f > 1.0 else f)",
                "    if f == 1.0:",
                "    " + plain,
                "    else:",
                "        o0, o1, o2, o3, o4, o5 = (" + ", ".join(
                    f"c{i} + ({a[i]!r} + f * {b[i]!r}) * n{i}" for i in range(6)) + ")",
            ]
        else:
            lines.append(plain)
        if self._dq_list is not None:
            q = self._dq_list
            lines.append("    o0, o1, o2 = " + ", ".join(
                f"o{i} + {q[i]!r} * abs(n{i}) * n{i}" for i in range(3)))
            lines.append("    o3, o4, o5 = " + ", ".join(
                f"o{i} + {q[i]!r} * abs(n{i}) * n{i}" for i in range(3, 6)))
        if self.compensate_restoring:
            wb, zgw = self._wb, self._zgw
            lines += [
                "    if trig is None:",
                "        phi, theta = float(eta[3]), float(eta[4])",
                "        cth, sth = _cos(theta), _sin(theta)",
                "        cphi, sphi = _cos(phi), _sin(phi)",
                "    else:",
                "        cphi, sphi, cth, sth = trig",
                f"    return [o0 + {wb!r} * sth, o1 - {wb!r} * cth * sphi, o2 - {wb!r} * cth * cphi,",
                f"            o3 + {zgw!r} * cth * sphi, o4 + {zgw!r} * sth, o5]",
            ]
        else:
            lines.append("    return [o0, o1, o2, o3, o4, o5]")
        namespace = {"_cos": math.cos, "_sin": math.sin}
        exec(compile("\n".join(lines) + "\n", f"<NominalModel.bias_list {self.vehicle}>", "exec"),
             namespace)
        return namespace["bias_list"]

    def _bias_from(self, Cnu: list, eta, nu: list, trig=None) -> list:
        """C nu + D nu (+ D_q |nu| nu) + g(eta) element by element, in numpy's order
        (written out on six floats: the controller step's hot path)."""
        n0, n1, n2, n3, n4, n5 = nu
        if self._sched_rows is None:
            d0, d1, d2, d3, d4, d5 = self._d_list
        else:
            # clip(u / u0, 0, 1) as the comparisons min and max make
            f = n0 / self._sched_u0
            f = 0.0 if f < 0.0 else (1.0 if f > 1.0 else f)
            if f == 1.0:
                d0, d1, d2, d3, d4, d5 = self._d_list
            else:
                a0, a1, a2, a3, a4, a5 = self._d_fixed_list
                b0, b1, b2, b3, b4, b5 = self._d_sched_list
                d0, d1, d2, d3, d4, d5 = (a0 + f * b0, a1 + f * b1, a2 + f * b2, a3 + f * b3,
                                          a4 + f * b4, a5 + f * b5)
        c0, c1, c2, c3, c4, c5 = Cnu
        o0, o1, o2, o3, o4, o5 = (c0 + d0 * n0, c1 + d1 * n1, c2 + d2 * n2, c3 + d3 * n3,
                                  c4 + d4 * n4, c5 + d5 * n5)
        if self._dq_list is not None:
            q0, q1, q2, q3, q4, q5 = self._dq_list
            o0, o1, o2 = o0 + q0 * abs(n0) * n0, o1 + q1 * abs(n1) * n1, o2 + q2 * abs(n2) * n2
            o3, o4, o5 = o3 + q3 * abs(n3) * n3, o4 + q4 * abs(n4) * n4, o5 + q5 * abs(n5) * n5
        if self.compensate_restoring:
            if trig is None:
                phi, theta = float(eta[3]), float(eta[4])
                cth, sth = math.cos(theta), math.sin(theta)
                cphi, sphi = math.cos(phi), math.sin(phi)
            else:
                cphi, sphi, cth, sth = trig
            wb, zgw = self._wb, self._zgw
            o0 += wb * sth
            o1 -= wb * cth * sphi
            o2 -= wb * cth * cphi
            o3 += zgw * cth * sphi
            o4 += zgw * sth
        return [o0, o1, o2, o3, o4, o5]

    def lumped_disturbance(self, eta, nu, nu_dot, tau) -> np.ndarray:
        """tau_d = M nu_dot + C nu + D nu + g - tau: what the nominal model misses (DESIGN §9)."""
        return self.M @ np.asarray(nu_dot, dtype=float) + self.bias(eta, nu) - np.asarray(tau, dtype=float)


# --------------------------------------------------------------------------- observers
# The state observers (DESIGN §6) propagate x = [eta (6), nu (6)] (optionally a
# generalized disturbance d (6), then a horizontal NED current c = (c_n, c_e)) with this
# model and the controller's own tau:
#     eta_dot = J(eta) nu,   M nu_dot = tau + d - C(nu) nu - D (nu - nu_c) - g(eta),
# nu_c = R(eta)^T [c_n, c_e, 0] on the linear rows. nu is the ground velocity (as in the
# plant), so the current acts through the damping alone. Why a current state: a constant
# NED current turns, in the body frame of a vehicle on a circle, into a force that rotates
# with the heading (thousands of N over a turn in the paper scenario), which a random-walk d
# can follow only with a large process noise, i.e. a noisy velocity estimate.

def observer_derivative(model: NominalModel, X: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """x_dot for a batch of observer states X (N, 12) or (N, 18) with a disturbance part."""
    eta, nu = X[:, :6], X[:, 6:12]
    phi, th, psi = eta[:, 3], eta[:, 4], eta[:, 5]
    cphi, sphi, cth, sth = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th)
    # T_zyx at the guarded pitch (kinematics.guarded_pitch); R uses the true angles.
    if model.pitch_guard is not None:
        th_g = np.clip(th, -model.pitch_guard, model.pitch_guard)
        cth_t, tth_t = np.cos(th_g), np.tan(th_g)
    else:
        if np.any(np.abs(cth) < 1e-6):
            from .kinematics import check_pitch
            check_pitch(float(th[np.argmin(np.abs(cth))]))
        cth_t, tth_t = cth, sth / cth
    cpsi, spsi = np.cos(psi), np.sin(psi)
    u, v, w, p, q, r = nu.T
    out = np.empty_like(X)
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = rotation_entries(cphi, sphi, cth, sth, cpsi, spsi)
    out[:, 0] = R00 * u + R01 * v + R02 * w
    out[:, 1] = R10 * u + R11 * v + R12 * w
    out[:, 2] = R20 * u + R21 * v + R22 * w
    sq_cr = sphi * q + cphi * r
    out[:, 3] = p + sq_cr * tth_t
    out[:, 4] = cphi * q - sphi * r
    out[:, 5] = sq_cr / cth_t
    if model.coriolis == "paper":
        cnu = nu @ PAPER_C.T
    else:
        # [w x a; v x a + w x b], (a; b) = M nu, written column by column (the same products
        # and differences as row-wise cross products, without stacking them: the batch is small, calls dominate).
        ab = nu @ model.M_c.T
        a0, a1, a2, b0, b1, b2 = ab.T
        cnu = np.empty_like(nu)
        cnu[:, 0] = q * a2 - r * a1
        cnu[:, 1] = r * a0 - p * a2
        cnu[:, 2] = p * a1 - q * a0
        cnu[:, 3] = (v * a2 - w * a1) + (q * b2 - r * b1)
        cnu[:, 4] = (w * a0 - u * a2) + (r * b0 - p * b2)
        cnu[:, 5] = (u * a1 - v * a0) + (p * b1 - q * b0)
    force = tau - cnu - nu * model._d
    if model._dq is not None:
        force = force - model._dq * np.abs(nu) * nu
    if model.compensate_restoring:
        # force - [wb s_th, -wb c_th s_phi, -wb c_th c_phi, zgw c_th s_phi, zgw s_th, 0]
        wb, zgw = model._wb, model._zgw
        force[:, 0] -= wb * sth
        force[:, 1] -= -wb * cth * sphi
        force[:, 2] -= -wb * cth * cphi
        force[:, 3] -= zgw * cth * sphi
        force[:, 4] -= zgw * sth
    if X.shape[1] > 12:
        force = force + X[:, 12:18]
        out[:, 12:] = 0.0            # random-walk disturbance: d_dot = 0 (+ process noise)
    if X.shape[1] > 18:
        fx, fy, fz = current_force(model, (R00, R01, R02, R10, R11, R12), X[:, 18], X[:, 19])
        force[:, 0] += fx
        force[:, 1] += fy
        force[:, 2] += fz
    out[:, 6:12] = force @ model.Minv.T
    return out


def current_force(model: NominalModel, rot, cn, ce):
    """D nu_c on the linear rows: the damping force of a horizontal NED current (c_n, c_e),
    with nu_c = R^T [c_n, c_e, 0] (the nominal damping acts on nu - nu_c). ``rot`` holds the
    first two rows of R_zyx, R00 R01 R02 R10 R11 R12 (scalars or arrays)."""
    R00, R01, R02, R10, R11, R12 = rot
    d = model._d
    return (d[0] * (R00 * cn + R10 * ce), d[1] * (R01 * cn + R11 * ce), d[2] * (R02 * cn + R12 * ce))


def observer_propagate(model: NominalModel, X: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    """One RK4 step of :func:`observer_derivative` for a batch of states."""
    k1 = observer_derivative(model, X, tau)
    k2 = observer_derivative(model, X + 0.5 * dt * k1, tau)
    k3 = observer_derivative(model, X + 0.5 * dt * k2, tau)
    k4 = observer_derivative(model, X + dt * k3, tau)
    return X + dt / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)


def coriolis_jacobian(model: NominalModel, nu) -> np.ndarray:
    """d (C(nu) nu) / d nu, analytic (6 x 6).

    With [a; b] = M nu: C nu = [w x a; v x a + w x b], so
    d/dv = [S(w) M11; -S(a) + S(v) M11 + S(w) M21], d/dw = [-S(a) + S(w) M12; S(v) M12 - S(b) + S(w) M22].
    """
    nu = np.asarray(nu, dtype=float)
    if model.coriolis == "paper":
        return PAPER_C.copy()
    M = model.M_c
    a, b = M[:3] @ nu, M[3:] @ nu
    Sv, Sw, Sa, Sb = skew(nu[:3]), skew(nu[3:]), skew(a), skew(b)
    M11, M12, M21, M22 = M[:3, :3], M[:3, 3:], M[3:, :3], M[3:, 3:]
    Jc = np.zeros((6, 6))
    Jc[:3, :3] = Sw @ M11
    Jc[3:, :3] = -Sa + Sv @ M11 + Sw @ M21
    Jc[:3, 3:] = -Sa + Sw @ M12
    Jc[3:, 3:] = Sv @ M12 - Sb + Sw @ M22
    return Jc


def observer_jacobian(model: NominalModel, x, n: int = 12) -> np.ndarray:
    """A = d x_dot / d x of :func:`observer_derivative` at one state (analytic, n x n)."""
    from .kinematics import euler_partials, guarded_pitch, jacobian
    x = np.asarray(x, dtype=float)
    eta, nu = x[:6].copy(), x[6:12]
    if model.pitch_guard is not None:
        eta[4] = guarded_pitch(float(eta[4]), model.pitch_guard)
    phi, th, psi = eta[3:6]
    dR_dphi, dR_dth, dR_dpsi, dT_dphi, dT_dth = euler_partials(phi, th, psi)
    A = np.zeros((n, n))
    lin, ang = nu[:3], nu[3:]
    A[:3, 3] = dR_dphi @ lin
    A[:3, 4] = dR_dth @ lin
    A[:3, 5] = dR_dpsi @ lin
    A[3:6, 3] = dT_dphi @ ang
    A[3:6, 4] = dT_dth @ ang
    A[:6, 6:12] = jacobian(eta)
    Minv = model.Minv
    if model.compensate_restoring:
        wb, zgw = model._wb, model._zgw
        cphi, sphi, cth, sth = math.cos(phi), math.sin(phi), math.cos(th), math.sin(th)
        dg_dphi = np.array([0.0, -wb * cth * cphi, wb * cth * sphi, zgw * cth * cphi, 0.0, 0.0])
        dg_dth = np.array([wb * cth, wb * sth * sphi, wb * sth * cphi, -zgw * sth * sphi, zgw * cth, 0.0])
        A[6:12, 3] = -Minv @ dg_dphi
        A[6:12, 4] = -Minv @ dg_dth
    damping = model.D if model._dq is None else model.D + np.diag(2.0 * model._dq * np.abs(nu))
    A[6:12, 6:12] = -Minv @ (coriolis_jacobian(model, nu) + damping)
    if n > 12:
        A[6:12, 12:18] = Minv
    return A
