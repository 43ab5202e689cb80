"""System-structure files for plant + controller (DESIGN §8).

* OSP's ``OspSystemStructure.xml`` (libcosim, and OSP tools): simulators with their
  initial values, name-to-name connections, fixed-step algorithm;
* SSP 1.0 (``.ssp`` archive with ``SystemStructure.ssd`` and the FMUs under
  ``resources/``), with the parameters as SSD parameter bindings. FMPy's SSP runner
  ignores those bindings (pass ``parameter_set``); libcosim applies them; ecos needs a
  named parameter set, which is why the set is named ``initialValues``.

The connections are derived from the FMUs themselves: every controller output whose
name is a plant input, and every plant output whose name is a controller input.
"""
from __future__ import annotations

import shutil
import zipfile
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, tostring
from xml.dom.minidom import parseString

OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"


def _variables(fmu: Path) -> dict:
    from fmpy import read_model_description
    return {v.name: v for v in read_model_description(str(fmu)).modelVariables}


def connections(plant_fmu: Path, controller_fmu: Path) -> list[tuple]:
    """(from_element, from_variable, to_element, to_variable), name to name."""
    pv, cv = _variables(plant_fmu), _variables(controller_fmu)
    out = [("plant", n, "controller", n) for n, v in pv.items()
           if v.causality == "output" and n in cv and cv[n].causality == "input"]
    out += [("controller", n, "plant", n) for n, v in cv.items()
            if v.causality == "output" and n in pv and pv[n].causality == "input"]
    return out


def _typed_value(parent: Element, var, value, tag_prefix: str = "") -> None:
    kind = var.type
    text = (f"{float(value):.17g}" if kind == "Real" else str(int(value)) if kind == "Integer"
            else ("true" if value else "false") if kind == "Boolean" else str(value))
    SubElement(parent, f"{tag_prefix}{kind}", {"value": text})


def _pretty(root: Element) -> bytes:
    return parseString(tostring(root, "utf-8")).toprettyxml(indent="  ", encoding="utf-8")


def write_osp(out_dir: Path, plant_fmu: Path, controller_fmu: Path, plant_params: dict,
              controller_params: dict, step: float, start_time: float = 0.0) -> Path:
    """Write OspSystemStructure.xml and copy the FMUs beside it (relative sources)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmus = {"plant": Path(plant_fmu), "controller": Path(controller_fmu)}
    values = {"plant": plant_params, "controller": controller_params}
    root = Element("OspSystemStructure", {"xmlns": OSP_NS, "version": "0.1"})
    SubElement(root, "StartTime").text = f"{start_time:.17g}"
    SubElement(root, "BaseStepSize").text = f"{step:.17g}"
    SubElement(root, "Algorithm").text = "fixedStep"
    sims = SubElement(root, "Simulators")
    for name, fmu in fmus.items():
        if fmu.resolve() != (out_dir / fmu.name).resolve():
            shutil.copy2(fmu, out_dir / fmu.name)
        sim = SubElement(sims, "Simulator", {"name": name, "source": fmu.name,
                                             "stepSize": f"{step:.17g}"})
        variables = _variables(fmu)
        init = SubElement(sim, "InitialValues")
        for var_name, value in values[name].items():
            iv = SubElement(init, "InitialValue", {"variable": var_name})
            _typed_value(iv, variables[var_name], value)
    conns = SubElement(root, "Connections")
    for a, va, b, vb in connections(fmus["plant"], fmus["controller"]):
        vc = SubElement(conns, "VariableConnection")
        SubElement(vc, "Variable", {"simulator": a, "name": va})
        SubElement(vc, "Variable", {"simulator": b, "name": vb})
    path = out_dir / "OspSystemStructure.xml"
    path.write_bytes(_pretty(root))
    return path


def write_ssp(path: Path, plant_fmu: Path, controller_fmu: Path, plant_params: dict,
              controller_params: dict, step: float, stop_time: float) -> Path:
    """Write an SSP 1.0 archive with both FMUs, their parameter bindings and connections."""
    path = Path(path)
    fmus = {"plant": Path(plant_fmu), "controller": Path(controller_fmu)}
    values = {"plant": plant_params, "controller": controller_params}
    root = Element("ssd:SystemStructureDescription", {
        "xmlns:ssd": SSD_NS, "xmlns:ssc": SSC_NS, "xmlns:ssv": SSV_NS,
        "version": "1.0", "name": "ptnsmc_closed_loop"})
    system = SubElement(root, "ssd:System", {"name": "closed_loop"})
    elements = SubElement(system, "ssd:Elements")
    conns = connections(fmus["plant"], fmus["controller"])
    for name, fmu in fmus.items():
        comp = SubElement(elements, "ssd:Component", {
            "name": name, "type": "application/x-fmu-sharedlibrary",
            "source": f"resources/{fmu.name}"})
        connectors = SubElement(comp, "ssd:Connectors")
        used = {va for a, va, _, _ in conns if a == name} | {vb for _, _, b, vb in conns if b == name}
        variables = _variables(fmu)
        for var_name in sorted(used):
            var = variables[var_name]
            c = SubElement(connectors, "ssd:Connector", {"name": var_name, "kind": var.causality})
            SubElement(c, f"ssc:{var.type}")
        if values[name]:
            bindings = SubElement(comp, "ssd:ParameterBindings")
            binding = SubElement(bindings, "ssd:ParameterBinding")
            pvals = SubElement(binding, "ssd:ParameterValues")
            pset = SubElement(pvals, "ssv:ParameterSet", {"version": "1.0", "name": "initialValues"})
            params = SubElement(pset, "ssv:Parameters")
            for var_name, value in values[name].items():
                p = SubElement(params, "ssv:Parameter", {"name": var_name})
                _typed_value(p, variables[var_name], value, "ssv:")
    ssd_conns = SubElement(system, "ssd:Connections")
    for a, va, b, vb in conns:
        SubElement(ssd_conns, "ssd:Connection", {"startElement": a, "startConnector": va,
                                                 "endElement": b, "endConnector": vb})
    SubElement(root, "ssd:DefaultExperiment", {"startTime": "0", "stopTime": f"{stop_time:.17g}"})
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", _pretty(root))
        for fmu in fmus.values():
            zf.write(fmu, f"resources/{fmu.name}")
    return path


def run_libcosim(osp_file: Path, stop_time: float, step: float, record: list[tuple]) -> dict:
    """Run an OspSystemStructure.xml in libcosim, sampling ``record`` [(simulator, var)] each step.

    Returns {"time": [...], (simulator, var): [...]} with samples at t = 0, h, 2h, ...
    """
    import logging

    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)   # DESIGN §11 gotcha 7: it is chatty at DEBUG
    logging.getLogger("libcosimpy").setLevel(logging.WARNING)
    execution = CosimExecution.from_osp_config_file(str(osp_file))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    index = {info.name.decode() if isinstance(info.name, bytes) else info.name: info.index
             for info in execution.slave_infos()}
    refs = {}
    for sim, var in record:
        slave = index[sim]
        for v in execution.slave_variables(slave):
            name = v.name.decode() if isinstance(v.name, bytes) else v.name
            if name == var:
                refs[(sim, var)] = (slave, v.reference)
                break
        else:
            raise KeyError(f"libcosim: {sim} has no variable {var}")
    n_steps = int(round(stop_time / step))
    out = {"time": []}
    out.update({key: [] for key in record})

    def sample(t):
        out["time"].append(t)
        for key, (slave, ref) in refs.items():
            out[key].append(observer.last_real_values(slave, [ref])[0])

    execution.step(1)   # libcosim initializes on its first step; sample after each step
    sample(step)
    for k in range(2, n_steps + 1):
        execution.step(1)
        sample(k * step)
    return out
