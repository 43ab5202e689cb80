"""Controller costs (issues 9 and 12): the controller step, the first-step feasibility check,
the event trigger, and the Monte Carlo's per-start cost.

* controller step (paper design, 2000 seeded states, best of 5): the paper's law without
  demand bounding, the demand-bounded law (target <= 1.2x the former; issue 20: <= 50 us), and
  with the relative event trigger (target: the trigger <= 5 % of a step); each beside the
  same step of the frozen pre-issue-20 code (tests/controller_oracle), timed in turn;
* feasibility check at the first step: one T, and the T_mode = auto search (target <= 50 ms
  per start), over 50 starts of the Monte Carlo draw;
* ``--montecarlo N``: ``ptnsmc montecarlo paper --n N --law ptnsmc`` on 2 workers, wall time
  and per-start cost (target: 500 starts in <= 10 min);
* ``--callgrind``: the three step variants counted in instructions by valgrind (repeatable on
  a loaded machine, where wall-clock ratios are not): 1000 steps minus 0 steps, per step;
* ``--vs REV``: the same step costs (and counts) of git revision REV's controller, its tree
  extracted (``git archive``) and run by this file in a subprocess per repeat, interleaved
  with today's, so that before and after see the same moments of a shared machine.

    python bench/bench_controller.py [--montecarlo 500] [--callgrind] [--vs REV]
"""
from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


ORACLE = Path(__file__).resolve().parents[1] / "tests" / "controller_oracle"


def oracle_controller():
    """TrackingController of the frozen pre-issue-20 copy (tests/controller_oracle), or None."""
    import importlib.util
    path = ORACLE / "loader.py"
    if not path.exists():
        return None
    spec = importlib.util.spec_from_file_location("_controller_oracle_loader", path)
    loader = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(loader)
    return loader.load().tracking.TrackingController


def step_cost(params, n=2000, repeats=5, cls=None):
    """Best of ``repeats`` mean step costs (us) over n seeded states; ``cls`` may be a list of
    controller classes, timed in turn within each repeat (a list of costs is returned), so that
    before and after see the same moments of a shared machine."""
    from controller.tracking import TrackingController
    classes = cls if isinstance(cls, (list, tuple)) else [cls or TrackingController]
    rng = np.random.default_rng(0)
    etas = [np.r_[rng.normal(size=3) * 5, rng.normal(size=3) * 0.1] for _ in range(n)]
    nus = [rng.normal(size=6) * 0.3 for _ in range(n)]
    best = [float("inf")] * len(classes)
    for _ in range(repeats):
        for i, klass in enumerate(classes):
            ctl = klass(params)
            ctl.step(0.0, 0.01, etas[0], nus[0])          # the first step runs the check: not timed
            t0 = time.perf_counter()
            for k in range(1, n):
                ctl.step(0.01 * k, 0.01, etas[k], nus[k])
            best[i] = min(best[i], (time.perf_counter() - t0) / (n - 1))
    costs = [b * 1e6 for b in best]
    return costs if isinstance(cls, (list, tuple)) else costs[0]


VARIANTS = {"unbounded": {"demand_bounding": "off"}, "bounded": {},
            "relative trigger": {"trigger": "relative", "et_delta": 0.2, "et_m": 0.02}}


#: States drawn for every count (0 steps too), so that the difference counts the steps alone.
CALLGRIND_STATES = 1000


def _steps_only(variant: str, n: int) -> None:
    """The body that valgrind counts: build, first step, then n seeded steps (the states are
    drawn before, CALLGRIND_STATES of them whatever n, so n steps minus 0 is the steps' cost)."""
    from controller.cosim.scenario import Scenario
    from controller.tracking import TrackingController
    sc = Scenario.load("paper")
    ctl = TrackingController({**sc.controller_params("ptnsmc"), "report_allocation": "on",
                              **VARIANTS[variant]})
    rng = np.random.default_rng(0)
    states = [(np.r_[rng.normal(size=3) * 5, rng.normal(size=3) * 0.1], rng.normal(size=6) * 0.3)
              for _ in range(max(n, CALLGRIND_STATES) + 1)]
    for k in range(n + 1):
        ctl.step(0.01 * k, 0.01, *states[k])


def _tree_args(tree) -> list:
    return [] if tree is None else ["--_tree", str(tree)]


def instructions(variant: str, n: int = 1000, tree=None) -> float:
    """Instructions per controller step (callgrind), or nan without valgrind; ``tree``: the
    controller package of that directory instead of this file's (--vs)."""
    if shutil.which("valgrind") is None:
        return float("nan")
    counts = []
    for steps in (0, n):
        with tempfile.TemporaryDirectory() as tmp:
            proc = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/cg",
                                   sys.executable, __file__, "--_variant", variant, "--_steps",
                                   str(steps), *_tree_args(tree)], capture_output=True, text=True,
                                  # One BLAS thread: OpenBLAS's idle worker threads
                                  # otherwise add a varying count (+-20 000 a step).
                                  env={**os.environ, "PYTHONHASHSEED": "0",
                                       "OPENBLAS_NUM_THREADS": "1"})
        counts.append(int(re.search(r"Collected : (\d+)", proc.stderr).group(1)))
    return (counts[1] - counts[0]) / n


def _time_variant(variant: str) -> None:
    """One round of step_cost for a variant (--vs): prints the mean step in us."""
    from controller.cosim.scenario import Scenario
    sc = Scenario.load("paper")
    params = {**sc.controller_params("ptnsmc"), "report_allocation": "on", **VARIANTS[variant]}
    print(step_cost(params, repeats=1))


def _versus(rev: str, callgrind: bool, repeats: int = 5) -> int:
    """Step costs of today's controller and of revision ``rev``'s, interleaved: per repeat one
    subprocess round of each (best of ``repeats``); with ``callgrind`` their counts too."""
    import revision
    import controller
    today = Path(controller.__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        old = revision.extract(rev, Path(tmp) / "old")
        for variant in VARIANTS:
            best = {"today": math.inf, rev: math.inf}
            for _ in range(repeats):
                for name, tree in (("today", today), (rev, old)):
                    out = subprocess.run([sys.executable, __file__, "--_time", variant, "--_tree",
                                          str(tree)], capture_output=True, text=True, check=True)
                    best[name] = min(best[name], float(out.stdout.strip().splitlines()[-1]))
            line = (f"controller step, {variant}: {best['today']:.1f} us today, {best[rev]:.1f} us at "
                    f"{rev} ({best[rev] / best['today']:.2f}x)")
            if callgrind:
                a, b = instructions(variant, tree=today), instructions(variant, tree=old)
                line += f"; instructions per step {a:,.0f} today, {b:,.0f} at {rev} ({b / a:.3f}x)"
            print(line, flush=True)
    return 0


def check_cost(params, starts, repeats=3):
    """(median, max) over the starts of the first step's cost in ms, each start the best of
    ``repeats`` fresh controllers (as step_cost: the cost, not this VM's scheduling hiccups;
    a single timing per start varied by 50 % between runs here)."""
    from controller.tracking import TrackingController
    from controller.vehicle.plant import Plant
    times = []
    for start in starts:
        plant = Plant(start)
        best = math.inf
        for _ in range(repeats):
            ctl = TrackingController(params)
            t0 = time.perf_counter()
            ctl.step(0.0, 0.01, plant.eta, plant.nu)
            best = min(best, time.perf_counter() - t0)
        times.append(best)
    return 1e3 * statistics.median(times), 1e3 * max(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--montecarlo", type=int, default=0, help="also time a Monte Carlo of N starts")
    ap.add_argument("--callgrind", action="store_true", help="also count instructions per step")
    ap.add_argument("--steps-only", action="store_true", help="only the step costs (no check)")
    ap.add_argument("--vs", help="git revision whose controller step to time beside today's")
    ap.add_argument("--_variant", help=argparse.SUPPRESS)
    ap.add_argument("--_steps", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--_tree", help=argparse.SUPPRESS)
    ap.add_argument("--_time", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args._tree:                    # another revision's package first (--vs)
        sys.path.insert(0, args._tree)
    if args._variant:
        _steps_only(args._variant, args._steps)
        return 0
    if args._time:
        _time_variant(args._time)
        return 0
    if args.vs:
        return _versus(args.vs, args.callgrind)
    from controller.cosim.montecarlo import draw_start
    from controller.cosim.scenario import Scenario

    from controller.tracking import TrackingController
    sc = Scenario.load("paper")
    base = {**sc.controller_params("ptnsmc"), "report_allocation": "on"}
    old = oracle_controller()
    classes = [TrackingController] + ([old] if old is not None else [])

    def cost(params):
        costs = step_cost(params, cls=classes)
        return costs[0], (costs[1] if len(costs) > 1 else math.nan)

    def before(new, prev):
        return "" if math.isnan(prev) else f" (before, the oracle: {prev:.1f} us; {prev / new:.2f}x faster)"

    unbounded, unbounded0 = cost({**base, "demand_bounding": "off"})
    bounded, bounded0 = cost(base)
    triggered, triggered0 = cost({**base, "trigger": "relative", "et_delta": 0.2, "et_m": 0.02})
    print(f"controller step, paper law without demand bounding: {unbounded:.1f} us"
          + before(unbounded, unbounded0))
    print(f"controller step, demand-bounded (the README's design): {bounded:.1f} us "
          f"({bounded / unbounded:.2f}x; target <= 1.2x; issue 20: <= 50 us)" + before(bounded, bounded0))
    print(f"controller step with the relative trigger: {triggered:.1f} us "
          f"(trigger {100 * (triggered - bounded) / bounded:+.1f} % of a step; target <= 5 %)"
          + before(triggered, triggered0))
    no_alloc, no_alloc0 = cost({**base, "report_allocation": "off"})
    print(f"controller step without the reporting allocation (Monte Carlo): {no_alloc:.1f} us"
          + before(no_alloc, no_alloc0))
    if args.steps_only:
        return 0
    starts = [{**sc.plant, **draw_start(2023, i)} for i in range(50)]
    med, top = check_cost(base, starts)
    print(f"first-step feasibility check, one T, 50 starts: median {med:.1f} ms, max {top:.1f} ms "
          "(target <= 50 ms)")
    med, top = check_cost({**base, "T_mode": "auto"}, starts)
    print(f"first-step feasibility check, T_mode = auto, 50 starts: median {med:.1f} ms, max "
          f"{top:.1f} ms (target <= 50 ms)")
    if args.callgrind:
        counts = {name: instructions(name) for name in VARIANTS}
        b, u, tr = counts["bounded"], counts["unbounded"], counts["relative trigger"]
        print(f"instructions per step (callgrind): unbounded {u:,.0f}, demand-bounded {b:,.0f} "
              f"({b / u:.3f}x), relative trigger {tr:,.0f} (trigger {100 * (tr - b) / b:+.1f} %)")
    if args.montecarlo:
        from controller.cosim.montecarlo import run_montecarlo
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            s = run_montecarlo("paper", Path(tmp), n=args.montecarlo, seed=2023, laws=["ptnsmc"],
                               workers=2, progress=False, rerun_rejected=False)
            wall = time.perf_counter() - t0
        m = s["laws"]["ptnsmc"]
        print(f"Monte Carlo, paper, {args.montecarlo} starts, PTNSMC, 2 workers: {wall:.0f} s "
              f"({s['per_start_s']:.2f} s per start in a worker); {m['crashed']} crashed, "
              f"{m['feasible']} feasible, {m['within_bound_feasible']} of them within the bound "
              "(target 500 in <= 600 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
