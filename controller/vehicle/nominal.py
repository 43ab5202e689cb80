"""The controller's nominal model M nu_dot + C(nu) nu + D nu + g(eta) = tau + tau_d (paper eq. 8).

DESIGN §4: M is the NPS AUV mass matrix (rigid body + added mass, rho = 1000,
m = 5454.54); D is the paper's diagonal (section 4.1; entries 3-6 are the legacy model
linearized at 1 m/s); C is either the paper's constant matrix (a faithful reproduction)
or, by default, the physically consistent C(nu) built from M with Fossen's
skew-symmetric construction; g(eta) is the restoring vector of the known zG W.
Everything this model misses is tau_d, left to the RBF network.
"""
from __future__ import annotations

import math

import numpy as np

from .npsauv import NpsAuvParameters, mass_matrix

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
    """

    def __init__(self, coriolis: str = "physical", compensate_restoring: bool = True,
                 params: NpsAuvParameters = NpsAuvParameters()):
        if coriolis not in ("physical", "paper"):
            raise ValueError(f"coriolis must be 'physical' or 'paper', got {coriolis!r}")
        self.coriolis = coriolis
        self.compensate_restoring = bool(compensate_restoring)
        self.M = mass_matrix(params)
        self.Minv = np.linalg.inv(self.M)
        self.D = PAPER_D.copy()
        self._d = np.diag(self.D).copy()
        self._zgw = params.zG * params.W - params.zB * params.B
        self._wb = params.W - params.B

    def C(self, nu) -> np.ndarray:
        return PAPER_C if self.coriolis == "paper" else coriolis_from_mass(self.M, nu)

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
        a0, a1, a2, b0, b1, b2 = (self.M @ nu).tolist()   # Python floats: faster scalar math
        u, v, w, p, q, r = nu.tolist()
        return np.array([q * a2 - r * a1, r * a0 - p * a2, p * a1 - q * a0,
                         v * a2 - w * a1 + q * b2 - r * b1,
                         w * a0 - u * a2 + r * b0 - p * b2,
                         u * a1 - v * a0 + p * b1 - q * b0])

    def bias(self, eta, nu) -> np.ndarray:
        """C(nu) nu + D nu + g(eta): the nominal force the law cancels."""
        nu = np.asarray(nu, dtype=float)
        return self.coriolis_force(nu) + self._d * nu + self.g(eta)

    def lumped_disturbance(self, eta, nu, nu_dot, tau) -> np.ndarray:
        """tau_d = M nu_dot + C nu + D nu + g - tau: what the nominal model misses (DESIGN §9)."""
        return self.M @ np.asarray(nu_dot, dtype=float) + self.bias(eta, nu) - np.asarray(tau, dtype=float)
