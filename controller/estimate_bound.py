"""The guarantee on the true state when the law acts on an estimate (issue 16 item 1;
docs/controller.md, "With an observer: the guarantee on the true state").

The law drives the error of the state it is given. With an observer that is the estimate
(eta_hat, nu_hat); the true weighted error is

    e = Lambda (eta - eta_d) = e_hat - Lambda (eta_hat - eta),

so the promise on the true error needs (i) the estimate's own settling and (ii) a bound on
the pose estimation error after the observer has converged. What this module gives the
first-step check:

* ``T_o``, the time after which the estimation error is within its ultimate bound: for
  ``ptobs`` the derived one (max of ``ptobs_T`` and ``ptobs_T_pos``: the pose stage's
  predefined time, docs/observers.md Theorem); for the filterpy filters, which converge
  asymptotically, the declared ``obs_T_conv`` (no theorem: the figure is a declaration,
  measured in the tests from the declared initial box);
* ``b_eta`` (6): the ultimate bound of |eta_hat_i - eta_i| after T_o, 3 sigma of the best
  sensor that measures the component (the declared observer noise ``obs_r_<s>``): a Kalman
  update's posterior variance is at most the measurement's in the measured coordinates
  (P+ = (P-^-1 + H^T R^-1 H)^-1 <= R there), and between updates the velocity error
  (3 sigma of the DVL / gyro) adds its drift over one sample interval of the fix;
  ``estimate_band`` = || Lambda b_eta ||, by which the settling band widens for the
  true error;
* the *initial* uncertainty box (the check runs on the estimate and on its corners): every
  observer starts at the first fixes at rest (tracking._observe), so the pose's is 3 sigma of
  the fixes, the velocity's 3 sigma of ``obs_p0_vel`` / ``obs_p0_rate`` for the filters and
  the declared ``ptobs_e0_vel`` / ``ptobs_e0_rate`` for ptobs;
* ``supported = False`` with the reason where the suite gives no ultimate bound on the
  velocity estimate: without a DVL (linear velocity) or a gyro (body rates) the velocity
  between fixes comes from the nominal model, whose error the declared noise does not bound
  (measured: with ``no_velocity`` every accepted start broke the promise on the true state,
  docs/observers.md "settling_on"); ptobs's theorem needs both sensors too.
"""
from __future__ import annotations

import math

import numpy as np

from .params import Param
from .vehicle.sensors import SENSORS

ESTIMATE_PARAMETERS = [
    Param("obs_T_conv", 10.0, "s", "Filters (ekf, ukf, ckf, ukf_dist): declared time after which "
          "the estimation error is within its ultimate bound; the bound on the true state is "
          "obs_T_conv + T2/lambda + T (ptobs: its own predefined time, derived)", lo=0.0),
]

#: pose component -> the sensors that measure it (index into the sensor's vector)
_POSE_SENSORS = {0: (("pos", 0),), 1: (("pos", 1),), 2: (("pos", 2), ("depth", 0)),
                 3: (("att", 0),), 4: (("att", 1),), 5: (("att", 2),)}
#: sensors that measure the velocity groups
_VELOCITY_SENSORS = {"linear": "vel", "angular": "rate"}


def _sigma(params, sensor: str, i: int) -> float:
    """The observer's declared noise of the sensor's component i (obs_r_<s>[i])."""
    return float(params[f"obs_r_{sensor}[{i + 1}]"])


def estimate_basis(params: dict, observer: str, present, Lam) -> dict:
    """What the check needs to state its verdict on the true error (module docstring).

    ``present``: the sensors that delivered a sample by the first step; ``Lam`` the error
    weights (6). Returns T_o, b_eta (6), estimate_band (weighted), the initial box
    (d_eta, d_nu, 6 each), supported and, if not, the reason."""
    present = set(present)
    Lam = np.asarray(Lam, dtype=float)
    missing = [f"{'DVL' if s == 'vel' else 'gyro'} ({s}, the {g} velocity)"
               for g, s in _VELOCITY_SENSORS.items() if s not in present]
    supported = not missing
    reason = "" if supported else (
        "the suite has no " + " and no ".join(missing) + ": between fixes the velocity estimate "
        "comes from the nominal model, whose error the declared sensor noise does not bound, so "
        "no band on the true error follows (docs/controller.md, the guarantee on the true state)")
    # velocity ultimate bound (3 sigma of the measuring sensor), for the pose's drift between fixes
    b_nu = np.zeros(6)
    for g, s in _VELOCITY_SENSORS.items():
        if s in present:
            off = 0 if g == "linear" else 3
            for i in range(3):
                b_nu[off + i] = 3.0 * _sigma(params, s, i)
    b_eta = np.full(6, math.inf)
    drift_lin, drift_ang = float(np.linalg.norm(b_nu[:3])), float(np.linalg.norm(b_nu[3:]))
    for k, sources in _POSE_SENSORS.items():
        # the pose drifts between fixes at most by the velocity error over one interval (the
        # body velocity's norm bounds each NED component; Euler rates ~ body rates near level)
        drift = drift_lin if k < 3 else drift_ang
        for s, i in sources:
            if s in present:
                # The controller is not told the plant's sample rates: the sensors table's
                # default rate (pos 1 Hz, depth 10 Hz, att 50 Hz) stands for it, conservative
                # for a faster fix (RTK at 5 Hz), not for one slower than the default.
                rate = float(SENSORS[s][3])
                b_eta[k] = min(b_eta[k], 3.0 * _sigma(params, s, i) + drift / rate)
    if not np.all(np.isfinite(b_eta)):
        supported = False
        lost = [("x", "y", "z", "roll", "pitch", "yaw")[k] for k in range(6) if not math.isfinite(b_eta[k])]
        reason = (reason + "; " if reason else "") + f"no sensor measures {', '.join(lost)}"
    if observer == "ptobs":
        T_o = max(float(params["ptobs_T"]), float(params["ptobs_T_pos"]))
        basis = "ptobs: max(ptobs_T, ptobs_T_pos), derived (docs/observers.md)"
        d_nu = np.r_[[float(params["ptobs_e0_vel"])] * 3, [float(params["ptobs_e0_rate"])] * 3]
    else:
        T_o = float(params["obs_T_conv"])
        basis = f"{observer}: obs_T_conv, declared"
        v0 = [params["obs_p0_vel"]] * 3 + [params["obs_p0_rate"]] * 3
        d_nu = 3.0 * np.sqrt(np.asarray(v0, dtype=float))
    # Every observer starts at the first fixes, at rest (tracking._observe): the initial pose
    # error is the fixes' (3 sigma), the velocity's the declared box above.
    d_eta = np.array([min((3.0 * _sigma(params, s, i) for s, i in src if s in present), default=0.0)
                      for src in _POSE_SENSORS.values()])
    # finite even when refused (an FMU output); meaningful where bound_guaranteed = 1
    band = float(np.linalg.norm(Lam * np.where(np.isfinite(b_eta), b_eta, 0.0)))
    return {"T_o": T_o, "T_o_basis": basis, "b_eta": b_eta.tolist(), "b_nu": b_nu.tolist(),
            "estimate_band": band, "d_eta": d_eta.tolist(), "d_nu": d_nu.tolist(),
            "supported": supported, "reason": reason}


def corner_starts(e0, edot0, Lam, J, d_eta, d_nu):
    """The starts at the corners of the initial box that enlarge each |e_i| (the reaching
    phase grows with the distance) with the velocity error once with and once against the
    error's direction: the true start lies in the box around the estimate's."""
    e0 = np.asarray(e0, dtype=float)
    edot0 = np.asarray(edot0, dtype=float)
    sgn = np.where(e0 >= 0.0, 1.0, -1.0)
    e_c = e0 + sgn * Lam * np.asarray(d_eta)
    dv = Lam * (np.abs(J) @ np.asarray(d_nu))     # the weighted velocity error, per axis
    return [(e_c, edot0 + sgn * dv), (e_c, edot0 - sgn * dv)]


def perturbation_premise(report: dict, M, mu_mass: float, L_lin: float, L_ang: float) -> str:
    """ptobs's premise A1 (docs/observers.md: what the model misses in the acceleration is at
    most L) along the check's reaching phase: the declared added-mass error distorts the
    acceleration the law commands by up to mu / (1 - mu) of it, |M^-1 tau_peak| per axis.
    Returns the reason it fails, or ''. (Measured without it: 2 of 20 guaranteed paper starts
    at +-50 m, seed 777, diverged under ptobs at 100-129 m/s; the premise fails on them by 2.4x
    and 4.4x in roll, and by up to 9x on starts that did not diverge: conservative.)"""
    peak = np.abs(np.asarray(report.get("peak_wrench", [0.0] * 6), dtype=float))
    acc = np.abs(np.linalg.solve(np.asarray(M, dtype=float), peak)) * (mu_mass / max(1.0 - mu_mass, 1e-9))
    lin, ang = float(np.max(acc[:3])), float(np.max(acc[3:]))
    if lin <= L_lin and ang <= L_ang:
        return ""
    return (f"ptobs premise A1: the reaching phase's declared model error in the acceleration reaches "
            f"{lin:.3g} m/s2 / {ang:.3g} rad/s2 against ptobs_L_lin {L_lin:g} / ptobs_L_ang {L_ang:g} "
            "(the observer's convergence is not certified there)")


def true_state_verdict(check, law, trajectory, report: dict, e0, edot0, J, Lam, basis: dict,
                       premise: str = "") -> dict:
    """The first-step report on the TRUE error (module docstring): the check also from the
    initial box's corners (each must be feasible; T and T2 the largest the searches chose),
    refused where the suite gives no band or the observer's ``premise`` fails, the bound
    T_o + T2/lambda + T and the widened band."""
    reasons = list(report.get("reasons", []))
    feasible = bool(report["feasible"])
    if premise:
        feasible = False
        reasons.append(premise)
    T, T2 = float(report["T_s"]), float(report["T2_s"])
    bound = float(report["bound_s"])
    corners = []
    if feasible:
        for k, (ec, edc) in enumerate(corner_starts(e0, edot0, Lam, J, basis["d_eta"], basis["d_nu"])):
            rep = check.run(ec, edc, law, trajectory)
            pred = float(rep.get("predicted_settling_s", math.nan))
            ok = bool(rep["feasible"])
            if not ok and all(r.startswith("predicted settling") for r in rep["reasons"]):
                # the corner is a possible TRUE start, whose promise is T_o + the bound
                ok = pred <= basis["T_o"] + float(rep["bound_s"])
            corners.append({"feasible": ok, "bound_s": float(rep["bound_s"]), "predicted_s": pred})
            if not ok:
                feasible = False
                reasons.append(f"from the corner {k + 1} of the initial estimation box "
                               f"({basis['T_o_basis'].split(':')[0]}: position/attitude "
                               f"{max(basis['d_eta'][:3]):.3g} m / {max(basis['d_eta'][3:]):.3g} rad, "
                               f"velocity {max(basis['d_nu'][:3]):.3g} m/s / {max(basis['d_nu'][3:]):.3g} "
                               "rad/s): " + "; ".join(rep.get("reasons", [])))
                break
            if (rep["T_s"], rep["T2_s"]) > (T, T2):
                T, T2, bound = float(rep["T_s"]), float(rep["T2_s"]), float(rep["bound_s"])
    if not basis["supported"]:
        feasible = False
        reasons.append(basis["reason"])
    out = dict(report, feasible=feasible, reasons=reasons, T_s=T, T2_s=T2,
               bound_s=basis["T_o"] + bound, bound_estimate_s=bound,
               estimate=dict(basis, corners=corners))
    return out
