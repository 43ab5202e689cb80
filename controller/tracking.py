"""The tracking controller: reference + law + RBF network + allocation, one step at a time.

:class:`TrackingController` is what the controller FMU adapts to FMI and what the MAVLink
bridge and the in-process loops call. Its rhythm is ``step(t, dt, eta, nu)``: read the
state at t, compute and hold the command over [t, t + dt], adapt W_hat over that step.

Wrench (paper eq. 21 as corrected in DESIGN §5), for the sliding-mode laws:
    tau = C(nu) nu + D nu + g(eta) + M J^-1 (eta_d_ddot - J_dot nu + Lambda^-1 v) - tau_d_hat
with v the law's weighted acceleration command. The network input is
z = [nu / nu_scale, tanh(e)] (12, normalized): body velocity and the saturated weighted
error, so that tau_d_hat can follow velocity-dependent model error and the current.
"""
from __future__ import annotations

import math

import numpy as np

from .allocation import Allocator
from .laws import Ftsmc, LqrBaseline, Ptnsmc
from .laws.switching import SWITCHING
from .observers import OBSERVERS, StateObserver
from .params import Param, ParamSet, ParameterError, vector_params
from .rbf import RbfNetwork
from .trajectory import TRAJECTORY_TYPES, make_trajectory
from .vehicle.kinematics import jacobian, jacobian_inverse, jacobian_terms, rotation_zyx, wrap_errors
from .vehicle.nominal import NominalModel
from .vehicle.sensors import SENSORS

#: Normalization of the body velocity in the network input.
NU_SCALE = np.array([2.0, 1.0, 1.0, 0.5, 0.5, 0.5])
# Shared read-only zero outputs (never mutated: outputs are replaced, not edited).
_ZEROS6 = [0.0] * 6
_ZEROS12 = [0.0] * 12
_ZEROS2 = [0.0] * 2
LAWS = ("ptnsmc", "ftsmc", "lqr")

CONTROLLER_PARAMETERS = [
    Param("law", "ptnsmc", "", "Control law", kind="string", choices=LAWS),
    Param("actuation", "wrench", "", "wrench: tau goes to the plant's tau_ext; fins: the "
          "allocated actuator commands drive the plant's fins and propeller",
          kind="string", choices=("wrench", "fins")),
    Param("T_pre", 40.0, "s", "PTNSMC sliding-phase time T (eq. 19)", lo=0.0, lo_open=True),
    Param("T2", 10.0, "s", "PTNSMC reaching-phase time T2; settling bound T2 + T", lo=0.0, lo_open=True),
    Param("a", 0.5, "1", "PTNSMC surface exponent, 0 < a < 1", lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    Param("c", 2.0, "1", "Reaching-law exponent c >= 1", lo=1.0, hi=10.0),
    Param("d", 0.25, "1", "Reaching-law exponent 0 < d <= 1/c", lo=0.0, hi=1.0, lo_open=True),
    Param("k", 0.05, "1", "Switching gain k (weighted units / s^2)", lo=0.0, hi=1e3),
    Param("eps", 1e-3, "1", "Radius of the nonsingular patch of the surface (weighted)",
          lo=0.0, lo_open=True, hi=1.0),
    Param("switching", "sat", "", "Switching function", kind="string", choices=SWITCHING),
    Param("boundary_layer", 0.02, "1", "Boundary-layer width of sat/tanh (weighted)",
          lo=0.0, lo_open=True, hi=10.0),
    *vector_params("Lambda", 6, [0.1, 0.1, 0.1, 1.0, 1.0, 1.0], ["1/m"] * 3 + ["1"] * 3,
                   "Error weighting Lambda (diagonal), e = Lambda (eta - eta_d)",
                   lo=0.0, lo_open=True, hi=1e3),
    Param("coriolis", "physical", "", "Nominal C: C(nu) from M, or the paper's constant C",
          kind="string", choices=("physical", "paper")),
    Param("restoring", "compensate", "", "Compensate the known restoring forces g(eta)",
          kind="string", choices=("compensate", "ignore")),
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
    Param("ft_beta", 10.0, "1", "FTSMC surface gain beta", lo=0.0, lo_open=True),
    Param("ft_gamma", 5.0 / 3.0, "1", "FTSMC exponent p/q, 1 < p/q < 2", lo=1.0, hi=2.0,
          lo_open=True, hi_open=True),
    Param("ft_k1", 0.2, "1/s", "FTSMC linear reaching gain", lo=0.0),
    Param("ft_k2", 0.1, "1", "FTSMC power reaching gain", lo=0.0),
    Param("ft_rho", 0.5, "1", "FTSMC reaching exponent, 0 < rho < 1", lo=0.0, hi=1.0,
          lo_open=True, hi_open=True),
    Param("lqr_q_pos", 1.0, "1", "LQR weight on (weighted) pose errors", lo=0.0, lo_open=True),
    Param("lqr_q_vel", 1.0, "1", "LQR weight on (weighted) velocity errors", lo=0.0),
    Param("lqr_r", 1e-6, "1", "LQR weight on the wrench (N^-2)", lo=0.0, lo_open=True),
    *vector_params("tau_limit", 6, [0.0] * 6, ["N"] * 3 + ["N.m"] * 3,
                   "Wrench saturation |tau_i| <= limit (0 = unbounded)", lo=0.0),
    Param("traj_type", "circle", "", "Reference trajectory", kind="string", choices=TRAJECTORY_TYPES),
    Param("traj_x0", 0.0, "m", "Reference start, north"),
    Param("traj_y0", 0.0, "m", "Reference start, east"),
    Param("traj_z0", 0.0, "m", "Reference start depth"),
    Param("traj_heading0", 0.0, "rad", "Reference start heading"),
    Param("traj_speed", 1.5, "m/s", "Reference speed along the path", lo=0.0, hi=20.0),
    Param("traj_radius", 50.0, "m", "Circle radius (> 0 turns right)", lo=-1e5, hi=1e5),
    Param("traj_depth_change", 10.0, "m", "Depth change along the reference (positive down)"),
    Param("traj_depth_time", 60.0, "s", "Duration of the depth change", lo=0.0, lo_open=True),
    Param("observer", "none", "", "State observer: none (true state, the paper's assumption), "
          "ekf, ukf, ckf, ukf_dist (with a disturbance state)", kind="string", choices=OBSERVERS),
    Param("nn_prior", "none", "", "observer: the disturbance observer's estimate seeds the "
          "network (tau_d_hat = d_hat + W^T h)", kind="string", choices=("none", "observer")),
    Param("obs_q_pos", 1e-4, "1", "Observer process noise, positions (m^2/s)", lo=0.0),
    Param("obs_q_att", 1e-6, "1", "Observer process noise, angles (rad^2/s)", lo=0.0),
    Param("obs_q_vel", 1e-2, "1", "Observer process noise, linear velocities (m^2/s^3)", lo=0.0),
    Param("obs_q_rate", 1e-4, "1", "Observer process noise, body rates (rad^2/s^3)", lo=0.0),
    Param("obs_q_dist", 1e5, "1", "Observer process noise, disturbance state (N^2/s)", lo=0.0),
    Param("obs_p0_pos", 4.0, "1", "Initial covariance, positions (m^2)", lo=0.0, lo_open=True),
    Param("obs_p0_att", 0.01, "1", "Initial covariance, angles (rad^2)", lo=0.0, lo_open=True),
    Param("obs_p0_vel", 1.0, "1", "Initial covariance, linear velocities ((m/s)^2)", lo=0.0, lo_open=True),
    Param("obs_p0_rate", 0.01, "1", "Initial covariance, body rates ((rad/s)^2)", lo=0.0, lo_open=True),
    Param("obs_p0_dist", 1e6, "1", "Initial covariance, disturbance state (N^2)", lo=0.0, lo_open=True),
    Param("obs_rel_accel", 0.5, "1", "Observer: relative uncertainty of the nominal acceleration "
          "M^-1 tau (process noise that grows with the command)", lo=0.0, hi=10.0),
    Param("obs_current", 0, "", "ukf_dist: two more states, a horizontal NED water current through "
          "the nominal damping (1 on, 0 off)", kind="integer", lo=0, hi=1),
    Param("obs_q_current", 1e-6, "1", "Observer process noise, water current ((m/s)^2/s)", lo=0.0),
    Param("obs_p0_current", 1.0, "1", "Initial covariance, water current ((m/s)^2)", lo=0.0, lo_open=True),
    *[p for name, (idx, units, noise, _, what) in SENSORS.items()
      for p in vector_params(f"obs_r_{name}", len(idx), noise, list(units),
                             f"Observer's noise standard deviation of the {what}", lo=0.0, lo_open=True)],
]


class TrackingController:
    """Reference, law, network and allocation for the NPS AUV (DESIGN §5, §7)."""

    def __init__(self, values: dict | None = None):
        self.params = ParamSet(CONTROLLER_PARAMETERS, values)
        self.build()

    # ------------------------------------------------------------------ set-up
    def build(self) -> None:
        """(Re)build every part from the parameters; resets the network and the outputs."""
        p = self.params
        try:
            self.trajectory = make_trajectory(
                p["traj_type"], x0=p["traj_x0"], y0=p["traj_y0"], z0=p["traj_z0"],
                heading0=p["traj_heading0"], speed=p["traj_speed"], radius=p["traj_radius"],
                depth_change=p["traj_depth_change"], depth_time=p["traj_depth_time"])
        except ValueError as exc:
            raise ParameterError("traj_radius", str(exc)) from None
        self.nominal = NominalModel(p["coriolis"], p["restoring"] == "compensate")
        self.Lam = np.array(p.vector("Lambda", 6))
        self._lam_scale = self.Lam[:, None] / self.Lam[None, :] ** 2   # Lambda_i / Lambda_j^2
        self._inv_lam = 1.0 / self.Lam
        self._inv_nu_scale = 1.0 / NU_SCALE
        self._z = np.empty(12)                                           # network input buffer
        law = p["law"]
        try:
            if law == "ptnsmc":
                self.law = Ptnsmc(p["T_pre"], p["T2"], p["a"], p["c"], p["d"], p["k"], p["eps"],
                                  p["switching"], p["boundary_layer"])
            elif law == "ftsmc":
                self.law = Ftsmc(p["ft_beta"], p["ft_gamma"], p["ft_k1"], p["ft_k2"], p["ft_rho"],
                                 p["k"], p["switching"], p["boundary_layer"])
            else:
                self.law = LqrBaseline(self.nominal.M, self.nominal.D,
                                       p["lqr_q_pos"] * self.Lam ** 2,
                                       p["lqr_q_vel"] * self.Lam ** 2, p["lqr_r"])
        except ValueError as exc:
            raise ParameterError(law, f"{law}: {exc}") from None
        self.network = None
        if p["nn"] == "on" and law != "lqr":
            self.network = RbfNetwork(p["nn_centers"], 12, p["nn_width"], p["nn_gamma"],
                                      p["nn_sigma_w"], p["nn_w_max"], p["nn_seed"], p["nn_bias"] == "on")
        self.observer = None
        self._counts = {}
        self._observer_started = False
        if p["observer"] != "none":
            dist = p["observer"] == "ukf_dist"
            current = dist and p["obs_current"] == 1
            q = [p["obs_q_pos"]] * 3 + [p["obs_q_att"]] * 3 + [p["obs_q_vel"]] * 3 + [p["obs_q_rate"]] * 3
            p0 = [p["obs_p0_pos"]] * 3 + [p["obs_p0_att"]] * 3 + [p["obs_p0_vel"]] * 3 + [p["obs_p0_rate"]] * 3
            if dist:
                q += [p["obs_q_dist"]] * 6
                p0 += [p["obs_p0_dist"]] * 6
            if current:
                q += [p["obs_q_current"]] * 2
                p0 += [p["obs_p0_current"]] * 2
            r = {name: p.vector(f"obs_r_{name}", len(idx)) for name, (idx, *_) in SENSORS.items()}
            try:
                self.observer = StateObserver(p["observer"], self.nominal, q, p0, r, np.zeros(len(q)),
                                              current=current, rel_accel=p["obs_rel_accel"])
            except ValueError as exc:
                raise ParameterError("observer", str(exc)) from None
        self.tau_limit = np.array(p.vector("tau_limit", 6))
        self._limited = bool(np.any(self.tau_limit > 0.0))
        self._fins = p["actuation"] == "fins"
        self._nn_prior = p["nn_prior"] == "observer"
        self.allocator = Allocator()
        self.reset_outputs()
        self._dirty = False

    def reset_outputs(self) -> None:
        z6 = [0.0] * 6
        self.t = 0.0
        self.out = {"tau": z6, "commands": z6, "tau_ext": z6, "alloc": z6, "tau_achieved": z6,
                    "tau_d_hat": z6, "eta_ref": list(self.trajectory(0.0)[0]),
                    "s_norm": 0.0, "e_norm": 0.0, "saturated": 0.0, "alloc_residual": 0.0,
                    "fin_authority": 0.0, "W_norm": 0.0, "eta_hat": z6, "nu_hat": z6,
                    "P_diag": [0.0] * 12, "dist_hat": z6, "current_hat": _ZEROS2,
                    "nis": 0.0, "nees": 0.0}
        self.saturation_events = 0

    def set_parameter(self, name: str, value) -> None:
        """Validate and store one parameter; the parts are rebuilt before the next step.

        Constraints between parameters (d <= 1/c, a non-zero radius, ...) are checked by
        :meth:`build`, so that a host may set parameters in any order.
        """
        self.params[name] = value
        self._dirty = True

    @property
    def bound(self) -> float | None:
        """The predefined settling-time bound T2 + T (PTNSMC only)."""
        return getattr(self.law, "bound", None)

    # ------------------------------------------------------------------ errors
    def errors(self, eta, nu, eta_d, deta_d, J=None):
        """Weighted errors e = Lambda (eta - eta_d) (angles wrapped), e_dot = Lambda (J nu - eta_d_dot)."""
        J = jacobian(eta) if J is None else J
        de = wrap_errors(np.asarray(eta, dtype=float) - eta_d)
        return self.Lam * de, self.Lam * (J @ nu - deta_d)

    # ------------------------------------------------------------------ step
    def _observe(self, eta_true, nu_true, sensors: dict):
        """Observer update with the new samples; returns the estimate the law acts on."""
        obs = self.observer
        fresh = {name: values for name, (values, count) in sensors.items()
                 if count != self._counts.get(name, 0)}
        self._counts = {name: count for name, (_, count) in sensors.items()}
        if not self._observer_started:
            # Start from the first fixes that exist (position, depth, attitude), at rest.
            x0 = obs.x.copy()
            if "pos" in fresh:
                x0[0:3] = fresh["pos"]
            if "depth" in fresh:
                x0[2] = fresh["depth"][0]
            if "att" in fresh:
                x0[3:6] = fresh["att"]
            obs.set_x(x0)
            self._observer_started = True
        obs.update(fresh)
        return obs.eta.copy(), obs.nu.copy()

    def step(self, t: float, dt: float, eta, nu, sensors: dict | None = None) -> dict:
        """Compute the command for [t, t + dt] from the state at t; adapt W_hat over the step.

        With an observer, ``sensors`` maps sensor names to ``(values, sample_count)`` and
        the law acts on the estimate; ``eta``/``nu`` (the true state, when known) are then
        used only for the NEES diagnostic.
        """
        if self._dirty:
            self.build()
        eta = np.asarray(eta, dtype=float)
        nu = np.asarray(nu, dtype=float)
        if not math.isfinite(float(eta.sum() + nu.sum())):  # NaN and inf both propagate
            raise ParameterError("eta/nu", "controller inputs eta and nu must be finite")
        eta_true, nu_true = eta, nu
        if self.observer is not None:
            eta, nu = self._observe(eta_true, nu_true, sensors or {})
        eta_d, deta_d, ddeta_d = self.trajectory(t)
        nom = self.nominal
        tau_d_hat = np.zeros(6)
        if isinstance(self.law, LqrBaseline):
            tau, e, s = self._lqr(eta, nu, eta_d, deta_d, ddeta_d)
        else:
            J, Jinv, Jdnu = jacobian_terms(eta, nu)
            e, edot = self.errors(eta, nu, eta_d, deta_d, J)
            v, s = self.law.command(e, edot)
            acc = ddeta_d - Jdnu + v * self._inv_lam
            if self.network is not None:
                z = self._z
                np.multiply(nu, self._inv_nu_scale, out=z[:6])
                np.tanh(e, out=z[6:])
                h = self.network.features(z)
                tau_d_hat = self.network.output(h)
            if self.observer is not None and self._nn_prior:
                tau_d_hat = tau_d_hat + self.observer.disturbance
            tau = nom.bias(eta, nu) + nom.M @ (Jinv @ acc) - tau_d_hat
        demand = tau
        if self._limited:
            tau = np.where(self.tau_limit > 0.0, np.clip(tau, -self.tau_limit, self.tau_limit), tau)
        ui, achieved, residual, authority = self.allocator.allocate(tau, nu[0], nu)
        fins = self._fins
        # Axes whose demand the actuators do not deliver (clipped wrench, or fins that
        # saturate or have no authority on that axis). An unlimited wrench delivers all.
        short = None
        if fins or self._limited:
            short = np.abs(demand - (achieved if fins else tau)) > 0.05 * np.abs(demand) + 1.0
            if not short.any():
                short = None
        # Saturation proper: the clipped wrench, or (fins) an actuator at its limit.
        saturated = 1.0 if (self._limited and np.any(tau != demand)) or (
            fins and self.allocator.at_limit(ui)) else 0.0
        if saturated and self.out["saturated"] == 0.0:
            self.saturation_events += 1
        if self.network is not None and not isinstance(self.law, LqrBaseline):
            # W_hat_dot = Gamma (h s^T Lambda J M^-1 Gamma_o - sigma_w W_hat) with
            # Gamma_o = M Lambda^-2 M, i.e. A = Lambda J Lambda^-2 M (rbf.py, DESIGN §5).
            # Anti-windup: no learning on an axis the actuators cannot deliver (its error is
            # then not a model error the network could remove).
            A = (self._lam_scale * J) @ nom.M
            if short is not None:
                A = A * ~short
            # A M^-1 J^T Lambda = blockdiag(I, T T^T) for block-uniform Lambda, and
            # T T^T = [[sec^2, 0, tan sec], [0, 1, 0], [tan sec, 0, sec^2]] (theta only):
            # its largest eigenvalue 1 / (1 - |sin theta|) sets the network's loop gain.
            loop_gain = 1.0 / (1.0 - abs(math.sin(float(eta[4]))))
            self.network.update(h, s, A, dt, loop_gain)
        zero = _ZEROS6
        self.t = t
        out_eta, out_nu = eta.tolist(), nu.tolist()
        self.out = {
            "tau": tau.tolist(), "alloc": ui.tolist(), "tau_achieved": achieved.tolist(),
            "commands": ui.tolist() if fins else zero, "tau_ext": zero if fins else tau.tolist(),
            "tau_d_hat": tau_d_hat.tolist(), "eta_ref": eta_d.tolist(),
            "s_norm": math.sqrt(float(s @ s)), "e_norm": math.sqrt(float(e @ e)),
            "saturated": saturated, "alloc_residual": math.sqrt(float(residual @ residual)),
            "fin_authority": 1.0 if authority else 0.0,
            "W_norm": self.network.weight_norm if self.network is not None else 0.0,
        }
        obs = self.observer
        if obs is not None:
            # The prior for t + dt: the nominal model driven by the wrench held over the step
            # (DESIGN §6). Not tau + tau_d_hat: the estimate would then be blind to what the
            # network does to the vehicle, and the network, learning from that estimate,
            # would wind up without bound.
            obs.predict(tau, dt)
            self.out.update(eta_hat=obs.eta.tolist(), nu_hat=obs.nu.tolist(),
                            P_diag=np.diag(obs.P)[:12].tolist(), dist_hat=obs.disturbance.tolist(),
                            current_hat=obs.current.tolist(),
                            nis=obs.nis if math.isfinite(obs.nis) else 0.0,
                            nees=obs.nees(eta_true, nu_true))
        else:
            out = self.out
            out["eta_hat"], out["nu_hat"] = out_eta, out_nu
            out["P_diag"], out["dist_hat"], out["nis"], out["nees"] = _ZEROS12, _ZEROS6, 0.0, 0.0
            out["current_hat"] = _ZEROS2
        return self.out

    def _lqr(self, eta, nu, eta_d, deta_d, ddeta_d):
        nom = self.nominal
        R = rotation_zyx(eta[3], eta[4], eta[5])
        de = wrap_errors(eta - eta_d)
        x_err = np.concatenate([R.T @ de[:3], de[3:]])
        Jinv = jacobian_inverse(eta)
        nu_d = Jinv @ deta_d
        _, _, Jdnu_d = jacobian_terms(eta, nu_d)
        nu_d_dot = Jinv @ (ddeta_d - Jdnu_d)
        tau = nom.M @ nu_d_dot + nom.D @ nu_d + nom.g(eta) + self.law.feedback(
            np.concatenate([x_err, nu - nu_d]))
        e = self.Lam * de
        s = self.Lam * (jacobian(eta) @ nu - deta_d)
        return tau, e, s

    # ------------------------------------------------------------------ state
    def get_state(self) -> dict:
        return {"t": self.t, "params": self.params.as_dict(), "out": {k: (list(v) if isinstance(v, list) else v)
                                                                     for k, v in self.out.items()},
                "W": self.network.W.tolist() if self.network is not None else None,
                "saturation_events": self.saturation_events,
                "observer": self.observer.get_state() if self.observer is not None else None,
                "counts": dict(self._counts), "observer_started": self._observer_started}

    def set_state(self, state: dict) -> None:
        self.params.update(state["params"])
        self.build()
        self.t = float(state["t"])
        self.out = {k: (list(v) if isinstance(v, list) else v) for k, v in state["out"].items()}
        if self.network is not None and state["W"] is not None:
            self.network.W = np.array(state["W"], dtype=float)
        self.saturation_events = int(state["saturation_events"])
        if self.observer is not None and state["observer"] is not None:
            self.observer.set_state(state["observer"])
        self._counts = {k: int(v) for k, v in state["counts"].items()}
        self._observer_started = bool(state["observer_started"])
