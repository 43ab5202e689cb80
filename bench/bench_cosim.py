"""Closed-loop cost (issue 3): real-time factor of the paper scenario at dt = 0.01 s.

* FMU loop: plant FMU + controller FMU under the project's FMPy master (every output of
  both FMUs recorded at every step);
* in-process loop: the same library objects called directly, recording the same values;
* the same in-process loop with the Python oracle plant (tests/plant_oracle.py, the former
  library plant the Python plant FMU ran), to show what the native plant buys in one run.

Targets (issue 10): FMU loop >= 65x real time and >= 1.4x the Python-plant build; no more
than 1.3x slower than in-process; issue 20: FMU loop >= 100x real time.
Best of ``--repeats`` runs of ``--seconds`` simulated seconds each.

``--vs REV`` (default 3680038, the last commit before issues 18 and 20) also runs the FMU loop
and the in-process loop of that revision, its own FMUs built from its own sources (``git
archive`` into a temporary directory, run in a subprocess with that tree first on
``sys.path``), interleaved with today's runs so that both see the same moments of a shared
machine. Before issue 18 the controller FMU's outputs were those of its last doStep (one step
of delay for any master that reads before stepping); today's are the evaluation for the
inputs set (docs/fmi.md, timing contract). ``--vs none`` skips it.

    python bench/bench_cosim.py [--seconds 30] [--repeats 3] [--vs REV]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
import revision  # noqa: E402

# Run inside the old tree (its bench_cosim, master and FMU builder): build its FMUs once, then
# one FMU loop and one in-process loop per call; prints the wall times as JSON.
_OLD_RUN = """
import json, sys
from pathlib import Path
tree, fmus, law, seconds, build = sys.argv[1], Path(sys.argv[2]), sys.argv[3], float(sys.argv[4]), sys.argv[5] == "1"
sys.path[:0] = [tree, tree + "/bench"]
import controller
assert Path(controller.__file__).resolve().is_relative_to(Path(tree).resolve()), controller.__file__
from controller.cosim.master import CoSimulation
from controller.cosim.scenario import Scenario
from controller.fmi.build import build_all
import bench_cosim
sc = Scenario.load("paper")
if build:
    build_all(fmus)
    print(json.dumps({}))
else:
    res = CoSimulation(fmus / "NpsAuvPlant.fmu", fmus / "PtnsmcController.fmu", sc.plant,
                       sc.controller_params(law), 0.01).run(seconds, progress=False)
    print(json.dumps({"fmu": res.meta["wall_s"], "lib": bench_cosim.inprocess(sc, law, seconds, 0.01)}))
"""


class OldTree:
    """The bench's loops at git revision ``rev``, run from an extracted copy of it."""

    def __init__(self, rev: str, tmp: Path, law: str, seconds: float):
        self.rev, self.law, self.seconds = rev, law, seconds
        self.tree, self.fmus = revision.extract(rev, tmp / "old"), tmp / "old-fmus"
        self._call(build=True)

    def _call(self, build=False) -> dict:
        proc = subprocess.run([sys.executable, "-c", _OLD_RUN, str(self.tree), str(self.fmus),
                               self.law, str(self.seconds), "1" if build else "0"],
                              cwd=self.tree, env=revision.env(self.tree), capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"revision {self.rev}: {proc.stderr[-2000:]}")
        return json.loads(proc.stdout.strip().splitlines()[-1])

    def run(self) -> dict:
        return self._call()


def inprocess(scenario, law, seconds, dt, oracle=False):
    from controller.cosim.inprocess import run_library_loop
    from controller.tracking import TrackingController
    from controller.vehicle.plant import Plant

    if oracle:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from plant_oracle import OraclePlant
        plant = OraclePlant(scenario.plant)
    else:
        plant = Plant(scenario.plant)
    ctl = TrackingController(scenario.controller_params(law))
    n = int(round(seconds / dt))
    keys = ["tau", "commands", "tau_ext", "alloc", "tau_achieved", "tau_d_hat", "eta_ref"]
    scalars = ["s_norm", "e_norm", "saturated", "alloc_residual", "fin_authority", "W_norm"]
    data = np.empty((n + 1, 31 + 6 * len(keys) + len(scalars)))

    def record(k, t, plant, out):
        row = (plant.eta + plant.nu + plant.nu_dot + [plant.speed] + plant.tau_dist + plant.act)
        for key in keys:
            row += out[key]
        row += [out[s] for s in scalars]
        data[k] = row

    t0 = time.perf_counter()
    run_library_loop(plant, ctl, dt, n, record)
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--law", default="ptnsmc")
    ap.add_argument("--vs", default=revision.BEFORE, help="git revision to compare with ('none': skip)")
    args = ap.parse_args(argv)

    from controller.cosim.master import CoSimulation
    from controller.cosim.scenario import Scenario
    from controller.fmi.build import build_all

    sc = Scenario.load("paper")
    dt = 0.01
    with tempfile.TemporaryDirectory() as tmp:
        fmus = Path(tmp)
        build_all(fmus)
        old = None
        if args.vs != "none":
            old = OldTree(args.vs, Path(tmp), args.law, args.seconds)
        fmu_times, lib_times, py_times, old_fmu, old_lib = [], [], [], [], []
        for _ in range(args.repeats):
            if old is not None:
                times = old.run()
                old_fmu.append(times["fmu"])
                old_lib.append(times["lib"])
            cs = CoSimulation(fmus / "NpsAuvPlant.fmu", fmus / "PtnsmcController.fmu", sc.plant,
                              sc.controller_params(args.law), dt)
            res = cs.run(args.seconds, progress=False)
            fmu_times.append(res.meta["wall_s"])
            lib_times.append(inprocess(sc, args.law, args.seconds, dt))
            py_times.append(inprocess(sc, args.law, args.seconds, dt, oracle=True))
        per = res.meta["us_per_step"]
    fmu, lib, py = min(fmu_times), min(lib_times), min(py_times)
    n = args.seconds / dt
    print(f"paper scenario, law {args.law}, dt = {dt} s, {args.seconds:g} s simulated, best of {args.repeats}")
    print(f"  FMU loop (FMPy master, 2 FMUs):   {args.seconds / fmu:6.1f} x real time  "
          f"({fmu / n * 1e6:6.1f} us/step; last run: plant {per['plant']:.1f}, controller "
          f"{per['controller']:.1f} us/step)")
    print(f"  in-process loop (library calls): {args.seconds / lib:6.1f} x real time  "
          f"({lib / n * 1e6:6.1f} us/step)")
    print(f"  in-process, Python oracle plant: {args.seconds / py:6.1f} x real time  "
          f"({py / n * 1e6:6.1f} us/step): the native plant's loop is {py / lib:.2f}x faster")
    print(f"  FMU loop / in-process:           {fmu / lib:6.2f}")
    print(f"  Python-plant FMU loop, estimated (FMU loop + oracle plant - native plant per step): "
          f"{args.seconds / (fmu + py - lib):6.1f} x real time; native / Python {(fmu + py - lib) / fmu:.2f}x")
    if old_fmu:
        of, ol = min(old_fmu), min(old_lib)
        what = " (before issues 18 and 20)" if args.vs == revision.BEFORE else ""
        print(f"  revision {args.vs}{what}, same run:")
        print(f"    FMU loop (its master, its FMUs): {args.seconds / of:6.1f} x real time  "
              f"({of / n * 1e6:6.1f} us/step); today's is {of / fmu:.2f}x faster")
        print(f"    in-process loop:                 {args.seconds / ol:6.1f} x real time  "
              f"({ol / n * 1e6:6.1f} us/step); today's is {ol / lib:.2f}x faster")
    print("targets: FMU loop >= 65x real time and >= 1.4x the Python-plant build; FMU / in-process <= 1.3;"
          " issue 20: FMU loop >= 100x real time")


if __name__ == "__main__":
    main()
