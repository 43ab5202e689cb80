"""The tracking controller: reference + law + RBF network + allocation, one step at a time.

:class:`TrackingController` is what the controller FMU adapts to FMI and what the MAVLink
bridge and the in-process loops call. Its rhythm is ``step(t, dt, eta, nu)``: read the
state at t, compute and hold the command over [t, t + dt], adapt W_hat over that step.
``step`` reads as the sequence of its jobs: inputs -> estimate -> law -> saturate ->
allocate -> adapt -> publish -> predict.

Wrench (paper eq. 21 as corrected in DESIGN §5), for the sliding-mode laws:
    tau = C(nu) nu + D nu + g(eta) + M J^-1 (eta_d_ddot - J_dot nu + Lambda^-1 v) - tau_d_hat
with v the law's weighted acceleration command. The network input is
z = [nu / nu_scale, tanh(e)] (12, normalized): body velocity and the saturated weighted
error, so that tau_d_hat can follow velocity-dependent model error and the current.

Any finite state gives a finite command (issue: no state may blow up the controller): the
Euler kinematics are guarded at ``pitch_guard`` (kinematics.guarded_pitch), the law's
exponentials are clamped (laws/ptnsmc.EXP_CEIL), and states beyond physical ceilings
(STATE_CEILINGS) enter the law at the ceiling, direction kept.
"""
from __future__ import annotations

import math

import numpy as np

from .allocation import Allocator, OtterAllocator
from .bounds import honest_bound
from .estimate_bound import ESTIMATE_PARAMETERS, estimate_basis, perturbation_premise, true_state_verdict
from .envelope import (ENVELOPE_PARAMETERS, any_roll_bound, any_roll_check, envelope_reason,
                       predict_envelope)
from .feasibility import FEASIBILITY_PARAMETERS, FastCheck
from .guidance import GUIDANCE_PARAMETERS, LosGuidance, actuated_axes, error_mask
from .laws import Ftsmc, LqrBaseline, Ptnsmc
from .laws.ftsmc import FTSMC_PARAMETERS
from .laws.linear import LQR_PARAMETERS
from .laws.ptnsmc import PTNSMC_PARAMETERS, DemandCaps
from .laws.switching import SWITCHING_PARAMETERS
from .observers import OBSERVERS, PtObserver, StateObserver, ptobs_parameters
from .params import Param, ParamSet, ParameterError, vector_params
from .rbf import NETWORK_PARAMETERS, RbfNetwork
from .trajectory import TRAJECTORY_PARAMETERS, trajectory_from_params
from .trigger import TRIGGER_PARAMETERS, EventTrigger
from .units import ETA_UNITS, NU_UNITS, WRENCH_UNITS
from .mission import MISSION_PARAMETERS, MissionError
from .mission_plan import MISSION_MONITOR_PARAMETERS, MISSION_OUTPUTS, MissionSupervisor
from .vehicle.kinematics import (PITCH_GUARD, euler_floats, jacobian, jacobian_inverse,
                                 jacobian_terms, rotation_zyx, wrap_error_list, wrap_errors)
from .vehicle.nominal import NominalModel, vehicle_names
from .vehicle.npsauv import INPUT_LIMITS
from .vehicle.sensors import SENSORS

#: Normalization of the body velocity in the network input.
NU_SCALE = np.array([2.0, 1.0, 1.0, 0.5, 0.5, 0.5])
#: Physical ceilings of the state the law acts on: |linear velocity| (m/s), |body rate|
#: (rad/s), weighted error norm. Beyond them the law sees the ceiling (direction kept).
STATE_CEILINGS = {"speed": 1e3, "rate": 1e3, "error": 1e9}
# Shared read-only zero outputs (never mutated: outputs are replaced, not edited).
_ZEROS6 = [0.0] * 6
_ZEROS2 = [0.0] * 2
_TWO_PI = 2.0 * math.pi
LAWS = ("ptnsmc", "ftsmc", "lqr")

TRACKING_PARAMETERS = [
    Param("law", "ptnsmc", "", "Control law", kind="string", choices=LAWS),
    Param("vehicle", "npsauv", "", "Nominal model of the vehicle (M, D, g; controller/vehicle/"
          "nominal_models): the NPS AUV II (the paper's), a BlueROV2-class ROV, a small boat",
          kind="string", choices=vehicle_names()),
    Param("actuation", "wrench", "", "wrench: tau goes to the plant's tau_ext; fins: the "
          "allocated actuator commands drive the plant's fins and propeller; thrusters: the "
          "Otter's differential-thrust allocation drives its propellers (n_left, n_right)",
          kind="string", choices=("wrench", "fins", "thrusters")),
    *vector_params("Lambda", 6, [0.1, 0.1, 0.1, 1.0, 1.0, 1.0], ["1/m"] * 3 + ["1"] * 3,
                   "Error weighting Lambda (diagonal), e = Lambda (eta - eta_d)",
                   lo=0.0, lo_open=True, hi=1e3),
    Param("coriolis", "physical", "", "Nominal C: C(nu) from M, or the paper's constant C",
          kind="string", choices=("physical", "paper")),
    Param("damping", "scheduled", "", "Nominal damping the law compensates: linear = the "
          "constant D; scheduled = the rows the vehicle file marks scaled by clip(u / u0, 0, 1) "
          "(NPS AUV: D_22..D_66, u0 = 1 m/s; other vehicles: no schedule, the same as linear)",
          kind="string", choices=("scheduled", "linear")),
    Param("restoring", "compensate", "", "Restoring forces in the law's wrench: compensate = "
          "g(eta), the paper's; reference = g at the reference attitude (phi_d, theta_d): a "
          "nominal model with another metacentric height then cannot push with the roll ("
          "docs/bridge.md, limits; no bound is certified with it); ignore = none",
          kind="string", choices=("compensate", "reference", "ignore")),
    Param("pitch_guard", PITCH_GUARD, "rad", "Beyond this pitch the law's Euler kinematics "
          "(T_zyx, J_dot) are evaluated at the guard, so the command stays finite at +-90 deg",
          lo=0.1, hi=1.5),
    *vector_params("tau_limit", 6, [0.0] * 6, ["N"] * 3 + ["N.m"] * 3,
                   "Wrench saturation |tau_i| <= limit (0 = unbounded)", lo=0.0),
    Param("report_allocation", "on", "", "wrench actuation: also allocate the wrench to the "
          "fins for the alloc_* and tau_achieved outputs (off: those stay 0; fins always allocate)",
          kind="string", choices=("on", "off")),
    Param("safety_accel", 50.0, "1", "Safety ceiling of every law's wrench per axis: |tau_i| <= "
          "safety_accel (M_ii + D_ii x 1 s) (50 m/s2 or rad/s2 of the nominal mass, or 50 m/s of its "
          "damping); far above any design's demand, it only keeps a lost vehicle's commands "
          "integrable (0 = none)", lo=0.0),
]

OBSERVER_PARAMETERS = [
    Param("observer", "none", "", "State observer: none (true state, the paper's assumption), "
          "ekf, ukf, ckf, ukf_dist (with a disturbance state), ptobs (predefined-time, "
          "docs/observers.md)", kind="string", choices=OBSERVERS),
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
    *ptobs_parameters(), *ESTIMATE_PARAMETERS,
]

#: Every parameter of the controller, each part's own table (one FMU variable each).
CONTROLLER_PARAMETERS = [
    *TRACKING_PARAMETERS, *GUIDANCE_PARAMETERS, *PTNSMC_PARAMETERS, *SWITCHING_PARAMETERS,
    *FEASIBILITY_PARAMETERS, *ENVELOPE_PARAMETERS, *TRIGGER_PARAMETERS,
    *NETWORK_PARAMETERS, *FTSMC_PARAMETERS, *LQR_PARAMETERS, *TRAJECTORY_PARAMETERS,
    *OBSERVER_PARAMETERS, *MISSION_PARAMETERS, *MISSION_MONITOR_PARAMETERS,
]

_ACTUATOR_UNITS = ("rad",) * 5 + ("rpm",)

#: Every output of the controller, in the FMU's declaration order: (key in ``out``, size,
#: unit (one per element), description). Vectors become ``key[1..n]`` FMI variables.
OUTPUTS = (
    ("tau", 6, WRENCH_UNITS, "Control wrench of the law (eq. 21), after tau_limit: the wrench applied"),
    ("commands", 6, _ACTUATOR_UNITS, "Actuator command (allocated; 0 unless actuation = fins)"),
    ("tau_ext", 6, WRENCH_UNITS, "Wrench command for the plant (= tau when actuation = wrench, else 0)"),
    ("alloc", 6, _ACTUATOR_UNITS, "Allocation of tau to the actuators (always computed, for reporting)"),
    ("tau_achieved", 6, WRENCH_UNITS, "Wrench the allocated actuators produce"),
    ("tau_d_hat", 6, WRENCH_UNITS, "RBF estimate of the lumped disturbance"),
    ("eta_ref", 6, ETA_UNITS, "Reference eta_d(t)"),
    ("s_norm", 1, ("1",), "Norm of the sliding variable s (weighted units)"),
    ("e_norm", 1, ("1",), "Norm of the weighted tracking error e = Lambda (eta - eta_d)"),
    ("saturated", 1, ("1",), "1 while the wrench is clipped at tau_limit (or a fin at its limit)"),
    ("alloc_residual", 1, ("1",), "Norm of tau - tau_achieved (mixed N and N m)"),
    ("fin_authority", 1, ("1",), "1 when the fins have authority (|u| >= u_min)"),
    ("W_norm", 1, ("1",), "Frobenius norm of the network weights W_hat"),
    ("eta_hat", 6, ETA_UNITS, "Estimated eta the law acts on (= eta when observer = none)"),
    ("nu_hat", 6, NU_UNITS, "Estimated nu the law acts on (= nu when observer = none)"),
    ("P_diag", 12, ("1",) * 12, "Observer covariance diagonal, state [eta, nu] (SI units squared)"),
    ("dist_hat", 6, WRENCH_UNITS, "Disturbance-observer estimate: the generalized force the nominal "
     "model misses, d_hat + D nu_c_hat (ukf_dist)"),
    ("current_hat", 2, ("m/s", "m/s"), "Estimated water current, north and east (ukf_dist, obs_current = 1)"),
    ("nis", 1, ("1",), "Normalized innovation squared of the last measurement update"),
    ("nees", 1, ("1",), "NEES of the estimate against the eta/nu inputs (diagnostic when they are true)"),
    ("tau_demand", 6, WRENCH_UNITS, "Wrench the law demands before tau_limit (per-axis saturation "
     "is |tau_demand| > tau_limit)"),
    ("capped", 1, ("1",), "1 while a demand cap of the demand-bounded law binds (PTNSMC)"),
    ("bound_s", 1, ("s",), "Honest settling-time bound T2 / lambda + T of this run (PTNSMC; "
     "0 for the baselines); with an observer T_o + T2 / lambda + T, on the true error"),
    ("bound_guaranteed", 1, ("1",), "1 if the feasibility check certified, at the first step, that "
     "this start settles within bound_s (PTNSMC); with an observer: the TRUE error, into the band "
     "widened by estimate_band"),
    ("estimate_band", 1, ("1",), "Observer: ultimate bound of the weighted pose estimation error "
     "||Lambda (eta_hat - eta)|| after T_o, by which the true error's band widens (0 without)"),
    ("T_used", 1, ("s",), "Sliding-phase time T in use (T_pre, or the smallest feasible T when "
     "T_mode = auto)"),
    ("T2_used", 1, ("s",), "Reaching-phase time T2 in use (T2, or the smallest feasible T2 when "
     "T_mode = auto found no T feasible with T2)"),
    ("cross_track", 1, ("m",), "Cross-track error of the LOS guidance (guidance = los; else 0)"),
    ("tau_computed", 6, WRENCH_UNITS, "Wrench the law computed this step (tau and the commands "
     "carry the last transmitted one when a trigger is set)"),
    ("event", 1, ("1",), "1 in a step that transmitted a new command (always 1 with trigger = none)"),
    ("events", 1, ("1",), "Commands transmitted so far"),
    # The mission's (controller/mission_plan.py): in ``out`` only with mission_legs > 0.
    *MISSION_OUTPUTS,
    ("n_left", 1, ("rad/s",), "Otter: port propeller shaft speed command (actuation = thrusters; else 0)"),
    ("n_right", 1, ("rad/s",), "Otter: starboard propeller shaft speed command (actuation = thrusters; "
     "else 0)"),
)

#: Outputs that ``TrackingController.out`` holds only where they apply (the Otter's propeller
#: commands: actuation = thrusters); a host reads them as 0 otherwise (the FMU does).
OPTIONAL_OUTPUTS = ("n_left", "n_right")

#: The mission's outputs are in ``out`` only with mission_legs > 0 (a host reads 0 otherwise).
MISSION_OUTPUT_KEYS = tuple(key for key, *_ in MISSION_OUTPUTS)


def _recombine_dicts(root, depth: int = 2) -> None:
    """Rebuild the attribute dicts of ``root`` and of the objects it holds (``depth`` levels) in
    place: the same attributes and values, the same dict objects.

    Why (issue 20): ``copy.deepcopy`` reads each object's ``__dict__``, and on CPython 3.11 that
    turns an instance's inline attribute values into a split dict for good, which the
    interpreter's specialized attribute look-ups cannot read: every later ``self.x`` of the
    live controller then takes the generic look-up (+22 000 instructions a step, +7.7 %,
    after the attitude envelope's prediction deep-copies the controller at the first step).
    Rebuilt (cleared and refilled), each dict is a combined one, which they read again
    (+5 600 instructions a step left, measured). Nothing is changed but the dicts' layout."""
    seen, level = set(), [root]
    for _ in range(depth + 1):
        nxt = []
        for obj in level:
            if id(obj) in seen or isinstance(obj, type):
                continue
            seen.add(id(obj))
            d = getattr(obj, "__dict__", None)
            if type(d) is not dict:
                continue
            items = list(d.items())
            d.clear()
            d.update(items)
            nxt.extend(v for _, v in items)
        level = nxt


def output_names() -> list:
    """FMI names of every output element, in OUTPUTS order."""
    return [key if n == 1 else f"{key}[{i + 1}]" for key, n, _, _ in OUTPUTS for i in range(n)]


class _LawStep:
    """What the law computed at one step, for the jobs after it (saturate, adapt, publish)."""

    __slots__ = ("demand", "e", "s", "J", "h", "tau_d_hat", "s_norm", "e_norm", "hh")

    def __init__(self, demand, e, s, J, h, tau_d_hat, s_norm, e_norm, hh=0.0):
        # Lists of floats; J is kinematics.euler_terms' K (None for the LQR).
        self.demand, self.e, self.s, self.J, self.h, self.tau_d_hat = demand, e, s, J, h, tau_d_hat
        self.s_norm, self.e_norm, self.hh = s_norm, e_norm, hh


class _Pending:
    """An evaluation that :meth:`TrackingController.advance` commits."""

    __slots__ = ("t", "cmd", "eta", "short", "tau", "sent", "event", "saturated", "undo")

    def __init__(self, t, cmd, eta, short, tau, sent, event, saturated):
        self.t, self.cmd, self.eta, self.short, self.tau = t, cmd, eta, short, tau
        self.sent, self.event, self.saturated, self.undo = sent, event, saturated, None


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
            self.trajectory = trajectory_from_params(p)
        except ValueError as exc:
            raise ParameterError("traj_radius", str(exc)) from None
        try:
            self.nominal = NominalModel.from_params(p)
        except ValueError as exc:
            raise ParameterError("vehicle", str(exc)) from None
        spec = self.nominal.spec
        if p["actuation"] == "fins" and not spec.get("fins"):
            raise ParameterError("actuation", f"actuation = fins needs the NPS AUV's fins; vehicle "
                                 f"{p['vehicle']!r} takes the wrench (actuation = wrench)")
        if p["actuation"] == "thrusters" and spec.get("thrusters") != "otter":
            raise ParameterError("actuation", f"actuation = thrusters needs the Otter's propellers; "
                                 f"vehicle {p['vehicle']!r} has none (vehicle = otter)")
        self.Lam = np.array(p.vector("Lambda", 6))
        self._inv_lam = 1.0 / self.Lam
        self._inv_nu_scale = 1.0 / NU_SCALE
        # The same constants as floats: the step's 6-vectors are Python floats (issue 20).
        self._lam_list = self.Lam.tolist()
        self._lam2_list = (self.Lam ** 2).tolist()
        self._inv_lam_list = self._inv_lam.tolist()
        self._inv_nu_scale_list = self._inv_nu_scale.tolist()
        self._guard = p["pitch_guard"]
        self._restoring_ref = p["restoring"] == "reference"
        self.law = self._build_law(p)
        self.network = None
        if p["nn"] == "on" and p["law"] != "lqr":
            self.network = RbfNetwork(p["nn_centers"], 12, p["nn_width"], p["nn_gamma"],
                                      p["nn_sigma_w"], p["nn_w_max"], p["nn_seed"], p["nn_bias"] == "on")
        self._s_norm = p["nn_s_norm"]
        self._s_norm2 = self._s_norm * self._s_norm
        self.observer = self._build_observer(p)
        self._counts = {}
        self._observer_started = False
        self.tau_limit = np.array(p.vector("tau_limit", 6))
        self._limited = bool(np.any(self.tau_limit > 0.0))
        self._tau_limit_list = self.tau_limit.tolist()
        # M_ii (1 s^-2) + D_ii (1 s^-1): a damping-dominated axis (the boat's yaw rate loop)
        # needs its damping term's room too.
        ceiling = p["safety_accel"] * (np.abs(np.diag(self.nominal.M)) + np.abs(np.diag(self.nominal.D)))
        self._ceiling = ceiling if p["safety_accel"] > 0.0 else None
        self._ceiling_list = None if self._ceiling is None else self._ceiling.tolist()
        self._fins = p["actuation"] == "fins"
        self._thrusters = p["actuation"] == "thrusters"
        # The allocated commands drive the plant (fins or propellers), not the wrench.
        self._drives = self._fins or self._thrusters
        self._allocate = self._drives or p["report_allocation"] == "on"
        self._nn_prior = p["nn_prior"] == "observer"
        self._los = (LosGuidance(p["los_lookahead"], p["los_integral"], p["los_depth_lookahead"])
                     if p["guidance"] != "none" else None)
        self._follow = p["guidance"] == "los_path"
        self._speed = p["traj_speed"]
        # An axis is actuated if both the parameter and the vehicle file say so.
        actuated = actuated_axes(p, spec)
        self._passive = None if actuated.all() else ~actuated
        self._passive_idx = None if self._passive is None else np.flatnonzero(self._passive).tolist()
        mask = error_mask(actuated)
        self._emask = None if np.all(mask == 1.0) else mask
        self._emask_list = None if self._emask is None else self._emask.tolist()
        # What e_norm measures: the law's mask, but the depth error counts when the vertical
        # LOS steers it out through the pitch (guidance.py), as x, y always do.
        mmask = mask.copy()
        if self._los is not None and p["los_depth_lookahead"] > 0.0:
            mmask[2] = 1.0
        self._mmask = None if np.all(mmask == 1.0) else mmask
        self._mmask_list = None if self._mmask is None else self._mmask.tolist()
        self.allocator = OtterAllocator() if spec.get("thrusters") == "otter" else Allocator()
        self._check = FastCheck.from_params(p, self.nominal) if isinstance(self.law, Ptnsmc) else None
        # The attitude envelope over the run (envelope.py): PTNSMC, where roll or pitch is
        # actuated (a surface vessel's are passive: the nominal model keeps them level).
        self._envelope_on = (self._check is not None and p["envelope_check"] == "on"
                             and (self._passive is None or not self._passive[3:5].all()))
        if self._envelope_on:                     # lambda over every roll angle
            any_roll_check(self._check, p, self.nominal)
        self.mission = self._build_mission(p)
        scale = np.array(p.vector("et_scale", 6))
        if self._fins:
            scale = np.array(INPUT_LIMITS)            # the wear is on the actuators
        else:
            scale = np.where(scale > 0.0, scale, np.abs(np.diag(self.nominal.M)))
        self.trigger = EventTrigger(p["trigger"], p["et_delta"], p["et_m"], p["et_threshold"],
                                    p["et_period"], scale)
        self._triggered = p["trigger"] != "none"
        self._lqr_law = isinstance(self.law, LqrBaseline)
        # Whether _undelivered / _saturation can report anything (else None and 0.0).
        self._may_short = self._drives or self._limited or self._passive is not None
        self.reset_outputs()
        self._dirty = False

    def _build_law(self, p):
        law = p["law"]
        try:
            if law == "ptnsmc":
                caps = DemandCaps.from_params(p, self.Lam) if p["demand_bounding"] == "on" else None
                return Ptnsmc(p["T_pre"], p["T2"], p["a"], p["c"], p["d"], p["k"], p["eps"],
                              p["switching"], p["boundary_layer"], caps)
            if law == "ftsmc":
                return Ftsmc(p["ft_beta"], p["ft_gamma"], p["ft_k1"], p["ft_k2"], p["ft_rho"],
                             p["k"], p["switching"], p["boundary_layer"])
            return LqrBaseline(self.nominal.M, self.nominal.D, p["lqr_q_pos"] * self.Lam ** 2,
                               p["lqr_q_vel"] * self.Lam ** 2, p["lqr_r"])
        except ValueError as exc:
            raise ParameterError(law, f"{law}: {exc}") from None

    def _build_mission(self, p):
        """The mission the parameters describe (mission_legs > 0; controller/mission_plan.py)."""
        if p["mission_legs"] == 0:
            return None
        if not isinstance(self.law, Ptnsmc) or self._los is not None:
            raise ParameterError("mission_legs", "a mission is flown by PTNSMC without LOS "
                                 "guidance (law = ptnsmc, guidance = none)")
        try:
            return MissionSupervisor.from_params(p, self)
        except MissionError as exc:
            raise ParameterError("mission_legs", str(exc)) from None

    def _build_observer(self, p):
        if p["observer"] == "none":
            return None
        if p["observer"] == "ptobs":           # the predefined-time observer (observers.py)
            r = {name: p.vector(f"obs_r_{name}", len(idx)) for name, (idx, *_) in SENSORS.items()}
            try:
                return PtObserver.from_params(p, self.nominal, r)
            except ValueError as exc:
                raise ParameterError("observer", str(exc)) from None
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
            return StateObserver(p["observer"], self.nominal, q, p0, r, np.zeros(len(q)),
                                 current=current, rel_accel=p["obs_rel_accel"])
        except ValueError as exc:
            raise ParameterError("observer", str(exc)) from None

    def reset_outputs(self) -> None:
        z6 = [0.0] * 6
        self.t = 0.0
        self._started = False
        law = self.law
        self.out = {"tau": z6, "commands": z6, "tau_ext": z6, "alloc": z6, "tau_achieved": z6,
                    "tau_d_hat": z6, "eta_ref": list(self.trajectory(0.0)[0]),
                    "s_norm": 0.0, "e_norm": 0.0, "saturated": 0.0, "alloc_residual": 0.0,
                    "fin_authority": 0.0, "W_norm": 0.0, "eta_hat": z6, "nu_hat": z6,
                    "P_diag": [0.0] * 12, "dist_hat": z6, "current_hat": _ZEROS2,
                    "nis": 0.0, "nees": 0.0, "tau_demand": z6, "capped": 0.0,
                    "bound_s": self._bound_of(law), "bound_guaranteed": 0.0, "estimate_band": 0.0,
                    "T_used": law.T if isinstance(law, Ptnsmc) else 0.0,
                    "T2_used": law.T2 if isinstance(law, Ptnsmc) else 0.0, "cross_track": 0.0}
        if self._thrusters:
            self.out.update(n_left=0.0, n_right=0.0)
        self.saturation_events = 0
        self.feasibility = None
        self.out.update(tau_computed=z6, event=0.0, events=0.0)
        self.trigger.reset()
        self._held = None          # (tau, ui, achieved) last transmitted
        self._pending = None       # the evaluation advance() commits (_Pending)
        self._was_saturated = 0.0  # the committed step's saturation flag
        if self.mission is not None:
            self.mission.reset()
            self.out.update(self.mission.initial_outputs())

    def _bound_of(self, law) -> float:
        if not isinstance(law, Ptnsmc):
            return 0.0
        bound = honest_bound(self.params, law.T, self.nominal, law.T2)["bound_s"]
        return any_roll_bound(self._check, bound, law.T2) if self._envelope_on else bound

    def set_parameter(self, name: str, value) -> None:
        """Validate and store one parameter; the parts are rebuilt before the next step.

        Constraints between parameters (d <= 1/c, a non-zero radius, ...) are checked by
        :meth:`build`, so that a host may set parameters in any order.
        """
        self.params[name] = value
        self._dirty = True

    @property
    def bound(self) -> float | None:
        """The honest settling-time bound T2 / lambda + T of this run (PTNSMC only)."""
        return self.out["bound_s"] if isinstance(self.law, Ptnsmc) else None

    def take_messages(self) -> list:
        """The mission's log lines since the last call (plans, verdicts, re-plans, arrivals)."""
        return self.mission.take_messages() if self.mission is not None else []

    # ------------------------------------------------------------------ errors
    def errors(self, eta, nu, eta_d, deta_d, J=None):
        """Weighted errors e = Lambda (eta - eta_d) (angles wrapped), e_dot = Lambda (J nu - eta_d_dot)."""
        J = jacobian(eta, self._guard) if J is None else J
        de = wrap_errors(np.asarray(eta, dtype=float) - eta_d)
        return self.Lam * de, self.Lam * (J @ nu - deta_d)

    # ------------------------------------------------------------------ step
    def step(self, t: float, dt: float, eta, nu, sensors: dict | None = None) -> dict:
        """Compute the command for [t, t + dt] from the state at t; adapt W_hat over the step.

        ``step`` is :meth:`evaluate` then :meth:`advance` (the in-process loops and the
        library path of the bridge). With an observer, ``sensors`` maps sensor names to
        ``(values, sample_count)`` and the law acts on the estimate; ``eta``/``nu`` (the true
        state, when known) are then used only for the NEES diagnostic.
        """
        self.evaluate(t, eta, nu, sensors)
        self.advance(dt)
        return self.out

    def evaluate(self, t: float, eta, nu, sensors: dict | None = None) -> dict:
        """The outputs at t for these inputs (the command, the estimate, the errors): the
        direct-feedthrough half of a step (docs/fmi.md, timing contract).

        Nothing that outlives the step advances here: calling it again at the same t with
        other inputs replaces the earlier evaluation exactly (the observer's measurement
        update, the integral LOS, the first-step check and the trigger's decision are undone
        first). :meth:`advance` commits the last evaluation.
        """
        if self._dirty:
            self.build()
        if self._pending is not None:
            self.discard()
        undo = self._save_undo()
        try:
            self._pending = self._evaluate(t, eta, nu, sensors)
        except BaseException:
            self._restore_undo(undo)
            raise
        self._pending.undo = undo
        return self.out

    def _evaluate(self, t, eta, nu, sensors) -> "_Pending":
        eta_true, nu_true = self._inputs(eta, nu)
        observer = self.observer
        if observer is None:
            eta, nu = eta_true, nu_true
        else:
            eta, nu = self._observe(eta_true, nu_true, sensors or {})
        ref = self._reference(t, eta, nu)
        if not self._started:
            self._first_step(eta, nu, ref, t)
        if self._lqr_law:
            cmd = self._lqr(eta, nu, *ref)
        else:
            cmd = self._sliding_mode(eta, nu, *ref)
        tau = self._saturate(cmd.demand)
        if self._allocate:
            ui, achieved, residual, authority = self.allocator.allocate_list(tau, nu[0], nu)
        else:
            ui, achieved, residual, authority = _ZEROS6, tau, _ZEROS6, False
        computed = tau
        if self._triggered:
            event = self._transmit(t, tau, ui, achieved)
            tau, ui, achieved = self._held
        else:                                     # _transmit without a trigger
            event = True
            self._held = (tau, ui, achieved)
        if self._may_short:
            short = self._undelivered(cmd.demand, tau, achieved)
            saturated = self._saturation(cmd.demand, tau, ui)
        else:                                     # every axis delivered, nothing clipped
            short, saturated = None, 0.0
        self._publish(t, eta, nu, self._path[0], cmd, tau, ui, achieved, residual, authority,
                      saturated, computed, event)
        if observer is not None:
            self._publish_estimate(eta_true, nu_true)
        if self.mission is not None:
            # The observed residual: a disturbance observer's state, else the mission's own
            # model residual from the applied wrench and the measured motion (mission_plan.py).
            dist = (observer.disturbance if observer is not None and observer.kind in (
                "ukf_dist", "ptobs") else None)
            self.mission.monitor(t, eta, nu, cmd.e_norm, dist, tau)
        return _Pending(t, cmd, eta, short, tau, ui if self._fins else tau, event, saturated)

    def advance(self, dt: float) -> None:
        """Advance over [t, t + dt] with the last :meth:`evaluate`: W_hat adapts, the trigger
        records a transmitted command, the observer predicts to t + dt with the wrench held
        over the step. Transactional: if W_hat or the estimate would become non-finite,
        everything is as before the call and ValueError says why."""
        pend = self._pending
        if pend is None:
            raise RuntimeError("advance() needs an evaluate() first")
        net, obs = self.network, self.observer
        W = net.checkpoint() if net is not None else None   # W is replaced, never edited
        obs_state = obs.get_state() if obs is not None else None
        try:
            if pend.cmd.h is not None:
                norm = self._adapt(pend.cmd, pend.eta, pend.short, dt)
            elif net is not None:
                norm = net.frobenius()
            else:
                norm = 0.0
            if obs is not None:
                self._predict(pend.tau, dt)
            if not math.isfinite(norm):
                raise ValueError("the network's weights became non-finite")
            if obs is not None and not math.isfinite(float(obs.x.sum() + np.trace(obs.P))):
                raise ValueError("the observer's estimate became non-finite")
        except BaseException:
            if W is not None:
                net.rollback(W)
            if obs_state is not None:
                obs.set_state(obs_state)
            raise
        trig = self.trigger
        if pend.event:
            if self._triggered:
                trig.transmit(pend.t, pend.sent)
            else:
                trig.events += 1
        if pend.saturated and not self._was_saturated:
            self.saturation_events += 1
        self._was_saturated = pend.saturated
        self._pending = None

    def discard(self) -> None:
        """Undo the last :meth:`evaluate` that was not advanced (outputs included)."""
        if self._pending is not None:
            undo = self._pending.undo
            self._pending = None
            self._restore_undo(undo)

    def _save_undo(self) -> tuple:
        """What an evaluation changes that must survive only if it is advanced."""
        obs = self.observer
        return (self.t, dict(self.out), self._started, self.law, self.feasibility, self._held,
                None if obs is None else (obs.get_state(), dict(self._counts), self._observer_started),
                None if self._los is None else self._los.get_state(),
                None if self.mission is None else self.mission.snapshot())

    def _restore_undo(self, undo: tuple) -> None:
        self.t, self.out, self._started, self.law, self.feasibility, self._held, obs, los, mission = undo
        if mission is not None:
            self.mission.restore(mission)
        if obs is not None:
            self.observer.set_state(obs[0])
            self._counts, self._observer_started = obs[1], obs[2]
        if los is not None:
            self._los.set_state(los)

    def _transmit(self, t, tau, ui, achieved) -> bool:
        """The trigger's decision on this step's command (controller/trigger.py): a new
        command is transmitted, or the last one is held. The network's anti-windup and the
        observer's prediction then use the held command, the one the vehicle really gets.
        The trigger's memory is committed by :meth:`advance`."""
        if not self._triggered or self.trigger.decide(t, ui if self._fins else tau):
            self._held = (tau, ui, achieved)
            return True
        return False

    def _inputs(self, eta, nu):
        """The state as lists of six floats; NaN/inf rejected (finite but absurd values are
        the law's)."""
        eta = eta.tolist() if isinstance(eta, np.ndarray) else list(map(float, eta))
        nu = nu.tolist() if isinstance(nu, np.ndarray) else list(map(float, nu))
        if len(eta) != 6 or len(nu) != 6:
            raise ParameterError("eta/nu", f"controller inputs eta and nu need 6 values each, "
                                 f"got {len(eta)} and {len(nu)}")
        # One sum sees any NaN or inf; only when it overflows are the elements checked.
        if not math.isfinite(sum(eta) + sum(nu)) and not all(map(math.isfinite, eta + nu)):
            raise ParameterError("eta/nu", "controller inputs eta and nu must be finite")
        return eta, nu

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
        return obs.eta.tolist(), obs.nu.tolist()

    def _reference(self, t, eta, nu):
        """eta_d(t) and its derivatives (lists of floats without guidance; arrays with it); with
        LOS guidance, as an underactuated vehicle tracks it."""
        if self.mission is not None:
            ref = self._path = self.mission.reference(t, eta, nu)
            return ref
        if self._los is None:
            ref = self._path = self.trajectory.lists(t)
            return ref
        ref = self._path = self.trajectory(t)
        R = rotation_zyx(float(eta[3]), float(eta[4]), float(eta[5]))
        if self._follow:
            *ref, self.out["cross_track"] = self._los.follow(eta, R @ nu[:3], float(nu[5]),
                                                             self.trajectory, t, self._speed)
            # The path point the vehicle is measured against is the closest one.
            px, py, heading, _ = self.trajectory.path_point(float(eta[0]), float(eta[1]))
            path = self._path[0].copy()
            path[0], path[1] = px, py
            self._path = (path,) + tuple(self._path[1:])
        else:
            *ref, self.out["cross_track"] = self._los(eta, R @ nu[:3], ref, t)
        # The heading is measured against the LOS heading (a crabbing vehicle holds its path
        # with its heading off the tangent; guidance.py), the position against the path.
        path = self._path[0].copy()
        path[5] = ref[0][5]
        if self._los.lookahead_z > 0.0:          # pitch against the LOS pitch, likewise
            path[4] = ref[0][4]
        self._path = (path,) + tuple(self._path[1:])
        return tuple(np.asarray(x, dtype=float).tolist() for x in ref)

    def _path_error_norm(self, eta) -> float:
        """||e|| against the path itself (cross-track error included), not the LOS-shaped
        reference the law tracks: what settling and RMSE are measured on."""
        return self._weighted_norm(eta, self._path[0], self._mmask_list)

    def error_norm(self, eta) -> float:
        """||e|| of the pose ``eta`` against the reference of the last evaluation, as
        ``e_norm`` measures the pose the law acts on: e = Lambda (eta - eta_d), angles wrapped,
        the law's mask, at most the error ceiling (as the law's); with LOS guidance against the
        path (its closest point to ``eta`` when following a path) with the measuring mask.
        The Monte Carlo applies it to the plant's true pose (settling on the true state, issue
        16); without an observer it is ``e_norm`` (tests/test_sensor_suites.py)."""
        if self._los is None:
            return min(self._weighted_norm(eta, self.out["eta_ref"], self._emask_list),
                       STATE_CEILINGS["error"])
        ref = self._path[0]
        if self._follow:
            ref = list(ref)
            ref[0], ref[1] = self.trajectory.path_point(float(eta[0]), float(eta[1]))[:2]
        return self._weighted_norm(eta, ref, self._mmask_list)

    def _weighted_norm(self, eta, ref, mask) -> float:
        """||Lambda wrap(eta - ref)||, times ``mask`` element-wise when given (floats)."""
        de = wrap_error_list([float(a) - float(b) for a, b in zip(eta, ref)])
        e = [lam * d for lam, d in zip(self._lam_list, de)]
        if mask is not None:
            e = [x * m for x, m in zip(e, mask)]
        return math.hypot(*e)

    def _first_step(self, eta, nu, ref, t: float = 0.0) -> None:
        """At the first step (the master passes no eta0 at initialization): the feasibility
        check of this start, T for T_mode = auto, the bound and whether it is guaranteed;
        with ``envelope_check`` the attitude the run reaches (envelope.py) joins the verdict."""
        self._started = True
        if self._check is None or self.mission is not None:   # a mission plans per leg
            return
        eta_d, deta_d = np.asarray(ref[0], dtype=float), np.asarray(ref[1], dtype=float)
        eta, nu = self._law_state(eta, nu)
        e0, edot0 = self.errors(eta, nu, eta_d, deta_d)
        r0 = math.hypot(*e0.tolist())
        if r0 > STATE_CEILINGS["error"]:
            e0 = e0 * (STATE_CEILINGS["error"] / r0)
        if self._emask is not None:
            e0, edot0 = e0 * self._emask, edot0 * self._emask
        self._check.cross_track = self.out["cross_track"]     # the LOS phase (feasibility.py)
        report = self._check.run(e0, edot0, self.law, self.trajectory)
        if self._restoring_ref and report["feasible"]:
            # g(eta) - g(eta_d) is left to the vehicle's own restoring moment: a disturbance
            # the check does not weigh, so no bound is certified (docs/controller.md).
            report = dict(report, feasible=False, reasons=list(report.get("reasons", [])) + [
                "restoring = reference: the restoring forces' difference from the reference "
                "attitude is not compensated and not weighed by the check"])
        if (report["T_s"], report["T2_s"]) != (self.law.T, self.law.T2):
            self.law = self.law.with_T(report["T_s"], report["T2_s"])
        if self._envelope_on:
            # Roll: the bound over every roll angle. Pitch: the law with the T the check chose,
            # flown on the nominal model at the declared corners (envelope.py); a start refused
            # already needs no second reason, and skips the prediction's cost.
            report = dict(report, bound_s=any_roll_bound(self._check, report["bound_s"], report["T2_s"]))
            if report["feasible"]:
                pred = predict_envelope(self, t, eta, nu, report["bound_s"])
                _recombine_dicts(self)        # the prediction deep-copied the controller
                report["envelope"] = pred
                if pred["max_theta_rad"] > self.params["att_envelope"]:
                    report.update(feasible=False, reasons=list(report.get("reasons", [])) + [
                        envelope_reason(pred, self.params["att_envelope"])])
        if self.observer is not None:
            # The verdict on the TRUE error (estimate_bound.py): the initial box's corners,
            # the observer's time T_o on top of the bound, the band widened by its error.
            basis = estimate_basis(self.params, self.params["observer"],
                                   [k for k, c in self._counts.items() if c], self.Lam)
            premise = ""
            if self.params["observer"] == "ptobs" and report["feasible"]:
                p = self.params
                premise = perturbation_premise(report, self.nominal.M, p["uncertainty_mass"],
                                               p["ptobs_L_lin"], p["ptobs_L_ang"])
            report = true_state_verdict(self._check, self.law, self.trajectory, report, e0, edot0,
                                        jacobian(eta, self._guard), self.Lam, basis, premise)
            if (report["T_s"], report["T2_s"]) != (self.law.T, self.law.T2):
                self.law = self.law.with_T(report["T_s"], report["T2_s"])
            self.out["estimate_band"] = basis["estimate_band"]
        self.feasibility = report
        self.out["T_used"] = self.law.T
        self.out["T2_used"] = self.law.T2
        self.out["bound_s"] = report["bound_s"]
        self.out["bound_guaranteed"] = 1.0 if report["feasible"] else 0.0

    def _law_state(self, eta, nu):
        """eta, nu (lists) as the law sees them: clamped at STATE_CEILINGS (direction kept)."""
        ceil = STATE_CEILINGS
        u, v, w, p, q, r = nu
        lin, ang = math.hypot(u, v, w), math.hypot(p, q, r)
        if lin > ceil["speed"] or ang > ceil["rate"]:
            if lin > ceil["speed"]:
                f = ceil["speed"] / lin
                u, v, w = u * f, v * f, w * f
            if ang > ceil["rate"]:
                f = ceil["rate"] / ang
                p, q, r = p * f, q * f, r * f
            nu = [u, v, w, p, q, r]
        return eta, nu

    def _sliding_mode(self, eta, nu, eta_d, deta_d, ddeta_d) -> _LawStep:
        """The wrench of eq. 21 (corrected) from the law's weighted command v.

        In Python floats (issue 20: numpy's per-call cost exceeds the arithmetic on
        6-vectors): element-wise the same operations as the array form; J nu, J^-1 acc and
        M x are left-to-right sums (numpy's BLAS sums in another order, with fused
        multiply-adds: re-associated, tests/test_speed_oracle.py). The kinematics
        (euler_floats, J nu, the wrapped error, J^-1 acc) are written out here with the same
        operations as kinematics' helpers. The network's layer stays in numpy (48 x 12):
        RbfNetwork.estimate, re-associated (rbf.py)."""
        u, v, w, p, q, r = nu
        ceil = STATE_CEILINGS
        # _law_state's test written out (it is called only when a ceiling binds).
        if math.hypot(u, v, w) > ceil["speed"] or math.hypot(p, q, r) > ceil["rate"]:
            eta, nu = self._law_state(eta, nu)
            u, v, w, p, q, r = nu
        K, Jdnu = euler_floats(eta[3], eta[4], eta[5], u, v, w, p, q, r, self._guard)
        R00, R01, R02, R10, R11, R12, R20, R21, R22, cphi, sphi, cth, sth, tth = K
        # J nu (kinematics.j_times, written out)
        Jnu3 = p + (sphi * tth) * q + (cphi * tth) * r
        Jnu4 = cphi * q - sphi * r
        Jnu5 = (sphi / cth) * q + (cphi / cth) * r
        # eta - eta_d, the angles wrapped (kinematics.wrap_error_list, written out)
        two_pi, pi = _TWO_PI, math.pi
        x0, x1, x2, x3, x4, x5 = eta
        y0, y1, y2, y3, y4, y5 = eta_d
        a3 = math.fmod(x3 - y3 + pi, two_pi)
        if a3 <= 0.0:
            a3 += two_pi
        a4 = math.fmod(x4 - y4 + pi, two_pi)
        if a4 <= 0.0:
            a4 += two_pi
        a5 = math.fmod(x5 - y5 + pi, two_pi)
        if a5 <= 0.0:
            a5 += two_pi
        l0, l1, l2, l3, l4, l5 = self._lam_list
        z0, z1, z2, z3, z4, z5 = deta_d
        e = [l0 * (x0 - y0), l1 * (x1 - y1), l2 * (x2 - y2), l3 * (a3 - pi), l4 * (a4 - pi),
             l5 * (a5 - pi)]
        edot = [l0 * (R00 * u + R01 * v + R02 * w - z0), l1 * (R10 * u + R11 * v + R12 * w - z1),
                l2 * (R20 * u + R21 * v + R22 * w - z2), l3 * (Jnu3 - z3), l4 * (Jnu4 - z4),
                l5 * (Jnu5 - z5)]
        if self._emask_list is not None:          # passive heave / roll / pitch: not fed back
            mask = self._emask_list
            e, edot = [x * m for x, m in zip(e, mask)], [x * m for x, m in zip(edot, mask)]
        rn = math.hypot(*e)
        if rn > ceil["error"]:
            f = ceil["error"] / rn
            e = [x * f for x in e]
            rn = math.hypot(*e)
        vc, s, s_norm = self.law.command_list(e, edot)
        i0, i1, i2, i3, i4, i5 = self._inv_lam_list
        j0, j1, j2, j3, j4, j5 = Jdnu
        c0, c1, c2, c3, c4, c5 = vc
        dd0, dd1, dd2, dd3, dd4, dd5 = ddeta_d
        a0, a1, a2, a3, a4, a5 = (dd0 - j0 + c0 * i0, dd1 - j1 + c1 * i1, dd2 - j2 + c2 * i2,
                                  dd3 - j3 + c3 * i3, dd4 - j4 + c4 * i4, dd5 - j5 + c5 * i5)
        tau_d_hat, h, hh = _ZEROS6, None, 0.0
        net = self.network
        if net is not None:
            n0, n1, n2, n3, n4, n5 = self._inv_nu_scale_list
            h, tau_d_hat, hh = net.estimate([u * n0, v * n1, w * n2, p * n3, q * n4, r * n5], e)
        if self.observer is not None and self._nn_prior:
            tau_d_hat = [a + b for a, b in zip(tau_d_hat, self.observer.disturbance.tolist())]
        nom = self.nominal
        # J^-1 acc (kinematics.j_inv_times, written out)
        body_acc = [R00 * a0 + R10 * a1 + R20 * a2, R01 * a0 + R11 * a1 + R21 * a2,
                    R02 * a0 + R12 * a1 + R22 * a2,
                    a3 - sth * a5, cphi * a4 + (cth * sphi) * a5, -sphi * a4 + (cth * cphi) * a5]
        passive = self._passive_idx
        if passive is not None:
            # No acceleration asked of a passive axis: through M's off-diagonal terms it would
            # otherwise reach the actuated ones (a sway demand turns the rudder).
            for i in passive:
                body_acc[i] = 0.0
        # sin theta = -R20 exactly (K's cth, sth are the guarded pitch's)
        if self._restoring_ref:
            trig = (math.cos(y3), math.sin(y3), math.cos(y4), math.sin(y4))
        else:
            trig = (cphi, sphi, math.cos(eta[4]), -R20)
        b0, b1, b2, b3, b4, b5 = nom.bias_list(eta, nu, trig)
        m0, m1, m2, m3, m4, m5 = nom.M_times(body_acc)
        t0, t1, t2, t3, t4, t5 = tau_d_hat
        demand = [b0 + m0 - t0, b1 + m1 - t1, b2 + m2 - t2, b3 + m3 - t3, b4 + m4 - t4,
                  b5 + m5 - t5]
        if passive is not None:
            for i in passive:
                demand[i] = 0.0
        return _LawStep(demand, e, s, K, h, tau_d_hat, s_norm, rn, hh)

    def _lqr(self, eta, nu, eta_d, deta_d, ddeta_d) -> _LawStep:
        nom = self.nominal
        eta, nu = self._law_state(eta, nu)
        eta, nu = np.array(eta), np.array(nu)
        eta_d, deta_d, ddeta_d = np.asarray(eta_d), np.asarray(deta_d), np.asarray(ddeta_d)
        guard = self._guard
        R = rotation_zyx(eta[3], eta[4], eta[5])
        de = wrap_errors(eta - eta_d)
        x_err = np.concatenate([R.T @ de[:3], de[3:]])
        Jinv = jacobian_inverse(eta, guard)
        nu_d = Jinv @ deta_d
        _, _, Jdnu_d = jacobian_terms(eta, nu_d, guard)
        nu_d_dot = Jinv @ (ddeta_d - Jdnu_d)
        tau = nom.M @ nu_d_dot + nom.D @ nu_d + nom.g(eta_d if self._restoring_ref else eta) + self.law.feedback(
            np.concatenate([x_err, nu - nu_d]))
        e = (self.Lam * de).tolist()
        s = (self.Lam * (jacobian(eta, guard) @ nu - deta_d)).tolist()
        return _LawStep(tau.tolist(), e, s, None, None, _ZEROS6, math.hypot(*s), math.hypot(*e))

    def _saturate(self, demand: list) -> list:
        """The wrench within tau_limit (per axis; 0 = unlimited) and the safety ceiling
        (np.clip's min(max(x, -c), c), in floats)."""
        tau = demand
        if self._ceiling_list is not None:
            # min(max(x, -c), c) as the comparisons min and max make (c > 0: the same result
            # for every float, NaN and signed zeros included).
            x0, x1, x2, x3, x4, x5 = tau
            c0, c1, c2, c3, c4, c5 = self._ceiling_list
            tau = [-c0 if x0 < -c0 else (c0 if x0 > c0 else x0),
                   -c1 if x1 < -c1 else (c1 if x1 > c1 else x1),
                   -c2 if x2 < -c2 else (c2 if x2 > c2 else x2),
                   -c3 if x3 < -c3 else (c3 if x3 > c3 else x3),
                   -c4 if x4 < -c4 else (c4 if x4 > c4 else x4),
                   -c5 if x5 < -c5 else (c5 if x5 > c5 else x5)]
        if not self._limited:
            return tau
        return [min(max(x, -c), c) if c > 0.0 else x for x, c in zip(tau, self._tau_limit_list)]

    def _undelivered(self, demand, tau, achieved):
        """Axes whose demand the actuators do not deliver (clipped wrench, or fins that
        saturate or have no authority on that axis); None when every axis is delivered."""
        if not (self._drives or self._limited or self._passive is not None):
            return None
        demand = np.array(demand)
        short = np.abs(demand - np.array(achieved if self._drives else tau)) > 0.05 * np.abs(demand) + 1.0
        if self._passive is not None:
            short = short | self._passive
        return short if short.any() else None

    def _saturation(self, demand, tau, ui) -> float:
        """1.0 while the wrench is clipped or (fins) an actuator is at its limit (a new
        saturation episode is counted by :meth:`advance`)."""
        return 1.0 if (self._limited and any(a != b for a, b in zip(tau, demand))) or (
            self._drives and self.allocator.at_limit(ui)) else 0.0

    def _adapt(self, cmd: _LawStep, eta, short, dt: float) -> float:
        """W_hat_dot = Gamma (h s^T Lambda J Lambda^-2 M - sigma_w W_hat) over [t, t + dt]
        (the same rule for every sliding-mode law, with that law's s).

        Gamma_o = M Lambda^-2 M, i.e. A = Lambda J Lambda^-2 M (rbf.py, DESIGN §5).
        Anti-windup: no learning on an axis the actuators cannot deliver (its error is then
        not a model error the network could remove).

        The learning direction s^T A is formed as M^T (J^T (Lambda s) / Lambda^2) in floats,
        without A (re-associated against (s @ (Lambda J Lambda^-2)) @ M: issue 20); the
        update itself is RbfNetwork.adapt's (re-associated too). Returns ||W_hat||_F.
        """
        # A M^-1 J^T Lambda = blockdiag(I, T T^T) for block-uniform Lambda, and
        # T T^T = [[sec^2, 0, tan sec], [0, 1, 0], [tan sec, 0, sec^2]] (theta only): its
        # largest eigenvalue 1 / (1 - |sin theta|) sets the network's loop gain (at the
        # guarded pitch, like J).
        theta = abs(eta[4])                        # eta: floats (_inputs, the observer's tolist)
        if self._guard < theta:                    # min(theta, guard), as min compares
            theta = self._guard
        s0, s1, s2, s3, s4, s5 = cmd.s
        if self._s_norm > 0.0:
            den = 1.0 + (s0 * s0 + s1 * s1 + s2 * s2 + s3 * s3 + s4 * s4 + s5 * s5) / self._s_norm2
            s0, s1, s2, s3, s4, s5 = s0 / den, s1 / den, s2 / den, s3 / den, s4 / den, s5 / den
        l0, l1, l2, l3, l4, l5 = self._lam_list
        x0, x1, x2, x3, x4, x5 = l0 * s0, l1 * s1, l2 * s2, l3 * s3, l4 * s4, l5 * s5
        # J^T x (kinematics.j_transpose_times, written out), then / Lambda^2
        R00, R01, R02, R10, R11, R12, R20, R21, R22, cphi, sphi, cth, _, tth = cmd.J
        q0, q1, q2, q3, q4, q5 = self._lam2_list
        sA = self.nominal.MT_times((
            (R00 * x0 + R10 * x1 + R20 * x2) / q0, (R01 * x0 + R11 * x1 + R21 * x2) / q1,
            (R02 * x0 + R12 * x1 + R22 * x2) / q2, x3 / q3,
            ((sphi * tth) * x3 + cphi * x4 + (sphi / cth) * x5) / q4,
            ((cphi * tth) * x3 - sphi * x4 + (cphi / cth) * x5) / q5))
        if short is not None:
            sA = [0.0 if cut else x for x, cut in zip(sA, short.tolist())]
        return self.network.adapt(cmd.h, cmd.hh, sA, dt, 1.0 / (1.0 - math.sin(theta)))

    def _publish(self, t, eta, nu, eta_d, cmd, tau, ui, achieved, residual, authority, saturated,
                 computed, event):
        self.t = t
        fins = self._fins
        zero = _ZEROS6
        out = self.out
        # Lists throughout; an output list is replaced, never edited, so sharing is safe.
        r0, r1, r2, r3, r4, r5 = residual
        events = float(self.trigger.events + 1 if event else self.trigger.events)
        # Item by item (cheaper than a dict literal and update; the same entries).
        out["tau"] = tau
        out["alloc"] = ui
        out["tau_achieved"] = achieved
        out["commands"] = ui if fins else zero
        out["tau_ext"] = zero if self._drives else tau
        out["tau_d_hat"] = cmd.tau_d_hat
        out["eta_ref"] = eta_d if type(eta_d) is list else eta_d.tolist()
        out["s_norm"] = cmd.s_norm
        out["e_norm"] = cmd.e_norm if self._los is None else self._path_error_norm(eta)
        out["saturated"] = saturated
        out["alloc_residual"] = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3 + r4 * r4 + r5 * r5)
        out["fin_authority"] = 1.0 if authority else 0.0
        out["W_norm"] = self.network.frobenius() if self.network is not None else 0.0
        out["tau_demand"] = cmd.demand
        out["capped"] = 1.0 if getattr(self.law, "capped", "") else 0.0
        if self._triggered:
            out["tau_computed"] = computed
            out["event"] = 1.0 if event else 0.0
        else:
            out["tau_computed"] = tau
            out["event"] = 1.0
        out["events"] = events
        if self._thrusters:
            out["n_left"], out["n_right"] = ui[0], ui[1]
        if self.observer is None:
            # P_diag, dist_hat, nis, nees, current_hat keep reset_outputs' zeros (never
            # written without an observer).
            out["eta_hat"], out["nu_hat"] = eta, nu

    def _predict(self, tau, dt: float) -> None:
        """The observer's prior for t + dt: the nominal model driven by the wrench held over
        the step (DESIGN §6). Not tau + tau_d_hat: the estimate would then be blind to what
        the network does to the vehicle, and the network, learning from that estimate, would
        wind up without bound."""
        if self.observer is not None:
            self.observer.predict(tau, dt)

    def _publish_estimate(self, eta_true, nu_true) -> None:
        """The observer's outputs at t: the estimate the law acted on (after the measurement
        update at t), its covariance, and the NEES against the true state at the same t."""
        obs = self.observer
        if obs is None:
            return
        self.out.update(eta_hat=obs.eta.tolist(), nu_hat=obs.nu.tolist(),
                        P_diag=np.diag(obs.P)[:12].tolist(), dist_hat=obs.disturbance.tolist(),
                        current_hat=obs.current.tolist(),
                        nis=obs.nis if math.isfinite(obs.nis) else 0.0,
                        nees=obs.nees(eta_true, nu_true))

    # ------------------------------------------------------------------ state
    def get_state(self) -> dict:
        """The committed state (an evaluation not yet advanced is discarded first: it is
        recomputed exactly from the same inputs)."""
        self.discard()
        return {"t": self.t, "was_saturated": self._was_saturated, "params": self.params.as_dict(),
                "out": {k: (list(v) if isinstance(v, list) else v) for k, v in self.out.items()},
                "W": self.network.W.tolist() if self.network is not None else None,
                "saturation_events": self.saturation_events,
                "observer": self.observer.get_state() if self.observer is not None else None,
                "counts": dict(self._counts), "observer_started": self._observer_started,
                "started": self._started, "T_used": self.out["T_used"], "T2_used": self.out["T2_used"],
                "feasibility": self.feasibility, "trigger": self.trigger.get_state(),
                "los": self._los.get_state() if self._los is not None else None,
                "held": None if self._held is None else [np.asarray(x).tolist() for x in self._held],
                "mission": None if self.mission is None else self.mission.get_state()}

    def set_state(self, state: dict) -> None:
        self.params.update(state["params"])
        self.build()
        self.t = float(state["t"])
        self.out = {k: (list(v) if isinstance(v, list) else v) for k, v in state["out"].items()}
        if self.network is not None and state["W"] is not None:
            self.network.W = np.array(state["W"], dtype=float)
        self.saturation_events = int(state["saturation_events"])
        self._was_saturated = float(state.get("was_saturated", self.out.get("saturated", 0.0)))
        if self.observer is not None and state["observer"] is not None:
            self.observer.set_state(state["observer"])
        self._counts = {k: int(v) for k, v in state["counts"].items()}
        self._observer_started = bool(state["observer_started"])
        self._started = bool(state.get("started", False))
        self.feasibility = state.get("feasibility")
        self.trigger.set_state(state.get("trigger", {}))
        if self._los is not None and state.get("los") is not None:
            self._los.set_state(state["los"])
        held = state.get("held")
        self._held = None if held is None else tuple([float(v) for v in x] for x in held)
        if self.mission is not None and state.get("mission") is not None:
            self.mission.set_state(state["mission"])
        T_used = float(state.get("T_used", 0.0))
        if isinstance(self.law, Ptnsmc) and T_used > 0.0:
            T2_used = float(state.get("T2_used", 0.0)) or self.law.T2
            if (T_used, T2_used) != (self.law.T, self.law.T2):
                self.law = self.law.with_T(T_used, T2_used)

