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
  ``set_model_state`` (JSON-safe dicts), not only the registered variables, and a
  serialized state that does not parse is an error, never an exception in pythonfmu;
* ``<ModelStructure>`` declares the ``dependencies`` of every output (``depends`` of
  :meth:`add_real`; default: every input) and of every initial unknown (the parameters);
* direct feedthrough as declared (docs/fmi.md, timing contract): the outputs are computed
  lazily, by :meth:`evaluate` at the FMU's time for the inputs set, on the first read after
  an input, a parameter or the time changed; ``doStep(t, h)`` evaluates if needed, then
  :meth:`advance` commits that evaluation over [t, t + h]. An evaluation whose outputs are
  not all finite, or an advance that fails, is undone (the state as before it) and reported.

The native guard (fmu_src/native/fmi2_guard.c) checks what can be checked without the
model: the FMI state machine, doStep's t and h, FMU-state handles, resource URIs.

Subclasses declare variables with :meth:`add_real` / :meth:`add_integer` /
:meth:`add_string` / :meth:`add_params` and implement :meth:`evaluate`, :meth:`advance`
and :meth:`discard`.
"""
from __future__ import annotations

import json
import math
import sys
from xml.etree.ElementTree import Element, SubElement

import numpy as np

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
    "deg": ({"rad": 1}, math.pi / 180.0, ()),
    "rad/s": ({"rad": 1, "s": -1}, 1.0, (("deg/s", 180.0 / math.pi),)),
    "rad/s2": ({"rad": 1, "s": -2}, 1.0, ()),
    "m/s3": ({"m": 1, "s": -3}, 1.0, ()),
    "rad/s3": ({"rad": 1, "s": -3}, 1.0, ()),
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


def _quiet_numpy():
    """(enter, leave): ``token = enter()`` ... ``leave(token)`` ignores numpy's floating-point
    errors in between, as ``with np.errstate(all="ignore")`` does (an overflow in a refused
    evaluation is reported as fmi2Error, not printed into the host).

    numpy >= 2 keeps that state in a context variable: setting it to the error state
    errstate(all="ignore") builds, made once here, is a fifth of errstate's cost on every
    getReal and doStep (issue 20). Where that variable is not there, errstate itself."""
    try:
        from numpy._core._ufunc_config import _extobj_contextvar, _make_extobj
        quiet = _make_extobj(all="ignore")
        token = _extobj_contextvar.set(quiet)
        try:
            ok = np.geterr() == {"divide": "ignore", "over": "ignore", "under": "ignore",
                                 "invalid": "ignore"}
        finally:
            _extobj_contextvar.reset(token)
        if ok:
            return (lambda: _extobj_contextvar.set(quiet)), _extobj_contextvar.reset
    except Exception:
        pass

    def enter():
        state = np.errstate(all="ignore")
        state.__enter__()
        return state

    return enter, (lambda state: state.__exit__(None, None, None))


_QUIET_ENTER, _QUIET_LEAVE = _quiet_numpy()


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
        self._values = None        # its values for the fresh evaluation (None: not taken)
        self._all_inputs = None    # value references of every input, in declaration order
        self._bulk_set = None      # callable taking all their values at once
        self._depends = {}         # output name -> input names it depends on (None: all)
        self._kind = {}            # value reference -> "Real", "Integer", "String"
        self._describe = None      # callable naming the inputs, for error messages
        self._time = 0.0           # the FMU's time: setupExperiment's start, then t + h
        self._fresh = False        # the outputs are the evaluation at _time for the inputs set
        self._terminated = False
        self.error_count = 0

    # ------------------------------------------------------------- declaring
    def _add(self, cls, name, causality, variability, getter, setter, unit, description,
             lo=None, hi=None, start=None, depends=None):
        kw = {"causality": _CAUSALITY[causality], "description": description or None}
        if variability is not None:
            kw["variability"] = _VARIABILITY[variability]
        if start is not None:
            kw["start"] = start
        var = cls(name, getter=getter, setter=setter, **kw)
        self.register_variable(var)
        vr = var.value_reference
        self._get[vr] = getter
        self._kind[vr] = cls.__name__
        if setter is not None:
            self._set[vr] = setter
        if causality == "parameter" and variability == "fixed":
            self._fixed.add(vr)
        if causality == "output":
            self._depends[name] = None if depends is None else tuple(depends)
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
                 variability=None, lo=None, hi=None, depends=None):
        """Declare a Real; inputs/parameters take their start from the getter.

        ``depends`` (outputs): the names of the inputs the output depends on (direct
        feedthrough at a communication point); None means every input, () none.
        """
        if variability is None:
            variability = "fixed" if causality == "parameter" else None
        return self._add(Real, name, causality, variability, getter, setter, unit,
                         description, lo, hi, depends=depends)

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
        except Exception as exc:  # still an error status, never a crash of the host
            self.report(f"{what}: {describe_exception(exc)}")
        return None

    # ------------------------------------------------------------- FMI calls
    def _setters_for(self, vrs):
        """(name, setter or None, fixed) per value reference, cached per request shape."""
        key = tuple(vrs)
        plan = self._set_plans.get(key)
        if plan is None:
            plan = [(self.vars[vr].name if vr in self.vars else f"value reference {vr}",
                     self._set.get(vr), vr in self._fixed, self._kind.get(vr)) for vr in key]
            self._set_plans[key] = plan
        return plan

    def _set_values(self, vrs, values, kind):
        initialized, real = self._initialized, kind == "Real"
        for (name, setter, fixed, var_kind), value in zip(self._setters_for(vrs), values):
            if var_kind is None:
                self.report(f"{name} is not a variable of this FMU")
            elif var_kind != kind:
                self.report(f"{name} is a{'n' if var_kind[0] in 'I' else ''} {var_kind} variable: "
                            f"set it with fmi2Set{var_kind}, not fmi2Set{kind}")
            elif setter is None:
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

    def _getters_for(self, vrs, kind):
        """The getters of ``vrs``, which must all be variables of type ``kind``."""
        out = []
        for vr in vrs:
            var_kind = self._kind.get(vr)
            if var_kind != kind:
                name = self.vars[vr].name if vr in self.vars else f"value reference {vr}"
                raise FmuError(f"{name} is not a variable of this FMU" if var_kind is None else
                               f"{name} is a{'n' if var_kind[0] == 'I' else ''} {var_kind} variable: "
                               f"get it with fmi2Get{var_kind}, not fmi2Get{kind}")
            out.append(self._get[vr])
        return out

    def set_real(self, vrs, values):
        self._fresh = False
        if self._bulk_set is not None and vrs == self._all_inputs and math.isfinite(
                sum(values)):                    # any NaN or inf makes the sum non-finite
            try:
                self._bulk_set(values)
                return
            except Exception as exc:
                self.report(f"setReal: {type(exc).__name__}: {exc}")
                return
        self._set_values(vrs, values, "Real")

    def set_integer(self, vrs, values):
        self._fresh = False
        self._set_values(vrs, values, "Integer")

    def set_string(self, vrs, values):
        self._fresh = False
        self._set_values(vrs, values, "String")

    def set_boolean(self, vrs, values):
        self._fresh = False
        self._set_values(vrs, values, "Boolean")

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
        if not self._fresh and self._initialized and not self._terminated:
            self._refresh(self._where_get)
        if self._snapshot is not None and vrs == self._all_outputs:
            if self._fresh and self._values is not None:
                return self._values          # the evaluation's, taken when it was checked
            try:
                return self._snapshot()
            except Exception as exc:
                self.report(f"getReal: {type(exc).__name__}: {exc}")
                return [math.nan] * len(vrs)
        key = tuple(vrs)
        getters = self._get_plans.get(key)
        try:
            if getters is None:
                getters = self._get_plans[key] = self._getters_for(key, "Real")
            return [g() for g in getters]
        except Exception as exc:
            self.report(f"getReal: {describe_exception(exc)}")
            return [math.nan] * len(vrs)

    def get_integer(self, vrs):
        try:
            return [int(g()) for g in self._getters_for(vrs, "Integer")]
        except Exception as exc:
            self.report(f"getInteger: {describe_exception(exc)}")
            return [0] * len(vrs)

    def get_string(self, vrs):
        try:
            return [str(g()) for g in self._getters_for(vrs, "String")]
        except Exception as exc:
            self.report(f"getString: {describe_exception(exc)}")
            return [""] * len(vrs)

    def get_boolean(self, vrs):
        if vrs:
            self.report(f"getBoolean: this FMU has no Boolean variables (value reference {vrs[0]})")
        return [False] * len(vrs)

    def exit_initialization_mode(self):
        try:
            self.on_initialized()
            self._initialized = True        # fixed parameters are frozen from here on
        except Exception as exc:            # stays in initialization mode: fix and retry
            self.report(f"exitInitializationMode: {describe_exception(exc)}")

    def describe_inputs_with(self, describe) -> None:
        """``describe()`` names the inputs in the message of a refused evaluation."""
        self._describe = describe

    def _nonfinite_outputs(self):
        """Names of the outputs that are not finite (needs enable_output_snapshot); the values
        are kept for the reads that follow while the evaluation is fresh."""
        values = self._values = self._snapshot()
        if math.isfinite(sum(values)):      # NaN and inf propagate (a huge sum is checked below)
            return []
        return [self.vars[vr].name for vr, v in zip(self._all_outputs, values) if not math.isfinite(v)]

    def _where_get(self) -> str:
        return f"getReal at t = {self._time:g} s"

    def _refresh(self, where) -> bool:
        """Evaluate the outputs at the FMU's time for the inputs set; False (reported, the
        evaluation undone) if that raised or gave a non-finite output. ``where()`` names the
        FMI call in a message (formatted only for one)."""
        self._values = None
        try:
            # Overflow in a refused evaluation is reported as fmi2Error, not printed into the host.
            token = _QUIET_ENTER()
            try:
                self.evaluate(self._time)
            finally:
                _QUIET_LEAVE(token)
            bad = self._nonfinite_outputs() if self._snapshot is not None else []
            if bad:
                inputs = f" for the inputs {self._describe()}" if self._describe else ""
                raise FmuError(f"the evaluation gave non-finite outputs ({', '.join(bad[:8])}"
                               f"{', ...' if len(bad) > 8 else ''}){inputs}; it was undone "
                               "(state as before it)")
        except Exception as exc:   # an error status with the state before, never a crash
            self._fresh, self._values = False, None     # the outputs are not this evaluation
            try:
                self.discard()
            except Exception as undo:
                self.report(f"{where()}: undoing the evaluation failed: {describe_exception(undo)}")
            self.report(f"{where()}: {describe_exception(exc)}")
            return False
        self._fresh = True
        return True

    def do_step(self, current_time, step_size):
        """Evaluate at ``current_time`` for the inputs set (unless the outputs already are
        that evaluation), then advance over [t, t + h]; the FMU's time becomes t + h."""
        def where():
            return f"doStep at t = {current_time:g} s (h = {step_size:g} s)"
        # The command a master read is the one the step holds: a communication point within
        # rounding of the FMU's time (t_k + h against t_(k+1) computed otherwise) is that time;
        # the guard uses the same tolerance for a point behind it.
        same = abs(current_time - self._time) <= 1e-9 * max(abs(self._time), 1.0)
        if not (self._fresh and same):
            if not same:
                self._time = current_time
            if not self._refresh(where):
                return True
        try:
            token = _QUIET_ENTER()
            try:
                self.advance(step_size)
            finally:
                _QUIET_LEAVE(token)
        except Exception as exc:   # advance is transactional: the state is as before the call
            self.report(f"{where()}: {describe_exception(exc)}")
            return True
        self._time = current_time + step_size
        self._fresh = False
        return True

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._time = float(start_time)
        self._fresh = False

    def terminate(self):
        self._terminated = True

    # ------------------------------------------------------------- state
    def _get_fmu_state(self):
        try:
            # The model's state is the committed one: a pending evaluation is recomputed
            # from the same inputs on the next read.
            self._fresh = False
            return {"initialized": self._initialized, "time": self._time,
                    "terminated": self._terminated, "model": self.get_model_state()}
        except Exception as exc:
            self.report(f"getFMUstate: {type(exc).__name__}: {exc}")
            return {}

    @staticmethod
    def _fmu_state_to_bytes(state):
        return json.dumps(state).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(data):
        # Never raise into pythonfmu (it would free the instance's objects and crash the host
        # on the next call, DESIGN §11.12); a state that does not parse is refused on use.
        try:
            state = json.loads(bytes(data).decode("utf-8"))
            return state if isinstance(state, dict) else {}
        except Exception:
            return {}

    def _set_fmu_state(self, state):
        def restore():
            if not isinstance(state, dict) or "model" not in state:
                raise FmuError("not an FMU state of this model")
            self.set_model_state(state["model"])
            self._initialized = bool(state["initialized"])
            self._time = float(state.get("time", self._time))
            self._terminated = bool(state.get("terminated", False))
            self._fresh = False
        self._guard("setFMUstate", restore)

    # ------------------------------------------------------------- hooks
    def on_initialized(self):
        """Called at fmi2ExitInitializationMode (after all start values are set)."""

    def evaluate(self, time: float) -> None:
        """Compute every output at ``time`` for the inputs set (no lasting state change)."""
        raise NotImplementedError

    def advance(self, step_size: float) -> None:
        """Commit the last evaluation over [time, time + step_size] (transactional)."""
        raise NotImplementedError

    def discard(self) -> None:
        """Undo the last evaluation that was not advanced."""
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
        self._write_structure(root.find("ModelStructure"))
        return root

    def _write_structure(self, structure) -> None:
        """Dependencies of the outputs (on inputs) and of the initial unknowns (on parameters).

        At initialization every output is computed from the parameters alone (no input is
        read before the first doStep), so the initial unknowns depend on the parameters.
        """
        index = {v.name: i + 1 for i, v in enumerate(self.vars.values())}
        inputs = [index[v.name] for v in self.vars.values() if v.causality == Fmi2Causality.input]
        params = [index[v.name] for v in self.vars.values() if v.causality == Fmi2Causality.parameter]
        outputs = [v.name for v in self.vars.values() if v.causality == Fmi2Causality.output]

        def deps(indices):
            return " ".join(str(i) for i in sorted(indices))

        listed = structure.find("Outputs")
        if listed is None:
            listed = SubElement(structure, "Outputs")
        for unknown in list(listed):
            listed.remove(unknown)
        for name in outputs:
            names = self._depends.get(name)
            on = inputs if names is None else [index[n] for n in names]
            SubElement(listed, "Unknown", {"index": str(index[name]), "dependencies": deps(on)})
        if outputs:
            init = SubElement(structure, "InitialUnknowns")
            for name in outputs:
                SubElement(init, "Unknown", {"index": str(index[name]), "dependencies": deps(params)})


def describe_exception(exc: Exception) -> str:
    """An exception as a message for the host; a missing package says how to provide it."""
    if isinstance(exc, (ParameterError, FmuError)):
        return str(exc)
    if isinstance(exc, ModuleNotFoundError) and exc.name:
        top = exc.name.split(".")[0]
        return (f"this configuration needs the Python package '{top}', which the Python that runs "
                f"the FMU (CPython {sys.version.split()[0]}, prefix {sys.prefix}) does not have: "
                f"install it there (pip install {top}), or add a site-packages directory that has "
                "it with PTNSMC_PYTHONPATH (docs/fmi.md, 'What a host needs')")
    return f"{type(exc).__name__}: {exc}"
