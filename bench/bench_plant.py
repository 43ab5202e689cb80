"""Plant performance (issue 2): us per derivative evaluation and per FMU communication step.

Targets on the project machine: derivative <= 30 us, FMU step (dt = 0.01 s, 1 sub-step)
<= 150 us. Each figure is the best of 5 repeats of N calls (N >= 10,000).

    python bench/bench_plant.py [--calls 20000] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def best_of(fn, calls, repeats=5):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(calls)
        times.append((time.perf_counter() - t0) / calls * 1e6)
    return min(times), float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    n = max(args.calls, 10000)

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from controller.fmi.build import build_fmu
    from controller.vehicle.npsauv import default_model, npsauv_derivative

    x = np.zeros(12)
    x[0], x[1], x[4], x[5], x[9], x[10] = 1.5, 0.1, 0.02, 0.05, 0.05, 0.1
    ui = np.array([0.1, 0.05, 0.0, 0.03, 0.03, 1000.0])
    model = default_model()
    xl, ul, cur = x.tolist(), ui.tolist(), (0.433, 0.25, 0.0)

    def public(k):
        for _ in range(k):
            npsauv_derivative(x, ui)

    def core(k):
        f = model.derivative
        for _ in range(k):
            f(xl, ul, cur)

    figures = {}
    figures["derivative_us (npsauv_derivative, numpy in/out)"] = best_of(public, n)
    figures["derivative_core_us (plant's RK4 stage, with current)"] = best_of(core, n)

    with tempfile.TemporaryDirectory() as tmp:
        path = build_fmu("NpsAuvPlant", Path(tmp))
        md = read_model_description(str(path))
        unzip = extract(str(path))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.setReal([vr["nu0[1]"], vr["current_speed"]], [1.5, 0.5])
        fmu.exitInitializationMode()
        ins = [vr[n] for n in ("delta_r", "delta_s", "delta_b", "delta_bp", "delta_bs", "n_rpm")]
        outs = [vr[f"eta[{i}]"] for i in range(1, 7)] + [vr[f"nu[{i}]"] for i in range(1, 7)]
        vals = ul
        state = {"t": 0.0}

        def step_only(k):
            t = state["t"]
            for _ in range(k):
                fmu.doStep(t, 0.01)
                t += 0.01
            state["t"] = t

        def full_cycle(k):
            t = state["t"]
            for _ in range(k):
                fmu.setReal(ins, vals)
                fmu.doStep(t, 0.01)
                fmu.getReal(outs)
                t += 0.01
            state["t"] = t

        figures["fmu_doStep_us (dt 0.01 s, 1 sub-step)"] = best_of(step_only, n)
        figures["fmu_cycle_us (set 6 + doStep + get 12)"] = best_of(full_cycle, n)
        fmu.terminate()
        fmu.freeInstance()

    print(f"plant benchmark, {n} calls per repeat, best / median of 5 (us per call)")
    for key, (best, med) in figures.items():
        print(f"  {key:58s} {best:8.1f} / {med:8.1f}")
    print("targets: derivative <= 30 us, FMU step <= 150 us")
    if args.json:
        Path(args.json).write_text(json.dumps({k: {"best_us": b, "median_us": m}
                                               for k, (b, m) in figures.items()}, indent=2))


if __name__ == "__main__":
    main()
