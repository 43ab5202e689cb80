"""FMI 2.0 co-simulation adapter base for the project's pythonfmu FMUs (DESIGN §7, §11).

:class:`GuardedSlave` closes the gaps that DESIGN §11 measured in pythonfmu 0.7.0:

* no Python exception ever reaches pythonfmu (it would become fmi2Fatal, and its text
  would be lost with logging off): every FMI entry point catches, logs the message at
  status ``error`` and returns normally. The native guard library that the builder puts
  in front of pythonfmu's binary (fmu_src/native/fmi2_guard.c) turns a call that logged an
  error into the return status fmi2Error, and forwards the message to the host;
* modelDescription.xml is completed: units and unit definitions, min/max, descriptions,
  ``<InitialUnknowns>`` for every output, explicit variability of every parameter;
* fixed parameters are refused after initialization, with a message;
* get/set FMU state covers the whole internal state through ``get_model_state`` /
  ``set_model_state`` (JSON-safe dicts), not only the registered variables.

Subclasses declare variables with :meth:`add_real` / :meth:`add_integer` /
:meth:`add_string` / :meth:`add_params` and implement :meth:`step`.
"""
from __future__ import annotations

import math
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from ..params import ParameterError

#: SI base-unit exponents of every unit the project's FMUs use (FMI 2.0 §2.2.2),
#: with an optional factor to SI and display units (name, factor) for the GUI side.
UNITS = {
    "1": ({}, 1.0, ()),
    "s": ({"s": 1}, 1.0, ()),
    "m": ({"m": 1}, 1.0, ()),
    "m/s": ({"m": 1, "s": -1}, 1.0, ()),
    "m/s2": ({"m": 1, "s": -2}, 1.0, ()),
    "rad": ({"rad": 1}, 1.0, (("deg", 180.0 / math.pi),)),
    "rad/s": ({"rad": 1, "s": -1}, 1.0, (("deg/s", 180.0 / math.pi),)),
    "rad/s2": ({"rad": 1, "s": -2}, 1.0, ()),
    "rpm": ({"rad": 1, "s": -1}, 2.0 * math.pi / 60.0, ()),
    "N": ({"kg": 1, "m": 1, "s": -2}, 1.0, ()),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, 1.0, ()),
    "1/s": ({"s": -1}, 1.0, ()),
    "1/m": ({"m": -1}, 1.0, ()),
}

_CAUSALITY = {"parameter": Fmi2Causality.parameter, "input": Fmi2Causality.input,
              "output": Fmi2Causality.output, "local": Fmi2Causality.local}
_VARIABILITY = {"fixed": Fmi2Variability.fixed, "tunable": Fmi2Variability.tunable,
                "continuous": Fmi2Variability.continuous, "discrete": Fmi2Variability.discrete,
                "constant": Fmi2Variability.constant}


class FmuError(Exception):
    """An error to be reported to the FMI host as fmi2Error with this message."""


class GuardedSlave(Fmi2Slave):
    """pythonfmu slave that reports errors as fmi2Error and completes the XML."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._initialized = False
        self._get = {}         # value reference -> getter
        self._set = {}         # value reference -> setter (validates, raises on reject)
        self._fixed = set()    # value references of fixed parameters
        self._extra = {}       # variable name -> extra XML attributes of the type element
        self._set_plans = {}   # tuple of value references -> prepared setters
        self._get_plans = {}   # tuple of value references -> prepared getters
        self._all_outputs = None   # value references of every output, in declaration order
        self._snapshot = None      # callable giving all their values at once
        self._all_inputs = None    # value references of every input, in declaration order
        self._bulk_set = None      # callable taking all their values at once
        self.error_count = 0

    # ------------------------------------------------------------- declaring
    def _add(self, cls, name, causality, variability, getter, setter, unit, description,
             lo=None, hi=None, start=None):
        kw = {"causality": _CAUSALITY[causality], "description": description or None}
        if variability is not None:
            kw["variability"] = _VARIABILITY[variability]
        if start is not None:
            kw["start"] = start
        var = cls(name, getter=getter, setter=setter, **kw)
        self.register_variable(var)
        vr = var.value_reference
        self._get[vr] = getter
        if setter is not None:
            self._set[vr] = setter
        if causality == "parameter" and variability == "fixed":
            self._fixed.add(vr)
        extra = {}
        if unit and cls is Real:
            if unit not in UNITS:
                raise ValueError(f"unit {unit!r} of {name} is not in controller.fmi.slave.UNITS")
            extra["unit"] = unit
        if lo is not None:
            extra["min"] = f"{lo:.16g}" if cls is Real else str(int(lo))
        if hi is not None:
            extra["max"] = f"{hi:.16g}" if cls is Real else str(int(hi))
        self._extra[name] = extra
        return vr

    def add_real(self, name, causality, getter, setter=None, unit="", description="",
                 variability=None, lo=None, hi=None):
        """Declare a Real; inputs/parameters take their start from the getter."""
        if variability is None:
            variability = "fixed" if causality == "parameter" else None
        return self._add(Real, name, causality, variability, getter, setter, unit,
                         description, lo, hi)

    def add_integer(self, name, causality, getter, setter=None, description="",
                    variability=None, lo=None, hi=None):
        if variability is None:
            variability = "fixed" if causality == "parameter" else "discrete"
        return self._add(Integer, name, causality, variability, getter, setter, "",
                         description, lo, hi)

    def add_string(self, name, causality, getter, setter=None, description="",
                   variability=None):
        if variability is None:
            variability = "fixed" if causality == "parameter" else "discrete"
        return self._add(String, name, causality, variability, getter, setter, "", description)

    def add_params(self, table, get_value, set_value):
        """Declare every :class:`Param` of a table as an FMU parameter."""
        for p in table:
            getter = (lambda n=p.name: get_value(n))
            setter = (lambda v, n=p.name: set_value(n, v))
            if p.kind == "real":
                self.add_real(p.name, "parameter", getter, setter, p.unit, p.description,
                              p.variability, p.lo, p.hi)
            elif p.kind == "integer":
                self.add_integer(p.name, "parameter", getter, setter, p.description,
                                 p.variability, p.lo, p.hi)
            elif p.kind == "string":
                desc = p.description + (f" ({' | '.join(p.choices)})" if p.choices else "")
                self.add_string(p.name, "parameter", getter, setter, desc, p.variability)
            else:
                raise ValueError(f"parameter kind {p.kind!r} not supported in FMUs")

    # ------------------------------------------------------------- errors
    def report(self, message: str) -> None:
        """Log an error; the native guard turns the current call's status into fmi2Error."""
        self.error_count += 1
        self.log(message.replace("%", "%%"), Fmi2Status.error)

    def _guard(self, what, fn, *args):
        try:
            return fn(*args)
        except (ParameterError, FmuError) as exc:
            self.report(f"{what}: {exc}")
        except Exception as exc:  # anything else: still an error status, never a crash
            self.report(f"{what}: {type(exc).__name__}: {exc}")
        return None

    # ------------------------------------------------------------- FMI calls
    def _setters_for(self, vrs):
        """(name, setter or None, fixed) per value reference, cached per request shape."""
        key = tuple(vrs)
        plan = self._set_plans.get(key)
        if plan is None:
            plan = [(self.vars[vr].name if vr in self.vars else f"#{vr}", self._set.get(vr),
                     vr in self._fixed) for vr in key]
            self._set_plans[key] = plan
        return plan

    def _set_values(self, vrs, values, kind):
        initialized, real = self._initialized, kind == "real"
        for (name, setter, fixed), value in zip(self._setters_for(vrs), values):
            if setter is None:
                self.report(f"{name} cannot be set (it is not an input or parameter)")
            elif initialized and fixed:
                self.report(f"{name} is a fixed parameter: set it before "
                            "fmi2ExitInitializationMode (value kept)")
            elif real and not math.isfinite(value):
                self.report(f"{name} must be finite, got {value!r} (value kept)")
            else:
                try:
                    setter(value)
                except (ParameterError, FmuError) as exc:
                    self.report(f"set {name}: {exc}")
                except Exception as exc:
                    self.report(f"set {name}: {type(exc).__name__}: {exc}")

    def set_real(self, vrs, values):
        if self._bulk_set is not None and vrs == self._all_inputs and math.isfinite(
                sum(values)):                    # any NaN or inf makes the sum non-finite
            try:
                self._bulk_set(values)
                return
            except Exception as exc:
                self.report(f"setReal: {type(exc).__name__}: {exc}")
                return
        self._set_values(vrs, values, "real")

    def set_integer(self, vrs, values):
        self._set_values(vrs, values, "integer")

    def set_string(self, vrs, values):
        self._set_values(vrs, values, "string")

    def set_boolean(self, vrs, values):
        self._set_values(vrs, values, "boolean")

    def enable_output_snapshot(self, snapshot) -> None:
        """Serve a request for all outputs (a master recording everything) with one call.

        ``snapshot()`` returns the values of every output in declaration order; it must agree
        with the individual getters (tests check that it does).
        """
        # A list: pythonfmu hands the value references over as a list, and list == list
        # needs no conversion.
        self._all_outputs = [vr for vr, v in self.vars.items() if v.causality == Fmi2Causality.output]
        self._snapshot = snapshot

    def enable_input_bulk(self, bulk_setter) -> None:
        """Serve a request that sets every input (a master feeding everything) with one call.

        ``bulk_setter(values)`` receives all inputs in declaration order, already checked
        finite; any other request, or a non-finite value, takes the per-variable path (which
        names the offending variable).
        """
        self._all_inputs = [vr for vr, v in self.vars.items() if v.causality == Fmi2Causality.input]
        self._bulk_set = bulk_setter

    def get_real(self, vrs):
        if vrs == self._all_outputs:
            try:
                return self._snapshot()
            except Exception as exc:
                self.report(f"getReal: {type(exc).__name__}: {exc}")
                return [math.nan] * len(vrs)
        key = tuple(vrs)
        getters = self._get_plans.get(key)
        try:
            if getters is None:
                getters = self._get_plans[key] = [self._get[vr] for vr in key]
            return [g() for g in getters]
        except Exception as exc:
            self.report(f"getReal: {type(exc).__name__}: {exc}")
            return [math.nan] * len(vrs)

    def get_integer(self, vrs):
        try:
            return [int(self._get[vr]()) for vr in vrs]
        except Exception as exc:
            self.report(f"getInteger: {type(exc).__name__}: {exc}")
            return [0] * len(vrs)

    def get_string(self, vrs):
        try:
            return [str(self._get[vr]()) for vr in vrs]
        except Exception as exc:
            self.report(f"getString: {type(exc).__name__}: {exc}")
            return [""] * len(vrs)

    def exit_initialization_mode(self):
        self._guard("exitInitializationMode", self.on_initialized)
        self._initialized = True

    def do_step(self, current_time, step_size):
        try:
            self.step(current_time, step_size)
        except (ParameterError, FmuError) as exc:
            self.report(f"doStep at t = {current_time:g} s: {exc}")
        except Exception as exc:   # still an error status, never a crash of the host
            self.report(f"doStep at t = {current_time:g} s: {type(exc).__name__}: {exc}")
        return True

    # ------------------------------------------------------------- state
    def _get_fmu_state(self):
        try:
            return {"initialized": self._initialized, "model": self.get_model_state()}
        except Exception as exc:
            self.report(f"getFMUstate: {type(exc).__name__}: {exc}")
            return {}

    def _set_fmu_state(self, state):
        def restore():
            if "model" not in state:
                raise FmuError("not an FMU state of this model")
            self.set_model_state(state["model"])
            self._initialized = bool(state["initialized"])
        self._guard("setFMUstate", restore)

    # ------------------------------------------------------------- hooks
    def on_initialized(self):
        """Called at fmi2ExitInitializationMode (after all start values are set)."""

    def step(self, current_time: float, step_size: float) -> None:
        raise NotImplementedError

    def get_model_state(self) -> dict:
        raise NotImplementedError

    def set_model_state(self, state: dict) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------- XML
    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        used = set()
        variables = root.find("ModelVariables")
        for sv in variables:
            extra = self._extra.get(sv.get("name"), {})
            child = sv[0]
            for key, value in extra.items():
                child.set(key, value)
            if "unit" in extra:
                used.add(extra["unit"])
        if used:
            units = Element("UnitDefinitions")
            for name in sorted(used):
                exps, factor, displays = UNITS[name]
                u = SubElement(units, "Unit", {"name": name})
                base = {k: str(v) for k, v in exps.items()}
                if factor != 1.0:
                    base["factor"] = f"{factor:.16g}"
                SubElement(u, "BaseUnit", base)
                for dname, dfactor in displays:
                    SubElement(u, "DisplayUnit", {"name": dname, "factor": f"{dfactor:.16g}"})
            # FMI 2.0 order: CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories...
            pos = list(root).index(root.find("CoSimulation")) + 1
            root.insert(pos, units)
        structure = root.find("ModelStructure")
        outputs = [i + 1 for i, v in enumerate(self.vars.values())
                   if v.causality == Fmi2Causality.output]
        if outputs:
            init = SubElement(structure, "InitialUnknowns")
            for index in outputs:
                SubElement(init, "Unknown", {"index": str(index)})
        return root
