"""Controller FMU: PTNSMC (and its baselines) with the RBF network, reference and allocation.

A thin adapter over controller.tracking.TrackingController (DESIGN §7). Inputs carry the
plant's output names (eta, nu); the command outputs carry the plant's input names
(delta_r ... n_rpm, tau_ext), so plant and controller connect name to name and the
``actuation`` parameter alone decides which of the two command sets is non-zero.
Timing: doStep(t, h) reads eta(t), nu(t) and holds the command for [t, t + h].
"""
import importlib

from pythonfmu import DefaultExperiment

# The builder replaces this name with the bundled copy's private, build-specific name.
LIBRARY = "controller"
_tracking = importlib.import_module(LIBRARY + ".tracking")
_slave = importlib.import_module(LIBRARY + ".fmi.slave")
_lib = importlib.import_module(LIBRARY)

ETA_UNITS = ("m", "m", "m", "rad", "rad", "rad")
NU_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
WRENCH_UNITS = ("N", "N", "N", "N.m", "N.m", "N.m")
ACTUATORS = (("delta_r", "rad"), ("delta_s", "rad"), ("delta_b", "rad"),
             ("delta_bp", "rad"), ("delta_bs", "rad"), ("n_rpm", "rpm"))
AXES = ("surge X", "sway Y", "heave Z", "roll K", "pitch M", "yaw N")


class PtnsmcController(_slave.GuardedSlave):
    """Predefined-time neural sliding-mode controller for the NPS AUV II (Xue & Li 2023)."""

    author = "ptnsmc"
    description = ("Predefined-time neural sliding-mode trajectory-tracking controller "
                   "(Xue & Li 2023, corrected as in the project's DESIGN), with finite-time "
                   "and LQR baselines, RBF disturbance estimator, reference and allocation")
    version = _lib.__version__
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=90.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        ctl = self.ctl = _tracking.TrackingController()
        self.eta = [0.0] * 6
        self.nu = [0.0] * 6
        self.add_params(_tracking.CONTROLLER_PARAMETERS, ctl.params.__getitem__, ctl.set_parameter)
        for i in range(6):
            self.add_real(f"eta[{i + 1}]", "input", lambda i=i: self.eta[i],
                          lambda v, i=i: self.eta.__setitem__(i, float(v)), ETA_UNITS[i],
                          "Measured position/attitude eta (NED, zyx Euler), from the plant")
        for i in range(6):
            self.add_real(f"nu[{i + 1}]", "input", lambda i=i: self.nu[i],
                          lambda v, i=i: self.nu.__setitem__(i, float(v)), NU_UNITS[i],
                          "Measured body velocity nu, from the plant")
        out = ctl
        for i in range(6):
            self.add_real(f"tau[{i + 1}]", "output", lambda i=i: out.out["tau"][i], None,
                          WRENCH_UNITS[i], f"Control wrench of the law (eq. 21), {AXES[i]}")
        for i, (name, unit) in enumerate(ACTUATORS):
            self.add_real(name, "output", lambda i=i: out.out["commands"][i], None, unit,
                          f"Actuator command {name} (allocated; 0 unless actuation = fins)")
        for i in range(6):
            self.add_real(f"tau_ext[{i + 1}]", "output", lambda i=i: out.out["tau_ext"][i], None,
                          WRENCH_UNITS[i], f"Wrench command for the plant, {AXES[i]} "
                          "(= tau when actuation = wrench, else 0)")
        for i, (name, unit) in enumerate(ACTUATORS):
            self.add_real(f"alloc_{name}", "output", lambda i=i: out.out["alloc"][i], None, unit,
                          f"Allocation of tau to {name} (always computed, for reporting)")
        for i in range(6):
            self.add_real(f"tau_achieved[{i + 1}]", "output",
                          lambda i=i: out.out["tau_achieved"][i], None, WRENCH_UNITS[i],
                          f"Wrench the allocated actuators produce, {AXES[i]}")
        for i in range(6):
            self.add_real(f"tau_d_hat[{i + 1}]", "output", lambda i=i: out.out["tau_d_hat"][i],
                          None, WRENCH_UNITS[i], f"RBF estimate of the lumped disturbance, {AXES[i]}")
        for i in range(6):
            self.add_real(f"eta_ref[{i + 1}]", "output", lambda i=i: out.out["eta_ref"][i], None,
                          ETA_UNITS[i], "Reference eta_d(t)")
        scalars = (("s_norm", "1", "Norm of the sliding variable s (weighted units)"),
                   ("e_norm", "1", "Norm of the weighted tracking error e = Lambda (eta - eta_d)"),
                   ("saturated", "1", "1 while the wrench is clipped at tau_limit"),
                   ("alloc_residual", "1", "Norm of tau - tau_achieved (mixed N and N m)"),
                   ("fin_authority", "1", "1 when the fins have authority (|u| >= u_min)"),
                   ("W_norm", "1", "Frobenius norm of the network weights W_hat"))
        for name, unit, desc in scalars:
            self.add_real(name, "output", lambda n=name: out.out[n], None, unit, desc)

    def on_initialized(self):
        self.ctl.build()  # checks the constraints between parameters (fmi2Error if violated)

    def step(self, current_time, step_size):
        self.ctl.step(current_time, step_size, self.eta, self.nu)

    def get_model_state(self):
        return {"ctl": self.ctl.get_state(), "eta": list(self.eta), "nu": list(self.nu)}

    def set_model_state(self, state):
        self.ctl.set_state(state["ctl"])
        self.eta = [float(v) for v in state["eta"]]
        self.nu = [float(v) for v in state["nu"]]
