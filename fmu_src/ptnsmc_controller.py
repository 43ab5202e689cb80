"""Controller FMU: PTNSMC (and its baselines) with the RBF network, reference and allocation.

A thin adapter over controller.tracking.TrackingController (DESIGN §7). Inputs carry the
plant's output names (eta, nu, the sensor readings); the outputs are the library's table
``tracking.OUTPUTS`` (vectors as ``key[1..n]``), except that the command outputs carry the
plant's input names (``delta_r`` ... ``n_rpm``, ``alloc_<actuator>``), so plant and
controller connect name to name and the ``actuation`` parameter alone decides which of
the two command sets is non-zero. Parameters are ``tracking.CONTROLLER_PARAMETERS``.
Timing (docs/fmi.md, timing contract): the outputs are the evaluation at the FMU's time t
for the inputs set (computed on the first read after an input changed); doStep(t, h) holds
that command over [t, t + h] and advances the network, observer and trigger to t + h.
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
_names = importlib.import_module(LIBRARY + ".fmi.names")
_lib = importlib.import_module(LIBRARY)

ACTUATORS = [name for name, _, _ in _names.ACTUATORS]
#: Outputs whose FMI names are the plant's input names (name-to-name connection).
RENAMED = {"commands": ACTUATORS, "alloc": [f"alloc_{a}" for a in ACTUATORS]}
#: Element labels for the descriptions, by the unit tuple of a six-vector.
LABELS = {tuple(_names.WRENCH_UNITS): _names.WRENCH_NAMES, tuple(_names.ETA_UNITS): _names.ETA_NAMES,
          tuple(_names.NU_UNITS): _names.NU_NAMES}
#: ModelStructure: what each output depends on. The command and the estimates are computed
#: from the inputs at t (direct feedthrough: a read after setting the inputs returns the
#: command for them): they depend on eta, nu and the sensor inputs, and so does the
#: reference (LOS guidance shapes it from the vehicle's position and velocity). The weight
#: norm is the network's state at t (the step's adaptation comes with doStep); the observer's
#: own outputs see the sensors only (eta, nu enter the observer nowhere but in the NEES
#: diagnostic). Anything not listed: every input.
STATE_FREE = ("W_norm",)
#: Outputs the controller holds only where they apply (the Otter's propellers): 0 otherwise.
OPTIONAL = (frozenset(getattr(_tracking, "OPTIONAL_OUTPUTS", ()))
            | frozenset(getattr(_tracking, "MISSION_OUTPUT_KEYS", ())))   # the mission's (issue 19)
SENSOR_ONLY = ("P_diag", "dist_hat", "current_hat", "nis")


def output_variables():
    """(FMI name, key, index, unit, description) of every output, in tracking.OUTPUTS order."""
    rows = []
    for key, n, units, desc in _tracking.OUTPUTS:
        labels = RENAMED.get(key) or LABELS.get(tuple(units))
        for i in range(n):
            if key in RENAMED:
                name = RENAMED[key][i]
            else:
                name = key if n == 1 else f"{key}[{i + 1}]"
            text = desc if n == 1 or not labels else f"{desc}, {labels[i]}"
            rows.append((name, key, i if n > 1 else None, units[i], text))
    return rows


def _snapshot_function(layout):
    """``f(out)``: the outputs of ``layout`` ((key, vector) in declaration order) as one list,
    compiled from one list display (``[*out["tau"], ..., out["s_norm"], ...]``): the same
    values as extending a list key by key, at half the cost per getReal (issue 20)."""
    items = []
    for key, vector in layout:
        if vector:
            items.append(f"*o[{key!r}]")
        elif key in OPTIONAL:
            items.append(f"o.get({key!r}, 0.0)")
        else:
            items.append(f"o[{key!r}]")
    return eval(f"lambda o: [{', '.join(items)}]", {})       # keys are the library's own names


def _bulk_input_function(sensors):
    """``f(slave, values)``: every input in declaration order (eta, nu, then per sensor of
    ``sensors`` ((name, size) in declaration order) its readings and its counter) stored as
    the per-variable setters would, written out for this layout: no loop, slice bounds as
    literals (issue 20)."""
    lines = ["def set_all(self, v):", "    self.eta = list(v[0:6])", "    self.nu = list(v[6:12])",
             "    meas, counts = self.meas, self.counts"]
    k = 12
    for name, n in sensors:
        lines.append(f"    meas[{name!r}] = list(v[{k}:{k + n}])")
        lines.append(f"    counts[{name!r}] = v[{k + n}]")
        k += n + 1
    namespace = {}
    exec("\n".join(lines) + "\n", namespace)
    return namespace["set_all"]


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
                          lambda v, i=i: self.eta.__setitem__(i, float(v)), _names.ETA_UNITS[i],
                          f"Measured position/attitude eta, {_names.ETA_NAMES[i]} (NED, zyx Euler), "
                          "from the plant")
        for i in range(6):
            self.add_real(f"nu[{i + 1}]", "input", lambda i=i: self.nu[i],
                          lambda v, i=i: self.nu.__setitem__(i, float(v)), _names.NU_UNITS[i],
                          f"Measured body velocity nu, {_names.NU_NAMES[i]}, from the plant")
        sensor_inputs = []
        for name, (idx, units, _, _, what) in _sensors.SENSORS.items():
            for i in range(len(idx)):
                var = f"meas_{name}[{i + 1}]" if len(idx) > 1 else f"meas_{name}"
                self.add_real(var, "input", lambda n=name, i=i: self.meas[n][i],
                              lambda v, n=name, i=i: self.meas[n].__setitem__(i, float(v)),
                              units[i], f"{what} reading, for the observer")
                sensor_inputs.append(var)
            self.add_real(f"{name}_count", "input", lambda n=name: self.counts[n],
                          lambda v, n=name: self.counts.__setitem__(n, float(v)), "1",
                          f"{what}: sample counter (a change marks a new sample)")
            sensor_inputs.append(f"{name}_count")
        out = ctl
        self._layout = []       # (key, size) in declaration order, for the one-call snapshot
        for name, key, i, unit, desc in output_variables():
            if key in OPTIONAL:
                getter = lambda k=key: out.out.get(k, 0.0)      # noqa: E731 (only where they apply)
            else:
                getter = (lambda k=key: out.out[k]) if i is None else (lambda k=key, i=i: out.out[k][i])
            depends = () if key in STATE_FREE else (sensor_inputs if key in SENSOR_ONLY else None)
            self.add_real(name, "output", getter, None, unit, desc, depends=depends)
            if i is None or i == 0:
                self._layout.append((key, i is not None))
        self._snapshot_expr = None      # built on first use from _layout (_snapshot_function)
        self.enable_output_snapshot(self.all_outputs)
        self._bulk_expr = None          # built on first use (_bulk_input_function)
        self.enable_input_bulk(self.set_all_inputs)
        # An evaluation whose outputs are not finite is undone and reported.
        self.describe_inputs_with(self.describe_inputs)

    def set_all_inputs(self, values):
        """All inputs in declaration order: eta, nu, then per sensor its readings and counter."""
        setter = self._bulk_expr
        if setter is None:
            setter = self._bulk_expr = _bulk_input_function(
                [(name, len(spec[0])) for name, spec in _sensors.SENSORS.items()])
        setter(self, values)

    def all_outputs(self):
        """All outputs in declaration order (tracking.OUTPUTS), for a master that records everything."""
        snapshot = self._snapshot_expr
        if snapshot is None:
            snapshot = self._snapshot_expr = _snapshot_function(self._layout)
        return snapshot(self.ctl.out)

    def describe_inputs(self):
        """The inputs of the step, for an error message."""
        return f"eta = {self.eta}, nu = {self.nu}"

    def on_initialized(self):
        self.ctl.build()  # checks the constraints between parameters (fmi2Error if violated)

    def evaluate(self, time):
        sensors = None
        if self.ctl.observer is not None:
            sensors = {name: (self.meas[name], int(self.counts[name])) for name in self.meas
                       if self.counts[name] > 0}
        self.ctl.evaluate(time, self.eta, self.nu, sensors)

    def advance(self, step_size):
        self.ctl.advance(step_size)
        for line in self.ctl.take_messages():      # the mission's verdicts and re-plans
            self.log(line.replace("%", "%%"))

    def discard(self):
        self.ctl.discard()

    def get_model_state(self):
        return {"ctl": self.ctl.get_state(), "eta": list(self.eta), "nu": list(self.nu),
                "meas": {k: list(v) for k, v in self.meas.items()}, "counts": dict(self.counts)}

    def set_model_state(self, state):
        self.ctl.set_state(state["ctl"])
        self.eta = [float(v) for v in state["eta"]]
        self.nu = [float(v) for v in state["nu"]]
        self.meas = {k: [float(x) for x in v] for k, v in state["meas"].items()}
        self.counts = {k: float(v) for k, v in state["counts"].items()}
