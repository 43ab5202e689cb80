"""The measures every report prints (DESIGN §9), computed from a recorded run."""
from __future__ import annotations

import math

import numpy as np

from ..vehicle.kinematics import wrap_angle
from ..vehicle.nominal import NominalModel

AXES = ("x", "y", "z", "phi", "theta", "psi")


def settling_time(t: np.ndarray, e_norm: np.ndarray, band: float) -> float:
    """First time after which ||e|| stays below ``band`` to the end (inf if it never does)."""
    above = np.nonzero(e_norm >= band)[0]
    if len(above) == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return math.inf
    return float(t[above[-1] + 1])


def chattering_index(t: np.ndarray, tau: np.ndarray) -> float:
    """Total variation of tau per second: sum ||tau_k - tau_(k-1)|| / t_final (DESIGN §9)."""
    duration = float(t[-1] - t[0])
    return float(np.sum(np.linalg.norm(np.diff(tau, axis=0), axis=1)) / duration) if duration > 0 else 0.0


def split_chattering(t: np.ndarray, tau: np.ndarray, split: float) -> tuple:
    """(transient, steady) chattering indices over [t_0, split] and [split, t_end] (DESIGN §9:
    the transient dominates a whole-run figure, so both are reported)."""
    k = int(np.searchsorted(t, split - 1e-9))
    k = min(max(k, 1), len(t) - 1)
    return chattering_index(t[:k + 1], tau[:k + 1]), chattering_index(t[k:], tau[k:])


def event_metrics(t: np.ndarray, event: np.ndarray) -> dict:
    """Transmission statistics of an event-triggered command (controller/trigger.py): events
    per second, share of steps with an event, minimum and median time between events."""
    times = t[np.asarray(event) > 0.5]
    gaps = np.diff(times)
    duration = float(t[-1] - t[0])
    return {"events": int(len(times)),
            "events_per_s": float(len(times) / duration) if duration > 0 else None,
            "event_share": float(len(times) / len(t)) if len(t) else None,
            "min_inter_event_s": float(gaps.min()) if len(gaps) else None,
            "median_inter_event_s": float(np.median(gaps)) if len(gaps) else None}


def window_rmse(err: np.ndarray, mask: np.ndarray) -> tuple:
    """(per-axis RMSE dict, position RMSE) of tracking errors over the samples in ``mask``."""
    if not mask.any():
        return {a: None for a in AXES}, None
    per_axis = {a: float(np.sqrt(np.mean(err[mask, i] ** 2))) for i, a in enumerate(AXES)}
    return per_axis, float(np.sqrt(np.mean(np.sum(err[mask, :3] ** 2, axis=1))))


def tracking_errors(eta: np.ndarray, eta_ref: np.ndarray) -> np.ndarray:
    """eta - eta_ref per sample, angles wrapped."""
    err = eta - eta_ref
    err[:, 3:] = wrap_angle(err[:, 3:])
    return err


def lumped_disturbance(result, nominal: NominalModel) -> np.ndarray:
    """True tau_d = M nu_dot + C nu + D nu + g - tau from the plant's true acceleration (§9)."""
    eta, nu, nu_dot, tau = (result.vector("eta"), result.vector("nu"), result.vector("nu_dot"),
                            result.vector("tau"))
    # Row k holds the plant's acceleration at t_k, produced by the command held over
    # [t_(k-1), t_k], i.e. the controller row k - 1 (either master order).
    applied = np.vstack([np.zeros((1, 6)), tau[:-1]])
    return np.array([nominal.lumped_disturbance(eta[k], nu[k], nu_dot[k], applied[k])
                     for k in range(len(result.time))])


def run_metrics(result, band: float, bound: float | None = None, nominal: NominalModel | None = None,
                window_from: float | None = None, observed_lambda=None) -> dict:
    """DESIGN §9 metrics of one closed-loop run.

    ``window_from`` starts the common window (the same for every law of a scenario): the
    RMSE (``rmse``, ``rmse_position_m``) and the steady-state chattering are computed over
    [window_from, t_end], the transient chattering over [0, window_from]; without it, the
    window starts at half the run. The controller's own honest bound output (``bound_s``,
    PTNSMC) takes precedence over ``bound`` when the run recorded one.

    ``observed_lambda`` (the error weights of a law that acted on an observer's estimate): the
    settling is measured on the TRUE error ||Lambda (eta - eta_ref)|| into the band widened by
    the controller's ``estimate_band`` (the promise, docs/controller.md "With an observer"),
    ``settling_on = true_state``, with the estimate's own settling (its ``e_norm``) beside it.
    """
    t = result.time
    e_norm = result["e_norm"]
    observed = {}
    eta, eta_ref = result.vector("eta"), result.vector("eta_ref")
    err = tracking_errors(eta, eta_ref)
    if observed_lambda is not None:
        true_norm = np.linalg.norm(err * np.asarray(observed_lambda, dtype=float), axis=1)
        widen = float(result["estimate_band"][-1]) if result.has("estimate_band") else 0.0
        ts_est = settling_time(t, e_norm, band)
        ts_strict = settling_time(t, true_norm, band)
        observed = {"settling_on": "true_state", "band_true": band + widen,
                    "settling_time_estimate_s": ts_est if math.isfinite(ts_est) else None,
                    "settling_time_strict_s": ts_strict if math.isfinite(ts_strict) else None,
                    "guaranteed": (bool(result["bound_guaranteed"][-1] > 0.5)
                                   if result.has("bound_guaranteed") else None)}
        e_norm, band = true_norm, band + widen
    ts = settling_time(t, e_norm, band)
    if result.has("bound_s") and float(result["bound_s"][-1]) > 0.0:
        bound = float(result["bound_s"][-1])      # the controller's own (per start: T_mode auto)
    if window_from is None:
        window_from = 0.5 * float(t[-1])
    window = t >= window_from - 1e-9
    rmse, rmse_pos = window_rmse(err, window)
    after = t >= ts if math.isfinite(ts) else np.zeros_like(t, dtype=bool)
    _, rmse_after = window_rmse(err, after)
    tau = result.vector("tau")
    transient, steady = split_chattering(t, tau, window_from)
    actuators = ["alloc_delta_r", "alloc_delta_s", "alloc_delta_bp", "alloc_delta_bs", "alloc_n_rpm"]
    out = {
        "settling_band": band,
        "settling_time_s": ts if math.isfinite(ts) else None,
        "bound_s": bound,
        "within_bound": (bool(math.isfinite(ts) and ts <= bound) if bound is not None else None),
        "window_from_s": float(window_from),
        "rmse": rmse,
        "rmse_position_m": rmse_pos,
        "rmse_position_after_settling_m": rmse_after,
        "peak_tau": [float(v) for v in np.max(np.abs(tau), axis=0)],
        "rms_tau": [float(v) for v in np.sqrt(np.mean(tau ** 2, axis=0))],
        "chattering_index": chattering_index(t, tau),
        "chattering_transient": transient,
        "chattering_steady": steady,
        "peak_speed_m_s": float(np.max(result["speed"])),
        "final_e_norm": float(e_norm[-1]),
        "peak_actuators": {a[6:]: float(np.max(np.abs(result[a]))) for a in actuators if result.has(a)},
        "saturated_fraction": float(np.mean(result["saturated"])) if result.has("saturated") else 0.0,
        "final_W_norm": float(result["W_norm"][-1]) if result.has("W_norm") else None,
        **observed,
    }
    if result.has("n_left_actual"):
        # The Otter's propellers: peak commands and how long one sat at its limit.
        from ..allocation import OtterAllocator
        alloc = OtterAllocator()
        n = np.column_stack([result["n_left"], result["n_right"]]) if result.has("n_left") else None
        if n is not None:
            out["peak_actuators"] = {"n_left": float(np.max(np.abs(n[:, 0]))),
                                     "n_right": float(np.max(np.abs(n[:, 1])))}
            at = (n <= 0.999999 * alloc.n_min) | (n >= 0.999999 * alloc.n_max)
            out["propeller_at_limit_fraction"] = float(np.mean(at.any(axis=1)))
    if result.has("cross_track") and np.any(result["cross_track"] != 0.0):
        # LOS guidance: the cross-track error after settling (else over the window).
        xt = result["cross_track"]
        sel = after if after.any() else window
        out["cross_track_from_s"] = float(ts) if after.any() else float(window_from)
        out["cross_track_rms_m"] = float(np.sqrt(np.mean(xt[sel] ** 2))) if sel.any() else None
        out["cross_track_max_m"] = float(np.max(np.abs(xt[sel]))) if sel.any() else None
        out["cross_track_rms_window_m"] = float(np.sqrt(np.mean(xt[window] ** 2))) if window.any() else None
    if result.has("event"):
        out.update(event_metrics(t, result["event"]))
    if nominal is not None and result.has("nu_dot[1]"):
        td = lumped_disturbance(result, nominal)
        est = result.vector("tau_d_hat")
        err_nn = np.linalg.norm(td - est, axis=1)
        norm_td = np.linalg.norm(td, axis=1)
        window = window.copy()
        window[0] = False
        out["nn_error_rms"] = float(np.sqrt(np.mean(err_nn[window] ** 2)))
        out["tau_d_rms"] = float(np.sqrt(np.mean(norm_td[window] ** 2)))
        out["nn_error_relative"] = out["nn_error_rms"] / out["tau_d_rms"] if out["tau_d_rms"] > 0 else None
    return out
