"""The controller's nominal actuator model: fin and propeller forces (model spec §5).

The allocator (``controller/allocation.py``) linearizes these forces in the commands; it runs
inside the Python controller FMU, which must need no compiled code, so this is a pure-Python
statement of the actuator part of the vehicle model, read from the vehicle's data table
(``npsauv.json`` through :class:`NpsAuvParameters`). The truth model's own copy is C
(``fmu_src/native/plant/npsauv_model.c``, ``npsauv_actuator_forces``); the tests check that the
two agree to rounding (tests/test_native_oracle.py).
"""
from __future__ import annotations

import math

from .npsauv import PROP_ADVANCE, PROP_THRUST, NpsAuvParameters


class ActuatorModel:
    """tau_1..tau_6 of the fins and the propeller as functions of the relative velocity."""

    def __init__(self, params: NpsAuvParameters = NpsAuvParameters()):
        c, r2, r3, r4 = params.coefficients, params.r2, params.r3, params.r4
        self._fx = (r3 * c["Xrdr"], r3 * c["Xqds"], r3 * c["Xqdb2"], r2 * c["Xvdr"],
                    r2 * c["Xwds"], r2 * c["Xwdb2"], r2 * c["Xdsds"], r2 * c["Xdbdb2"],
                    r2 * c["Xdrdr"], r3 * c["Xqdsn"], r2 * c["Xwdsn"], r2 * c["Xdsdsn"])
        self._fy = r2 * c["Ydr"]
        self._fz = (r2 * c["Zds"], r2 * c["Zdb2"], r3 * c["Zqn"], r2 * c["Zwn"], r2 * c["Zdsn"])
        self._fk = (r4 * c["Kpn"], r3 * c["Kprop"], r3 * c["Kdb2"])
        self._fm = (r4 * c["Mqn"], r3 * c["Mwn"], r3 * c["Mdsn"], r3 * c["Mds"], r3 * c["Mdb2"])
        self._fn = (r3 * c["Nprop"], r3 * c["Ndr"])
        ct = 0.5 * PROP_THRUST * params.L * params.L
        self._prop = (r2 * params.Cd0, ct, 1.0 / (math.sqrt(ct + 1.0) - 1.0))
        # forces_at_rest's short form needs every coefficient finite and far from overflow.
        coefs = (*self._fx, self._fy, *self._fz, *self._fk, *self._fm, *self._fn, *self._prop)
        self._rest_ok = all(abs(c) < 1e50 for c in coefs)
        if all(map(math.isfinite, coefs + (PROP_ADVANCE,))):
            self.actuator_forces = self._generated_forces()

    def _generated_forces(self):
        """:meth:`actuator_forces` with this model's coefficients as literals (``repr``
        round-trips floats): the same expressions in the same order, so the same floats,
        without the attribute reads and tuple unpacking of every call (the allocator's hot
        path, issue 20)."""
        (Xrdr, Xqds, Xqdb2, Xvdr, Xwds, Xwdb2, Xdsds, Xdbdb2, Xdrdr,
         Xqdsn, Xwdsn, Xdsdsn) = map(repr, self._fx)
        Zds, Zdb2, Zqn, Zwn, Zdsn = map(repr, self._fz)
        Kpn, Kprop, Kdb2 = map(repr, self._fk)
        Mqn, Mwn, Mdsn, Mds, Mdb2 = map(repr, self._fm)
        Nprop, Ndr = map(repr, self._fn)
        cd0r2, c_ct, inv_k1 = map(repr, self._prop)
        src = f"""def actuator_forces(u, v, w, p, q, r, dr, ds, db, dbp, dbs, n_rad):
    uu = u * u
    an = {PROP_ADVANCE!r} * n_rad
    aan = an * abs(an)
    uprop = {cd0r2} * (aan - u * abs(u))
    qarg = {c_ct} * aan + uu
    sq = _sqrt(qarg) if qarg > 0.0 else 0.0
    sgn_n = 1.0 if n_rad > 0.0 else (-1.0 if n_rad < 0.0 else 0.0)
    eu = -u + sgn_n * (sq - abs(u)) * {inv_k1}
    euu = eu * u
    bsum = dbp + dbs
    X = ({Xrdr} * u * r * dr + ({Xqds} * ds + {Xqdb2} * bsum) * u * q
         + {Xvdr} * u * v * dr + ({Xwds} * ds + {Xwdb2} * bsum) * u * w
         + ({Xdsds} * ds * ds + {Xdbdb2} * db * db + {Xdrdr} * dr * dr) * uu
         + {Xqdsn} * q * ds * eu + {Xwdsn} * w * ds * eu + {Xdsdsn} * ds * ds * euu
         + uprop)
    Y = {self._fy!r} * uu * dr
    Z = uu * ({Zds} * ds + {Zdb2} * bsum) + {Zqn} * q * eu + {Zwn} * w * eu + {Zdsn} * ds * euu
    K = {Kpn} * p * eu + {Kprop} * uu * u + {Kdb2} * uu * bsum
    Mm = {Mqn} * q * eu + {Mwn} * w * eu + {Mdsn} * ds * euu + uu * ({Mds} * ds + {Mdb2} * bsum)
    N = uu * ({Nprop} + {Ndr} * dr)
    return X, Y, Z, K, Mm, N
"""
        namespace = {"_sqrt": math.sqrt}
        exec(compile(src, "<ActuatorModel.actuator_forces>", "exec"), namespace)
        return namespace["actuator_forces"]

    def actuator_forces(self, u, v, w, p, q, r, dr, ds, db, dbp, dbs, n_rad):
        """(X, Y, Z, K, M, N) of the actuators at relative velocities (u v w p q r), fins in
        rad, n in rad/s; the propeller in product form (finite at u = 0, docs/model.md)."""
        uu = u * u
        cd0r2, c_ct, inv_k1 = self._prop
        an = PROP_ADVANCE * n_rad
        aan = an * abs(an)
        uprop = cd0r2 * (aan - u * abs(u))              # r2 u^2 X_prop
        qarg = c_ct * aan + uu
        sq = math.sqrt(qarg) if qarg > 0.0 else 0.0
        sgn_n = 1.0 if n_rad > 0.0 else (-1.0 if n_rad < 0.0 else 0.0)
        eu = -u + sgn_n * (sq - abs(u)) * inv_k1       # eps * u
        euu = eu * u                                    # eps * u^2
        bsum = dbp + dbs
        (Xrdr, Xqds, Xqdb2, Xvdr, Xwds, Xwdb2, Xdsds, Xdbdb2, Xdrdr,
         Xqdsn, Xwdsn, Xdsdsn) = self._fx
        X = (Xrdr * u * r * dr + (Xqds * ds + Xqdb2 * bsum) * u * q
             + Xvdr * u * v * dr + (Xwds * ds + Xwdb2 * bsum) * u * w
             + (Xdsds * ds * ds + Xdbdb2 * db * db + Xdrdr * dr * dr) * uu
             + Xqdsn * q * ds * eu + Xwdsn * w * ds * eu + Xdsdsn * ds * ds * euu
             + uprop)
        Y = self._fy * uu * dr
        Zds, Zdb2, Zqn, Zwn, Zdsn = self._fz
        Z = uu * (Zds * ds + Zdb2 * bsum) + Zqn * q * eu + Zwn * w * eu + Zdsn * ds * euu
        Kpn, Kprop, Kdb2 = self._fk
        K = Kpn * p * eu + Kprop * uu * u + Kdb2 * uu * bsum
        Mqn, Mwn, Mdsn, Mds, Mdb2 = self._fm
        Mm = Mqn * q * eu + Mwn * w * eu + Mdsn * ds * euu + uu * (Mds * ds + Mdb2 * bsum)
        Nprop, Ndr = self._fn
        N = uu * (Nprop + Ndr * dr)
        return X, Y, Z, K, Mm, N

    def forces_at_rest(self, u, v, w, p, q, r):
        """``actuator_forces(u, v, w, p, q, r, 0, 0, 0, 0, 0, 0)`` (the allocator's reference
        at zero commands) bit for bit, in fewer operations; None where that is not proven.

        With every command 0, a term with a command factor is a signed zero when its other
        factors are finite (|velocities| < 1e100, coefficients < 1e50); adding a signed zero
        to a non-zero float is exact, so a left-to-right sum of such terms and others equals
        the sum of the others whenever that sum is non-zero (signed zeros are the only
        difference otherwise: then None, and the caller evaluates the full expression).
        eps u = -u + 0 (sq - |u|) / (k1 - 1) is then exactly -u for u != 0. Y, K and N keep
        their every operation (the signs of their zeros matter)."""
        if not (u != 0.0 and -1e100 < u < 1e100 and -1e100 < v < 1e100 and -1e100 < w < 1e100
                and -1e100 < p < 1e100 and -1e100 < q < 1e100 and -1e100 < r < 1e100
                and self._rest_ok):
            return None
        uu = u * u
        X = self._prop[0] * (0.0 - u * abs(u))           # uprop, the only non-zero term
        eu = -u
        _, _, Zqn, Zwn, _ = self._fz
        Z = Zqn * q * eu + Zwn * w * eu
        Mqn, Mwn, _, _, _ = self._fm
        Mm = Mqn * q * eu + Mwn * w * eu
        if X == 0.0 or Z == 0.0 or Mm == 0.0:
            return None
        Kpn, Kprop, Kdb2 = self._fk
        Nprop, Ndr = self._fn
        return (X, self._fy * uu * 0.0, Z, Kpn * p * eu + Kprop * uu * u + Kdb2 * uu * 0.0, Mm,
                uu * (Nprop + Ndr * 0.0))
