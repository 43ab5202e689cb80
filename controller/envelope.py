"""The attitude envelope over the whole run (issue 16 item 1; docs/controller.md, "Feasibility,
per start", "The envelope over the run").

lambda and the honest bound are derived over |phi|, |theta| <= ``att_envelope`` (bounds.py),
while the feasibility check's ideal response keeps the start's attitude. Measured on the truth
plant, guaranteed runs leave that envelope, nearly always in roll (the paper start rolls to
107 deg at 6 s and settles at 30.8 s in process). With ``envelope_check = on`` the verdict covers the
attitude the run reaches in two parts:

* **Roll: the bound is derived for every roll angle.** J(phi, theta, psi) = J(0, theta, psi)
  Q_phi with Q_phi = blockdiag(R_x(phi), R_x(phi)) orthogonal (R = R_z R_y R_x and
  T(phi, theta) = T(0, theta) R_x(phi)), so A(phi) = Lambda J_0 (Q_phi X Q_phi^T) J_0^-1
  Lambda^-1 with X = M^-1 M_1: roll only turns the mass error X in the body frame, and at
  theta = 0 lambda_min(sym A) does not depend on phi at all. :func:`any_roll_gain` takes lambda
  and ||I - A|| over |phi| <= 180 deg (every 10 deg; a 2 deg grid moves lambda by 3e-6) and
  |theta| <= att_envelope (pitch and yaw on bounds.py's grid):
  for the paper's Lambda 0.8512 instead of 0.8527 (bound 51.75 s instead of 51.73 s), for
  Lambda_pos = 0.02 0.7273 (unchanged to 4 digits). The controller's check then runs with
  these (:func:`any_roll_check`), and its bound is T2 / lambda_any_roll + T: whatever the
  run's roll, the derivation holds.
* **Pitch: predicted, and refused outside the envelope.** lambda falls to 0 as theta nears
  90 deg (0.74 at 80 deg), so pitch cannot be certified that way. :func:`predict_envelope`
  flies the law itself (a copy of the controller with the T, T2 the check chose, caps,
  network, trigger and tau_limit clipping) in closed loop with the controller's *nominal*
  model at the declared corners of the model error (M = M_RB + s M_A, s = 1 -+
  ``uncertainty_mass``; damping x (1 - ``uncertainty_damping``)), until the run settles
  (||e|| <= ``settling_band``), slides (s inside the boundary layer for SLIDING_HOLD_S), the
  bound, or |theta| leaves the envelope. A start whose predicted |theta| exceeds
  ``att_envelope`` is refused, with the predicted pitch, corner and time in the reason.

Why corners and not the nominal model alone: without clipping the law cancels the nominal
model exactly and the nominal closed loop *is* the ideal response. What differs are the
wrench clipped at tau_limit, and the declared mass error (through the Munk moments of C(nu)
and the sway-roll coupling M_24: on the sitl_json_6dof start with 10 kN / 15 kN m limits the
x1.2 corner rolls to 46 deg at 4 s, the nominal model to 3 deg; the truth to 121 deg at 5 s).
What the prediction cannot see is the truth's hydrodynamics beyond the declared error (its
lift and cross-flow terms, the current): measured in the docs, the part the check's residual
does not certify either.

The vehicle model (M nu_dot + C(nu) nu + D(u) nu + g(eta) = tau, eta_dot = J(eta) nu, paper
eqs. 1 and 8; nominal.py) is integrated with RK4 over the prediction step with the wrench held
over it (the controller's zero-order hold).
"""
from __future__ import annotations

import copy
import math
from functools import lru_cache

import numpy as np

from .params import Param
from .smallmat import linear_map

ENVELOPE_PARAMETERS = [
    Param("envelope_check", "on", "", "PTNSMC first step (controller/envelope.py): on = the bound "
          "derived for every roll angle, and the law flown on the nominal model at the declared "
          "mass/damping corners, the guarantee refused when the predicted pitch leaves att_envelope; "
          "off = the check's ideal response over att_envelope only", kind="string",
          choices=("on", "off")),
    Param("envelope_step", 0.0, "s", "Step of the envelope prediction (0: min(0.05 s, "
          "boundary_layer / k), inside the boundary layer's stable step 2 boundary_layer / k)",
          lo=0.0, hi=1.0),
]

#: The closed loop stops here whatever the bound (a guard against a degenerate design).
HORIZON_CEILING = 600.0
#: The prediction stops once s has stayed inside the boundary layer this long: the sliding
#: phase that follows closes the error along ė = -phi_b(e), the attitude error with it.
SLIDING_HOLD_S = 2.0
#: Roll grid of :func:`any_roll_gain` (the pitch and yaw grids are bounds.py's).
ROLL_STEP = math.radians(10.0)


# --------------------------------------------------------------------------- roll: the bound
def _jacobians(phi, theta, psi):
    """J(eta) and J(eta)^-1 (kinematics.jacobian, jacobian_inverse) for arrays of angles, stacked."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    n = phi.size
    R = np.empty((n, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -st, ct * sf, ct * cf
    T = np.zeros((n, 3, 3))
    T[:, 0, 0], T[:, 0, 1], T[:, 0, 2] = 1.0, sf * st / ct, cf * st / ct
    T[:, 1, 1], T[:, 1, 2] = cf, -sf
    T[:, 2, 1], T[:, 2, 2] = sf / ct, cf / ct
    Ti = np.zeros((n, 3, 3))
    Ti[:, 0, 0], Ti[:, 0, 2] = 1.0, -st
    Ti[:, 1, 1], Ti[:, 1, 2] = cf, ct * sf
    Ti[:, 2, 1], Ti[:, 2, 2] = -sf, ct * cf
    J = np.zeros((n, 6, 6))
    Ji = np.zeros((n, 6, 6))
    J[:, :3, :3], J[:, 3:, 3:] = R, T
    Ji[:, :3, :3], Ji[:, 3:, 3:] = np.transpose(R, (0, 2, 1)), Ti
    return J, Ji


@lru_cache(maxsize=64)
def _any_roll_gain(lam: tuple, mu: float, pitch_envelope: float, M1_key: tuple, MA_key: tuple):
    M1 = np.array(M1_key).reshape(6, 6)
    MA = np.array(MA_key).reshape(6, 6)
    lam = np.array(lam)
    n_att = max(2, int(math.ceil(pitch_envelope / math.radians(5.0))) + 1)
    pitches = np.linspace(-pitch_envelope, pitch_envelope, 2 * n_att - 1) if pitch_envelope > 0 else np.zeros(1)
    rolls = np.linspace(-math.pi, math.pi, int(round(2.0 * math.pi / ROLL_STEP)) + 1)
    yaws = np.array([0.0, 0.25 * math.pi, 0.5 * math.pi, 0.75 * math.pi])
    phi, theta, psi = (a.ravel() for a in np.meshgrid(rolls, pitches, yaws, indexing="ij"))
    J, Ji = _jacobians(phi, theta, psi)
    # Lambda J X J^-1 Lambda^-1 for every grid point at once (bounds.py's loop, batched)
    LJ = lam[None, :, None] * J
    JiL = Ji / lam[None, None, :]
    lam_min, mismatch = math.inf, 0.0
    for scale in (1.0 - mu, 1.0 + mu):
        X = np.linalg.solve(M1 + (scale - 1.0) * MA, M1)
        A = LJ @ X @ JiL
        sym = 0.5 * (A + np.transpose(A, (0, 2, 1)))
        lam_min = min(lam_min, float(np.linalg.eigvalsh(sym)[:, 0].min()))
        mismatch = max(mismatch, float(np.linalg.norm(np.eye(6)[None] - A, 2, axis=(1, 2)).max()))
    return lam_min, mismatch


def any_roll_gain(nominal, lam, mu: float, pitch_envelope: float):
    """(lambda, ||I - A||) over added-mass scales 1 +- mu, every roll angle and
    |theta| <= pitch_envelope (bounds.mass_gain with the roll unbounded; module docstring)."""
    return _any_roll_gain(tuple(float(x) for x in lam), float(mu), float(pitch_envelope),
                          tuple(nominal.M.ravel().tolist()), tuple(nominal.M_A.ravel().tolist()))


def any_roll_check(check, params, nominal) -> None:
    """Make a feasibility.FastCheck weigh lambda and ||I - A|| over every roll angle (the
    smaller lambda and the larger mismatch of the two envelopes: its reaching time, residual
    budget lambda k and residual are then the any-roll ones; its ``bound_s`` is corrected by
    :func:`any_roll_bound`)."""
    lam, mis = any_roll_gain(nominal, params.vector("Lambda", 6), params["uncertainty_mass"],
                             params["att_envelope"])
    check.envelope_lambda = check.lambda_             # the att_envelope one, for the bound
    check.lambda_ = min(check.lambda_, lam)
    check.mismatch = max(check.mismatch, mis)


def any_roll_bound(check, bound_s: float, T2: float) -> float:
    """The honest bound T2 / lambda + T with lambda over every roll angle, from the bound the
    check reported over att_envelope (the same T, T2 and trigger margin)."""
    lam_env = getattr(check, "envelope_lambda", check.lambda_)
    if check.lambda_ <= 0.0 or lam_env <= 0.0 or not math.isfinite(bound_s):
        return math.inf if check.lambda_ <= 0.0 else bound_s
    return bound_s + T2 / check.lambda_ - T2 / lam_env


# --------------------------------------------------------------------------- pitch: predicted
class CornerVehicle:
    """The nominal vehicle (nominal.NominalModel) with its added mass scaled by ``mass_scale``
    and its compensated damping by ``damping_scale``: M nu_dot = tau - C(nu) nu - D(u) nu - g(eta)
    (paper eq. 8 without tau_d), eta_dot = J(eta) nu (eq. 1). Floats throughout (6-vectors)."""

    def __init__(self, nominal, mass_scale: float = 1.0, damping_scale: float = 1.0):
        self.nominal = nominal
        dM = (mass_scale - 1.0) * nominal.M_A
        self.Minv_times = linear_map(np.linalg.inv(nominal.M + dM), "Minv_times")
        # C(nu) from the true mass (the Otter's from its rigid body: its M_A is not in M_c).
        self.Mc_times = linear_map(nominal.M_c + dM if nominal.M_c is nominal.M else nominal.M_c,
                                   "Mc_times")
        self.damping_scale = damping_scale
        self._dq = None if nominal._dq is None else (damping_scale * nominal._dq).tolist()

    def derivative(self, eta: list, nu: list, tau: list):
        nom = self.nominal
        u, v, w, p, q, r = nu
        Cnu = nom._coriolis_list(self.Mc_times(nu), nu)
        d = (nom.damping_diagonal(u) * self.damping_scale).tolist()
        g = nom.g(eta).tolist()
        f = [tau[i] - Cnu[i] - d[i] * nu[i] - g[i] for i in range(6)]
        if self._dq is not None:
            f = [f[i] - self._dq[i] * abs(nu[i]) * nu[i] for i in range(6)]
        nudot = self.Minv_times(f)
        cf, sf = math.cos(eta[3]), math.sin(eta[3])
        ct, st = math.cos(eta[4]), math.sin(eta[4])
        cp, sp = math.cos(eta[5]), math.sin(eta[5])
        ct = math.copysign(max(abs(ct), 1e-3), ct)       # finite through theta = 90 deg
        etadot = [cp * ct * u + (cp * st * sf - sp * cf) * v + (sp * sf + cp * cf * st) * w,
                  sp * ct * u + (cf * cp + sf * st * sp) * v + (sp * st * cf - cp * sf) * w,
                  -st * u + ct * sf * v + ct * cf * w,
                  p + sf * st / ct * q + cf * st / ct * r,
                  cf * q - sf * r,
                  sf / ct * q + cf / ct * r]
        return etadot, nudot

    def step(self, eta: list, nu: list, tau: list, h: float):
        """One RK4 step of length h with the wrench held."""
        def add(x, k, c):
            return [a + c * b for a, b in zip(x, k)]
        e1, n1 = self.derivative(eta, nu, tau)
        e2, n2 = self.derivative(add(eta, e1, 0.5 * h), add(nu, n1, 0.5 * h), tau)
        e3, n3 = self.derivative(add(eta, e2, 0.5 * h), add(nu, n2, 0.5 * h), tau)
        e4, n4 = self.derivative(add(eta, e3, h), add(nu, n3, h), tau)
        c = h / 6.0
        return ([a + c * (b + 2.0 * (x + y) + z) for a, b, x, y, z in zip(eta, e1, e2, e3, e4)],
                [a + c * (b + 2.0 * (x + y) + z) for a, b, x, y, z in zip(nu, n1, n2, n3, n4)])


def corners(params) -> list:
    """The declared corners the prediction flies: (mass scale, damping scale). The damping at
    its lower end: less damping, the larger excursion (measured on the paper's seed-777 starts,
    at both mass corners)."""
    mu, mu_d = params["uncertainty_mass"], params["uncertainty_damping"]
    ds = max(0.0, 1.0 - mu_d)
    return [(1.0 - mu, ds), (1.0 + mu, ds)] if mu > 0.0 else [(1.0, ds)]


def prediction_step(params) -> float:
    """The prediction's step: ``envelope_step``, or min(0.05 s, Phi / k), half the step at
    which the boundary layer's gain k / Phi makes the discrete loop unstable."""
    h = params["envelope_step"]
    if h > 0.0:
        return h
    k, layer = params["k"], params["boundary_layer"]
    return min(0.05, layer / k) if k > 0.0 and layer > 0.0 else 0.05


def _shadow(controller):
    """A copy of the controller as it is at the first step (the law with the T, T2 the check
    chose, the network, the trigger), flying on the model's state: no observer, no first-step
    check of its own, no allocation it need not compute.

    The parameter declarations (``params.table``: frozen :class:`~controller.params.Param`
    records, never written after construction) are shared, not copied: they were nine tenths
    of the copy's cost (5.0 of 5.6 ms a corner, issue 20); every value the shadow reads and
    every state it changes is still its own copy."""
    table = controller.params.table
    shadow = copy.deepcopy(controller, {id(table): table})
    shadow.observer = None
    shadow._started = True
    shadow._allocate = shadow._drives
    shadow._pending = None
    return shadow


def predict_envelope(controller, t0: float, eta0, nu0, horizon: float) -> dict:
    """Largest attitude and rate of the law's closed loop on the nominal vehicle at the declared
    corners (module docstring), from (eta0, nu0) at t0 over at most ``horizon`` s.

    Returns ``max_theta_rad``, ``max_phi_rad`` (largest |theta|, |phi| over the corners),
    ``max_rate_rad_s`` (largest |p|, |q|, |r|), ``at_s`` (time after t0 of the largest pitch),
    ``corner`` (mass and damping scale of that run), ``left`` (|theta| left the envelope: the
    run stops there) and ``steps`` (prediction steps flown); no wall time: the report is part
    of the controller's state, which must replay exactly."""
    p = controller.params
    envelope = p["att_envelope"]
    band = p["settling_band"]
    h = prediction_step(p)
    n = int(math.ceil(min(horizon, HORIZON_CEILING) / h))
    best = {"max_theta_rad": 0.0, "max_phi_rad": 0.0, "max_rate_rad_s": 0.0, "at_s": 0.0,
            "corner": None, "left": False, "steps": 0, "step_s": h}
    drives = controller._drives
    layer = p["boundary_layer"] if p["switching"] in ("sat", "tanh") else 0.0
    hold = int(math.ceil(SLIDING_HOLD_S / h))
    for ms, ds in corners(p):
        vehicle = CornerVehicle(controller.nominal, ms, ds)
        shadow = _shadow(controller)
        eta, nu = [float(x) for x in eta0], [float(x) for x in nu0]
        peak = (abs(eta[4]), 0.0)
        inside = 0                          # consecutive steps with s inside the layer
        with np.errstate(all="ignore"):
            for k in range(n):
                out = shadow.step(t0 + k * h, h, eta, nu)
                tau = out["tau_achieved"] if drives else out["tau"]
                eta, nu = vehicle.step(eta, nu, list(tau), h)
                best["steps"] += 1
                phi = abs(math.remainder(eta[3], 2.0 * math.pi))
                theta = abs(eta[4])
                if not math.isfinite(phi + theta + sum(nu)):
                    theta = math.inf
                best["max_phi_rad"] = max(best["max_phi_rad"], phi)
                best["max_rate_rad_s"] = max(best["max_rate_rad_s"], abs(nu[3]), abs(nu[4]), abs(nu[5]))
                if theta > peak[0]:
                    peak = (theta, (k + 1) * h)
                if theta > envelope:        # refused: no need to fly on
                    best["left"] = True
                    break
                if out["e_norm"] <= band:   # settled
                    break
                inside = inside + 1 if out["s_norm"] <= layer else 0
                if inside >= hold:          # sliding: the error closes radially from here
                    break
        if best["corner"] is None or peak[0] >= best["max_theta_rad"]:
            best.update(max_theta_rad=peak[0], at_s=peak[1], corner=(ms, ds))
        if best["left"]:
            break
    return best


def envelope_reason(pred: dict, envelope: float) -> str:
    ms, ds = pred["corner"]
    return (f"predicted pitch {math.degrees(pred['max_theta_rad']):.1f} deg at {pred['at_s']:.1f} s "
            f"(the law on the nominal model, added mass x{ms:g}, damping x{ds:g}) leaves the "
            f"certified envelope {math.degrees(envelope):.1f} deg")
