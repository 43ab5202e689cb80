"""Rigid-body kinematics in NED with zyx Euler angles (DESIGN §3).

eta = [x y z phi theta psi] (NED, metres, radians), nu = [u v w p q r] (body).
The 6-DOF kinematics are eta_dot = J(eta) nu, J = blockdiag(R_zyx, T_zyx)
(paper eq. 1). T_zyx is singular at theta = +-90 deg; every function that needs
T^-1 or T raises :class:`KinematicSingularityError` there instead of returning inf.
"""
from __future__ import annotations

import math

import numpy as np

#: |cos(theta)| below this is treated as the gimbal-lock singularity of T_zyx.
COS_THETA_MIN = 1e-6
_INF = math.inf
#: Default pitch guard of the controllers' Euler kinematics (rad): beyond it, T_zyx and its
#: derivatives are evaluated at the guard (see :func:`guarded_pitch`, docs/controller.md).
PITCH_GUARD = math.radians(80.0)


class KinematicSingularityError(ValueError):
    """Raised when theta is (numerically) +-90 deg, where T_zyx(phi, theta) is singular."""


def check_pitch(theta: float) -> float:
    """Return cos(theta), raising :class:`KinematicSingularityError` near +-90 deg."""
    c = math.cos(theta)
    if abs(c) < COS_THETA_MIN or not math.isfinite(c):
        raise KinematicSingularityError(
            f"Euler-angle kinematics are singular at theta = {math.degrees(theta):.6g} deg "
            f"(|cos theta| = {abs(c):.3g} < {COS_THETA_MIN:g}); zyx Euler angles cannot "
            "represent attitude at +-90 deg pitch")
    return c


def guarded_pitch(theta: float, guard: float | None) -> float:
    """theta clamped to [-guard, guard] for the attitude block T_zyx of a controller.

    Why: T_zyx and J_dot contain 1/cos(theta) and tan(theta), unbounded at +-90 deg, a
    pitch a vehicle can reach. A controller that must stay defined there evaluates the
    attitude kinematics at the guard instead: exact for |theta| <= guard, finite and
    continuous everywhere (R_zyx always uses the true angles). ``guard = None`` keeps the
    exact kinematics, which raise :class:`KinematicSingularityError` at the singularity.
    """
    if guard is None or theta != theta:
        return theta
    return min(max(theta, -guard), guard)


def wrap_angle(a):
    """Wrap angle(s) to (-pi, pi] (DESIGN §3: errors in angles are always wrapped)."""
    w = np.remainder(np.asarray(a, dtype=float) + math.pi, 2.0 * math.pi) - math.pi
    w = np.where(w <= -math.pi, w + 2.0 * math.pi, w)
    return float(w) if np.ndim(w) == 0 else w


def rotation_entries(cphi, sphi, cth, sth, cpsi, spsi):
    """The nine entries of R_zyx, row by row, from the angles' cosines and sines.

    The one place R_zyx is written out: floats for the scalar hot paths (plant derivative,
    control law), numpy arrays for the observers' batched sigma points.
    """
    return (cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth,
            spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi,
            -sth, cth * sphi, cth * cphi)


def rotation_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body-to-NED rotation matrix R_zyx(phi, theta, psi) = Rz(psi) Ry(theta) Rx(phi)."""
    return np.array(rotation_entries(math.cos(phi), math.sin(phi), math.cos(theta),
                                     math.sin(theta), math.cos(psi), math.sin(psi))).reshape(3, 3)


def transform_zyx(phi: float, theta: float) -> np.ndarray:
    """Angular-velocity transformation T_zyx: [phi_dot theta_dot psi_dot] = T [p q r]."""
    cth = check_pitch(theta)
    cphi, sphi = math.cos(phi), math.sin(phi)
    tth = math.sin(theta) / cth
    return np.array([
        [1.0, sphi * tth, cphi * tth],
        [0.0, cphi, -sphi],
        [0.0, sphi / cth, cphi / cth],
    ])


def jacobian(eta, pitch_guard: float | None = None) -> np.ndarray:
    """J(eta) = blockdiag(R_zyx, T_zyx) of eta_dot = J(eta) nu (paper eq. 1, DESIGN §3).

    With ``pitch_guard`` the T block is evaluated at :func:`guarded_pitch` (never raises)."""
    eta = np.asarray(eta, dtype=float)
    J = np.zeros((6, 6))
    J[:3, :3] = rotation_zyx(eta[3], eta[4], eta[5])
    J[3:, 3:] = transform_zyx(eta[3], guarded_pitch(float(eta[4]), pitch_guard))
    return J


def jacobian_inverse(eta, pitch_guard: float | None = None) -> np.ndarray:
    """J(eta)^-1 = blockdiag(R^T, T^-1), with T^-1 in closed form (no numerical inverse).

    With ``pitch_guard`` the T^-1 block is the inverse of the guarded T of :func:`jacobian`."""
    eta = np.asarray(eta, dtype=float)
    phi, theta = float(eta[3]), float(eta[4])
    Jinv = np.zeros((6, 6))
    Jinv[:3, :3] = rotation_zyx(phi, theta, eta[5]).T
    theta = guarded_pitch(theta, pitch_guard)
    check_pitch(theta)
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    Jinv[3:, 3:] = np.array([
        [1.0, 0.0, -sth],
        [0.0, cphi, cth * sphi],
        [0.0, -sphi, cth * cphi],
    ])
    return Jinv


def euler_partials(phi: float, theta: float, psi: float):
    """Partial derivatives of R_zyx and T_zyx with respect to the Euler angles.

    Returns ``(dR_dphi, dR_dtheta, dR_dpsi, dT_dphi, dT_dtheta)`` (3 x 3 each; T does not
    depend on psi). Used by :func:`jacobian_dot` and by the observers' analytic Jacobian.
    """
    cth = check_pitch(theta)
    cphi, sphi = math.cos(phi), math.sin(phi)
    sth = math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    tth = sth / cth
    dR_dphi = np.array([
        [0.0, spsi * sphi + cpsi * sth * cphi, spsi * cphi - cpsi * sphi * sth],
        [0.0, -cpsi * sphi + cphi * sth * spsi, -cpsi * cphi - sth * spsi * sphi],
        [0.0, cth * cphi, -cth * sphi],
    ])
    dR_dth = np.array([
        [-cpsi * sth, cpsi * cth * sphi, cpsi * cphi * cth],
        [-spsi * sth, sphi * cth * spsi, cth * spsi * cphi],
        [-cth, -sth * sphi, -sth * cphi],
    ])
    dR_dpsi = np.array([
        [-spsi * cth, -cpsi * cphi - spsi * sth * sphi, cpsi * sphi - spsi * cphi * sth],
        [cpsi * cth, -spsi * cphi + sphi * sth * cpsi, spsi * sphi + sth * cpsi * cphi],
        [0.0, 0.0, 0.0],
    ])
    sec2 = 1.0 / (cth * cth)
    dT_dphi = np.array([
        [0.0, cphi * tth, -sphi * tth],
        [0.0, -sphi, -cphi],
        [0.0, cphi / cth, -sphi / cth],
    ])
    dT_dth = np.array([
        [0.0, sphi * sec2, cphi * sec2],
        [0.0, 0.0, 0.0],
        [0.0, sphi * tth / cth, cphi * tth / cth],
    ])
    return dR_dphi, dR_dth, dR_dpsi, dT_dphi, dT_dth


def jacobian_dot(eta, nu) -> np.ndarray:
    """Analytic time derivative J_dot(eta, eta_dot) along eta_dot = J(eta) nu (DESIGN §5).

    Each entry of J depends on (phi, theta, psi) only, so
    J_dot = dJ/dphi * phi_dot + dJ/dtheta * theta_dot + dJ/dpsi * psi_dot,
    with the Euler rates from [phi_dot theta_dot psi_dot] = T_zyx [p q r].
    """
    eta = np.asarray(eta, dtype=float)
    nu = np.asarray(nu, dtype=float)
    phi, theta, psi = eta[3], eta[4], eta[5]
    dR_dphi, dR_dth, dR_dpsi, dT_dphi, dT_dth = euler_partials(phi, theta, psi)
    dphi, dth, dpsi = transform_zyx(phi, theta) @ nu[3:]
    Jd = np.zeros((6, 6))
    Jd[:3, :3] = dR_dphi * dphi + dR_dth * dth + dR_dpsi * dpsi
    Jd[3:, 3:] = dT_dphi * dphi + dT_dth * dth
    return Jd


def euler_terms(eta, nu, pitch_guard: float | None = None):
    """The entries of J(eta), J(eta)^-1 and J_dot nu as Python floats (the laws' hot path).

    Returns ``(K, Jdnu)``: K = (R00, R01, R02, R10, R11, R12, R20, R21, R22, cphi, sphi,
    cth, sth, tth) with R = R_zyx at the true angles and cth, sth, tth at the guarded pitch
    (:func:`guarded_pitch`), the T_zyx block's trigonometry; Jdnu the six floats of
    J_dot nu. :func:`jacobian_terms` builds its arrays from these same floats, and
    :func:`j_times`, :func:`j_inv_times`, :func:`j_transpose_times` apply them to vectors
    (floats are cheaper than numpy calls on 6-vectors: issue 20).

    J_dot nu is evaluated analytically along eta_dot = J nu: the position block gives
    R (omega x v) (since R_dot = R S(omega)); the attitude block gives
    (dT/dphi phi_dot + dT/dtheta theta_dot) omega.
    """
    phi, theta, psi = (eta[3:6].tolist() if isinstance(eta, np.ndarray)
                       else [float(a) for a in eta[3:6]])
    u, v, w, p, q, r = nu.tolist() if isinstance(nu, np.ndarray) else [float(a) for a in nu]
    return euler_floats(phi, theta, psi, u, v, w, p, q, r, pitch_guard)


def euler_floats(phi, theta, psi, u, v, w, p, q, r, pitch_guard=None):
    """:func:`euler_terms` from the nine floats (no conversion: the controller step's form).

    :func:`rotation_entries`, :func:`guarded_pitch` and :func:`check_pitch` are written out
    here with the same operations (one call instead of four on the hot path)."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    c0, s0 = math.cos(theta), math.sin(theta)
    R00, R01, R02 = cpsi * c0, -spsi * cphi + cpsi * s0 * sphi, spsi * sphi + cpsi * cphi * s0
    R10, R11, R12 = spsi * c0, cpsi * cphi + sphi * s0 * spsi, -cpsi * sphi + s0 * spsi * cphi
    R20, R21, R22 = -s0, c0 * sphi, c0 * cphi
    if pitch_guard is not None and theta == theta:
        # min(max(theta, -guard), guard) as the comparisons max and min make (max(a, b) is b
        # only if b > a; min(a, b) is b only if b < a), without the two builtin calls
        lo = -pitch_guard
        guarded = lo if lo > theta else theta
        if pitch_guard < guarded:
            guarded = pitch_guard
        if guarded != theta:
            theta = guarded
            c0, s0 = math.cos(theta), math.sin(theta)
    cth, sth = c0, s0
    if not COS_THETA_MIN <= abs(cth) < _INF:    # |cos| < min, or not finite (NaN fails both)
        check_pitch(theta)
    tth = sth / cth
    # Position block: R (omega x v).
    cx, cy, cz = q * w - r * v, r * u - p * w, p * v - q * u
    # Attitude block: Euler rates, then dT/dphi and dT/dtheta applied to omega.
    sq_cr = sphi * q + cphi * r
    dphi = p + sq_cr * tth
    dth = cq_sr = cphi * q - sphi * r
    sec2 = 1.0 / (cth * cth)
    Jdnu = [
        R00 * cx + R01 * cy + R02 * cz,
        R10 * cx + R11 * cy + R12 * cz,
        R20 * cx + R21 * cy + R22 * cz,
        dphi * cq_sr * tth + dth * sq_cr * sec2,
        dphi * (-sphi * q - cphi * r),
        dphi * cq_sr / cth + dth * sq_cr * sth * sec2,
    ]
    return (R00, R01, R02, R10, R11, R12, R20, R21, R22, cphi, sphi, cth, sth, tth), Jdnu


def j_times(K, x) -> list:
    """J x from :func:`euler_terms`' K (six floats; the entries of :func:`jacobian`, summed
    left to right)."""
    R00, R01, R02, R10, R11, R12, R20, R21, R22, cphi, sphi, cth, _, tth = K
    x0, x1, x2, x3, x4, x5 = x
    return [R00 * x0 + R01 * x1 + R02 * x2, R10 * x0 + R11 * x1 + R12 * x2,
            R20 * x0 + R21 * x1 + R22 * x2,
            x3 + (sphi * tth) * x4 + (cphi * tth) * x5, cphi * x4 - sphi * x5,
            (sphi / cth) * x4 + (cphi / cth) * x5]


def j_inv_times(K, x) -> list:
    """J^-1 x = [R^T x_lin; T^-1 x_ang] from K (six floats)."""
    R00, R01, R02, R10, R11, R12, R20, R21, R22, cphi, sphi, cth, sth, _ = K
    x0, x1, x2, x3, x4, x5 = x
    return [R00 * x0 + R10 * x1 + R20 * x2, R01 * x0 + R11 * x1 + R21 * x2,
            R02 * x0 + R12 * x1 + R22 * x2,
            x3 - sth * x5, cphi * x4 + (cth * sphi) * x5, -sphi * x4 + (cth * cphi) * x5]


def j_transpose_times(K, x) -> list:
    """J^T x = [R^T x_lin; T^T x_ang] from K (six floats)."""
    R00, R01, R02, R10, R11, R12, R20, R21, R22, cphi, sphi, cth, _, tth = K
    x0, x1, x2, x3, x4, x5 = x
    return [R00 * x0 + R10 * x1 + R20 * x2, R01 * x0 + R11 * x1 + R21 * x2,
            R02 * x0 + R12 * x1 + R22 * x2,
            x3, (sphi * tth) * x3 + cphi * x4 + (sphi / cth) * x5,
            (cphi * tth) * x3 - sphi * x4 + (cphi / cth) * x5]


def jacobian_terms(eta, nu, pitch_guard: float | None = None):
    """J(eta), J(eta)^-1 and J_dot nu in one pass, as numpy arrays (:func:`euler_terms`).

    Same values as :func:`jacobian`, :func:`jacobian_inverse` and
    ``jacobian_dot(eta, nu) @ nu``, with shared trigonometry. With ``pitch_guard`` every
    attitude-block term is evaluated at :func:`guarded_pitch` (R and the position block keep
    the true pitch), so the result is finite at any attitude.
    """
    K, Jdnu = euler_terms(eta, nu, pitch_guard)
    R00, R01, R02, R10, R11, R12, R20, R21, R22, cphi, sphi, cth, sth, tth = K
    # One array call each (row assignments into np.zeros cost more than the whole build).
    J = np.array((R00, R01, R02, 0.0, 0.0, 0.0, R10, R11, R12, 0.0, 0.0, 0.0,
                  R20, R21, R22, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, sphi * tth, cphi * tth,
                  0.0, 0.0, 0.0, 0.0, cphi, -sphi, 0.0, 0.0, 0.0, 0.0, sphi / cth, cphi / cth)
                 ).reshape(6, 6)
    Jinv = np.array((R00, R10, R20, 0.0, 0.0, 0.0, R01, R11, R21, 0.0, 0.0, 0.0,
                     R02, R12, R22, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -sth,
                     0.0, 0.0, 0.0, 0.0, cphi, cth * sphi, 0.0, 0.0, 0.0, 0.0, -sphi, cth * cphi)
                    ).reshape(6, 6)
    return J, Jinv, np.array(Jdnu)


def wrap_errors(de) -> np.ndarray:
    """eta - eta_d with the three angle components wrapped to (-pi, pi] (DESIGN §3)."""
    return np.array(wrap_error_list(de.tolist() if isinstance(de, np.ndarray) else
                                    [float(x) for x in de]))


def wrap_error_list(de: list) -> list:
    """:func:`wrap_errors` on a list of six floats (a new list; the same arithmetic)."""
    out = list(de)
    two_pi, pi = 2.0 * math.pi, math.pi
    for i in (3, 4, 5):
        a = math.fmod(out[i] + pi, two_pi)
        if a <= 0.0:
            a += two_pi
        out[i] = a - pi
    return out
