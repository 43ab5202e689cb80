"""RBF network estimating the lumped disturbance tau_d (paper eqs. 22-28, DESIGN §5).

    tau_d_hat = W_hat^T h(z),   h_i(z) = exp(-||z - mu_i||^2 / (2 sigma^2))   (eqs. 24, 27)

with an optional constant unit (bias) appended to h, so the network can represent the
slowly varying part of tau_d (steady current drag) exactly.

Adaptive law. The paper's eq. 29 needs W_tilde = W - W_hat, which contains the unknown
ideal weights W: it cannot be computed. This project uses instead the law of the
Lyapunov function V = 1/2 ||s||^2 + 1/2 tr(Gamma^-1 W_tilde Gamma_o^-1 W_tilde^T)
(DESIGN §5, with a constant output-side gain Gamma_o):

    W_hat_dot = Gamma ( h s^T Lambda J M^-1 Gamma_o - sigma_w W_hat ),

which cancels the W_tilde cross term of V_dot exactly for any symmetric positive
definite Gamma_o. The explicit update's step gain is capped where the discretization
would otherwise be unstable (see :meth:`RbfNetwork.update`). The tracking controller uses Gamma_o = M Lambda^-2 M, so that
Lambda J M^-1 Gamma_o = Lambda J Lambda^-2 M and the network corrects the weighted error
acceleration at the same rate Gamma ||h||^2 on every axis (Gamma_o = I is DESIGN's
literal form, whose rates differ by the square of M^-1 across axes: four orders of
magnitude for this vehicle). The sigma-modification keeps W_hat bounded without
persistent excitation; an optional projection keeps ||W_hat||_F <= W_max. The learning
term is integrated with the controller's step (explicit Euler), the leakage exactly.
"""
from __future__ import annotations

import math

import numpy as np

from .params import Param

NETWORK_PARAMETERS = [
    Param("nn", "on", "", "RBF disturbance estimator", kind="string", choices=("on", "off")),
    Param("nn_centers", 48, "", "Number of RBF units N", kind="integer", lo=0, hi=4096),
    Param("nn_width", 2.0, "1", "RBF width sigma (normalized input)", lo=0.0, lo_open=True, hi=100.0),
    Param("nn_gamma", 1.0, "1", "Adaptation gain Gamma (uniform weighted rate, 1/s^2)",
          lo=0.0, hi=1e6),
    Param("nn_sigma_w", 0.1, "1", "sigma-modification coefficient (leak rate Gamma sigma_w)",
          lo=0.0, hi=1e6),
    Param("nn_w_max", 0.0, "1", "Projection radius on ||W_hat||_F (0 = none)", lo=0.0),
    Param("nn_seed", 0, "", "Seed of the RBF centres", kind="integer", lo=0, hi=2**31 - 1),
    Param("nn_bias", "on", "", "Constant unit in the RBF layer", kind="string", choices=("on", "off")),
    Param("nn_s_norm", 0.1, "1", "Normalized adaptation: the learning signal s is divided by "
          "1 + (||s|| / nn_s_norm)^2, so the reaching transient (s far outside the boundary layer, "
          "not a model error) does not wind the network up (0 = off)", lo=0.0),
]


def latin_hypercube(n: int, dim: int, seed: int, lo: float = -1.0, hi: float = 1.0) -> np.ndarray:
    """n seeded Latin-hypercube points in [lo, hi]^dim (one point per stratum and axis)."""
    rng = np.random.default_rng(seed)
    strata = np.stack([rng.permutation(n) for _ in range(dim)], axis=1)
    return lo + (hi - lo) * (strata + rng.uniform(size=(n, dim))) / n


class RbfNetwork:
    """Gaussian RBF network with N centres in a normalized input space, 6 outputs.

    Parameters
    ----------
    n_centers : int
        Number of Gaussian units N (0: bias only, or nothing).
    input_dim : int
        Dimension of z.
    width : float
        Width sigma of every unit (z is normalized to about [-1, 1]).
    gamma : float
        Adaptation gain Gamma (scalar, 1/s^2 with the controller's Gamma_o).
    sigma_w : float
        sigma-modification rate (1/s), >= 0.
    w_max : float
        Projection radius on ||W_hat||_F; 0 disables the projection.
    seed : int
        Seed of the Latin-hypercube centres.
    bias : bool
        Append a constant unit to h.
    """

    def __init__(self, n_centers: int = 48, input_dim: int = 12, width: float = 2.0,
                 gamma: float = 1.0, sigma_w: float = 0.1, w_max: float = 0.0,
                 seed: int = 0, bias: bool = True, outputs: int = 6):
        if n_centers < 0 or input_dim < 1:
            raise ValueError("n_centers must be >= 0 and input_dim >= 1")
        if not width > 0.0:
            raise ValueError(f"RBF width must be > 0, got {width!r}")
        self.centers = latin_hypercube(n_centers, input_dim, seed) if n_centers else np.zeros((0, input_dim))
        self.width = float(width)
        self.gamma = float(gamma)
        self.sigma_w = float(sigma_w)
        self.w_max = float(w_max)
        self.bias = bool(bias)
        self.size = n_centers + (1 if bias else 0)
        self._m = int(outputs)
        self.W = np.zeros((self.size, outputs))
        # adapt's one product: [W | h] [[d I, 0], [g s^T A, 0]] = [d W + h (g s^T A), 0];
        # the diagonal d (the leak) is rewritten only when it changes.
        self._B = np.zeros((self._m + 1, self._m + 1))
        self._B_decay = None
        self._inv2s2 = 1.0 / (2.0 * self.width ** 2)
        self._n = n_centers
        self._c2 = np.einsum("ij,ij->i", self.centers, self.centers)
        # features() in a few array operations: ||z - mu_i||^2 = ||mu_i||^2 - 2 mu_i . z + ||z||^2
        # with -2 folded into the centres (exact: a power of two), and a zero row for the
        # bias unit, so that h comes out of exp whole (its last entry is then set to 1).
        self._cm2 = -2.0 * self.centers
        self._c2_aug = self._c2
        if self.bias:
            self._cm2 = np.vstack([self._cm2, np.zeros((1, input_dim))])
            self._c2_aug = np.append(self._c2, 0.0)
        self._neg_inv2s2 = -self._inv2s2
        self._norm = None              # (W, ||W||_F) of the last weight_norm
        self._scratch = None           # (the [W | h] array, h) whose scratch column holds h
        self._zeros = np.zeros(self.size)   # features_squashed's min(., 0) (no scalar to convert)
        self._fro = None               # ([W | h] array, ||W||_F) of the last frobenius
        self._zviews = None            # features_squashed's input buffer and its views
        # features_squashed in one product: the rows [-2 mu_i, ||mu_i||^2 - 1, 1] scaled by
        # -1 / (2 sigma^2), against [z, 1, ||z||^2 + 1] (the constant slot's 1 is in z . z).
        k = self._neg_inv2s2
        self._aug = np.hstack([self._cm2 * k, ((self._c2_aug - 1.0) * k)[:, None],
                               np.full((self.size, 1), k)]) if self.size else np.zeros((0, input_dim + 2))

    @property
    def W(self) -> np.ndarray:
        """W_hat (N x 6): the first columns of an (N x 7) array whose last column is
        scratch for :meth:`estimate` and :meth:`adapt` (never part of the weights)."""
        W = self._W
        # Made on the first read after adapt (the step itself reads none), and re-linked for
        # a copied or unpickled network.
        if W is None or W.base is not self._Wa:
            W = self._W = self._Wa[:, :-1]
        return W

    @W.setter
    def W(self, value) -> None:
        value = np.asarray(value, dtype=float)
        Wa = np.zeros((value.shape[0], value.shape[1] + 1))
        Wa[:, :-1] = value
        self._Wa, self._W = Wa, Wa[:, :-1]

    def features(self, z) -> np.ndarray:
        """h(z) (eq. 24), with the bias unit last when enabled (a new array).

        The same operations as exp(-max(||mu||^2 - 2 (C z) + ||z||^2, 0) / (2 sigma^2)),
        with the signs and the factor 2 moved where they are exact (bit for bit)."""
        z = np.asarray(z, dtype=float)
        d2 = self._cm2 @ z
        d2 += self._c2_aug
        d2 += float(z @ z)
        np.maximum(d2, 0.0, out=d2)
        d2 *= self._neg_inv2s2
        np.exp(d2, out=d2)
        if self.bias:
            d2[-1] = 1.0
        return d2

    def features_squashed(self, lin: list, squash: list) -> np.ndarray:
        """h(z) for z = [lin, tanh(squash)] (the tracking controller's input; a new array).

        The value of :meth:`features`, re-associated (tests/test_speed_oracle.py, 1e-12):
        -(||mu_i||^2 - 2 mu_i . z + ||z||^2) / (2 sigma^2) is one matrix-vector product of
        the scaled rows [-2 mu_i, ||mu_i||^2 - 1, 1] with [z, 1, ||z||^2 + 1] (the factor
        distributed over the terms, the sum in BLAS's order), so h = exp(min(., 0)) takes
        four numpy calls instead of nine (issue 20). The tanh is numpy's, as before."""
        n, m = len(lin), len(lin) + len(squash)
        views = self._zviews
        # (A copy or an unpickled network holds the views as separate arrays: rebuilt.)
        if views is None or views[0] != n or views[1] != m or views[3].base is not views[2]:
            # A buffer [z, 1, ||z||^2 + 1] and its views, kept (z never leaves this method).
            z = np.zeros(m + 2)
            z[m] = 1.0
            views = self._zviews = (n, m, z, z[:m], z[n:m])
        _, _, z, zin, tail = views
        zin[:] = lin + squash
        np.tanh(tail, tail)
        z[-1] = 0.0
        z[-1] = z.dot(z)                       # ||z||^2 + 1
        d = self._aug.dot(z)                   # ndarray.dot: matmul's BLAS call, less overhead
        np.minimum(d, self._zeros, out=d)      # min(., 0) against zeros: the same values
        np.exp(d, d)
        if self.bias:
            d[-1] = 1.0
        return d

    def output(self, h) -> np.ndarray:
        """tau_d_hat = W_hat^T h (eq. 27)."""
        return self.W.T @ h

    def update(self, h, s, A, dt: float, loop_gain: float = 1.0) -> None:
        """One step of W_hat_dot = Gamma (h s^T A - sigma_w W_hat) (replaces eq. 29).

        ``A`` is Lambda J M^-1 Gamma_o (6 x 6). ``loop_gain`` bounds the largest eigenvalue
        of A M^-1 J^T Lambda (how fast tau_d_hat moves s per unit of Gamma ||h||^2). The
        explicit step is stable only while dt Gamma ||h||^2 loop_gain stays well below 1,
        so the step's gain is capped at 0.5 / (||h||^2 loop_gain): a discrete-time
        safeguard that leaves the continuous-time law unchanged whenever it is resolved.
        """
        self.update_direction(h, s @ A, dt, loop_gain)

    def update_direction(self, h, sA, dt: float, loop_gain: float = 1.0) -> None:
        """:meth:`update` with the row vector s^T A already formed (6 floats or an array)."""
        g = self.gamma * dt
        cap = 0.5 / max(float(h @ h) * loop_gain, 1e-12)
        if g > cap:
            g = cap
        # A new array (the same operations as in place): W is replaced, never edited, so a
        # caller may keep the old one to roll back, and weight_norm is cached per array.
        W = self.W * math.exp(-g * self.sigma_w) if self.sigma_w > 0.0 else self.W.copy()
        step = np.multiply.outer(h, sA)      # np.outer(h, sA), then times g: the same bits
        step *= g
        W += step
        if self.w_max > 0.0:
            norm = math.sqrt(float(np.einsum("ij,ij->", W, W)))
            if norm > self.w_max:
                W *= self.w_max / norm
        self.W = W

    def estimate(self, lin: list, squash: list):
        """(h, tau_d_hat, h . h) for z = [lin, tanh(squash)]: :meth:`features_squashed`, then
        W_hat^T h and h . h in one BLAS product of h with [W | h] (h written into the scratch
        column; re-associated against W.T @ h and h @ h: tests/test_speed_oracle.py)."""
        h = self.features_squashed(lin, squash)
        Wa = self._Wa
        Wa[:, -1] = h
        self._scratch = (Wa, h)
        out = h.dot(Wa).tolist()
        hh = out.pop()
        return h, out, hh

    def adapt(self, h, hh: float, sA, dt: float, loop_gain: float = 1.0) -> float:
        """:meth:`update_direction` for the controller step, with :meth:`estimate`'s h and
        h . h; returns :meth:`frobenius` of the new weights.

        Re-associated (tests/test_speed_oracle.py, 1e-12): the leak and the learning term
        are one BLAS product [W | h] [[d I, 0], [g s^T A, 0]] = d W + h (g s^T A) (the gain
        multiplies s^T A first: h_i (sA_j g), not (h_i sA_j) g), and the projection's norm
        is :meth:`frobenius`'s. Four numpy calls instead of eight (issue 20)."""
        g = self.gamma * dt
        x = hh * loop_gain
        cap = 0.5 / (1e-12 if 1e-12 > x else x)      # max(x, 1e-12) as the builtin compares
        if g > cap:
            g = cap
        decay = math.exp(-g * self.sigma_w) if self.sigma_w > 0.0 else 1.0
        B, m = self._B, self._m
        if decay != self._B_decay:
            B[:m, :m] = np.eye(m) * decay
            self._B_decay = decay
        a0, a1, a2, a3, a4, a5 = sA
        if m == 6:                       # the whole row at once (its last entry stays 0)
            B[6] = (a0 * g, a1 * g, a2 * g, a3 * g, a4 * g, a5 * g, 0.0)
        else:
            B[m, :m] = (a0 * g, a1 * g, a2 * g, a3 * g, a4 * g, a5 * g)
        # h into the scratch column again unless estimate's write is still there: W may have
        # been assigned since (a rolled-back advance retried), which leaves that column 0.
        Wa = self._Wa
        scratch = self._scratch
        if scratch is None or scratch[0] is not Wa or scratch[1] is not h:
            Wa[:, -1] = h
        # A new array (its scratch column 0): W is replaced, never edited, so the caller may
        # keep the old one to roll back.
        Wa = Wa.dot(B)
        norm = math.sqrt(np.vdot(Wa, Wa))
        if self.w_max > 0.0 and norm > self.w_max:
            Wa *= self.w_max / norm
            norm = math.sqrt(np.vdot(Wa, Wa))
        self._Wa = Wa
        self._W = None                   # the view W is made when read (W)
        self._fro = (Wa, norm)
        return norm

    def checkpoint(self):
        """A token of the weights for :meth:`rollback`: the [W | h] array (its weight columns
        are never edited in place, adapt and the setter replace it) and its cached norm, which
        a recomputation over the view W could give one ulp apart (another summation order;
        measured with another numpy build)."""
        return self._Wa, self._fro

    def rollback(self, token) -> None:
        """The weights of :meth:`checkpoint`'s token again, with their norm."""
        self._Wa, self._fro = token
        self._W = None

    def frobenius(self) -> float:
        """||W_hat||_F as BLAS's dot of W with itself (re-associated against
        :attr:`weight_norm`'s einsum: 1e-12), computed once per weight array."""
        cached = self._fro
        if cached is not None and cached[0] is self._Wa:
            return cached[1]
        W = self.W
        norm = math.sqrt(float(np.vdot(W, W)))   # W alone: the scratch column may hold h
        self._fro = (self._Wa, norm)
        return norm

    @property
    def weight_norm(self) -> float:
        """||W_hat||_F, computed once per weight array (the class replaces W, never edits it:
        an in-place edit from outside must assign a new array instead)."""
        W = self.W
        cached = self._norm
        if cached is not None and cached[0] is W:
            return cached[1]
        Wc = np.ascontiguousarray(W)      # einsum sums a strided view in another order
        norm = math.sqrt(float(np.einsum("ij,ij->", Wc, Wc)))
        self._norm = (W, norm)
        return norm
