"""Controller FMU: PTNSMC (and its baselines) with the RBF network, reference and allocation.

A thin adapter over controller.tracking.TrackingController (DESIGN §7). Inputs carry the
plant's output names (eta, nu); the command outputs carry the plant's input names
(delta_r ... n_rpm, tau_ext), so plant and controller connect name to name and the
``actuation`` parameter alone decides which of the two command sets is non-zero.
Timing: doStep(t, h) reads eta(t), nu(t) and holds the command for [t, t + h].
"""
import importlib
import os

from pythonfmu import DefaultExperiment

# The builder replaces this name with the bundled copy's private, build-specific name.
LIBRARY = "controller"
importlib.import_module(LIBRARY)._adopt_bundle(os.path.join(os.path.dirname(__file__), LIBRARY))
_tracking = importlib.import_module(LIBRARY + ".tracking")
_slave = importlib.import_module(LIBRARY + ".fmi.slave")
_sensors = importlib.import_module(LIBRARY + ".vehicle.sensors")
_lib = importlib.import_module(LIBRARY)

_names = importlib.import_module(LIBRARY + ".fmi.names")
ETA_UNITS, NU_UNITS, WRENCH_UNITS = _names.ETA_UNITS, _names.NU_UNITS, _names.WRENCH_UNITS
ACTUATORS = tuple((name, unit) for name, unit, _ in _names.ACTUATORS)
AXES = _names.WRENCH_NAMES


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
        # Sensor readings and sample counters, named as the plant's sensor outputs.
        self.meas = {name: [0.0] * len(spec[0]) for name, spec in _sensors.SENSORS.items()}
        self.counts = {name: 0.0 for name in _sensors.SENSORS}
        self.add_params(_tracking.CONTROLLER_PARAMETERS, ctl.params.__getitem__, ctl.set_parameter)
        for i in range(6):
            self.add_real(f"eta[{i + 1}]", "input", lambda i=i: self.eta[i],
                          lambda v, i=i: self.eta.__setitem__(i, float(v)), ETA_UNITS[i],
                          "Measured position/attitude eta (NED, zyx Euler), from the plant")
        for i in range(6):
            self.add_real(f"nu[{i + 1}]", "input", lambda i=i: self.nu[i],
                          lambda v, i=i: self.nu.__setitem__(i, float(v)), NU_UNITS[i],
                          "Measured body velocity nu, from the plant")
        for name, (idx, units, _, _, what) in _sensors.SENSORS.items():
            for i in range(len(idx)):
                var = f"meas_{name}[{i + 1}]" if len(idx) > 1 else f"meas_{name}"
                self.add_real(var, "input", lambda n=name, i=i: self.meas[n][i],
                              lambda v, n=name, i=i: self.meas[n].__setitem__(i, float(v)),
                              units[i], f"{what} reading, for the observer")
            self.add_real(f"{name}_count", "input", lambda n=name: self.counts[n],
                          lambda v, n=name: self.counts.__setitem__(n, float(v)), "1",
                          f"{what}: sample counter (a change marks a new sample)")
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
        for i in range(6):
            self.add_real(f"eta_hat[{i + 1}]", "output", lambda i=i: out.out["eta_hat"][i], None,
                          ETA_UNITS[i], "Estimated eta the law acts on (= eta when observer = none)")
        for i in range(6):
            self.add_real(f"nu_hat[{i + 1}]", "output", lambda i=i: out.out["nu_hat"][i], None,
                          NU_UNITS[i], "Estimated nu the law acts on (= nu when observer = none)")
        for i in range(12):
            self.add_real(f"P_diag[{i + 1}]", "output", lambda i=i: out.out["P_diag"][i], None,
                          "1", "Observer covariance diagonal, state [eta, nu] (SI units squared)")
        for i in range(6):
            self.add_real(f"dist_hat[{i + 1}]", "output", lambda i=i: out.out["dist_hat"][i], None,
                          WRENCH_UNITS[i], "Disturbance-observer estimate: the generalized force "
                          "the nominal model misses, d_hat + D nu_c_hat (ukf_dist)")
        for i, axis in enumerate(("north", "east")):
            self.add_real(f"current_hat[{i + 1}]", "output", lambda i=i: out.out["current_hat"][i],
                          None, "m/s", f"Estimated water current, {axis} (ukf_dist, obs_current = 1)")
        self.add_real("nis", "output", lambda: out.out["nis"], None, "1",
                      "Normalized innovation squared of the last measurement update")
        self.add_real("nees", "output", lambda: out.out["nees"], None, "1",
                      "NEES of the estimate against the eta/nu inputs (diagnostic when they are true)")
        self.enable_output_snapshot(self.all_outputs)
        self.enable_input_bulk(self.set_all_inputs)

    def set_all_inputs(self, values):
        """All inputs in declaration order: eta, nu, then per sensor its readings and counter."""
        self.eta = list(values[0:6])
        self.nu = list(values[6:12])
        k = 12
        for name, reading in self.meas.items():
            n = len(reading)
            self.meas[name] = list(values[k:k + n])
            self.counts[name] = values[k + n]
            k += n + 1

    def all_outputs(self):
        """All outputs in declaration order (see __init__), for a master that records everything."""
        o = self.ctl.out
        return (o["tau"] + o["commands"] + o["tau_ext"] + o["alloc"] + o["tau_achieved"]
                + o["tau_d_hat"] + o["eta_ref"]
                + [o["s_norm"], o["e_norm"], o["saturated"], o["alloc_residual"], o["fin_authority"],
                   o["W_norm"]]
                + o["eta_hat"] + o["nu_hat"] + o["P_diag"] + o["dist_hat"] + o["current_hat"]
                + [o["nis"], o["nees"]])

    def on_initialized(self):
        self.ctl.build()  # checks the constraints between parameters (fmi2Error if violated)

    def step(self, current_time, step_size):
        sensors = None
        if self.ctl.observer is not None:
            sensors = {name: (self.meas[name], int(self.counts[name])) for name in self.meas
                       if self.counts[name] > 0}
        self.ctl.step(current_time, step_size, self.eta, self.nu, sensors)

    def get_model_state(self):
        return {"ctl": self.ctl.get_state(), "eta": list(self.eta), "nu": list(self.nu),
                "meas": {k: list(v) for k, v in self.meas.items()}, "counts": dict(self.counts)}

    def set_model_state(self, state):
        self.ctl.set_state(state["ctl"])
        self.eta = [float(v) for v in state["eta"]]
        self.nu = [float(v) for v in state["nu"]]
        self.meas = {k: [float(x) for x in v] for k, v in state["meas"].items()}
        self.counts = {k: float(v) for k, v in state["counts"].items()}
