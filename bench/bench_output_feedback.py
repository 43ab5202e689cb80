"""Output feedback: what losing the velocity sensors costs, by position-fix grade (issue 4).

The paper scenario (0.5 m/s current, +15 % added mass, +20 % damping; PTNSMC, 90 s, RMSE
from t = 60 s) with the full sensor suite and with position + attitude + depth only (no
DVL, no gyro), for several position fixes (the observer is told the fix's sigma) and
observer variants, over seeds. Prints the per-axis tracking RMSE and the ratio
no-velocity / full of the position RMSE (DESIGN §6 asks for <= 2x).

The "ideal plant" rows remove the current and the model error from the plant (what is left
is the nominal model's own simplifications: linear damping, the paper's C), to show that
the penalty of an acoustic fix does not come from the scenario's uncertainty.

    python bench/bench_output_feedback.py [--seeds 3] [--workers 2] [--quick]
"""
from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: name -> (sigma m, rate Hz)
FIXES = {
    "USBL 0.5 m @ 1 Hz (default)": (0.5, 1.0),
    "LBL 0.1 m @ 1 Hz": (0.1, 1.0),
    "GNSS RTK 0.05 m @ 5 Hz": (0.05, 5.0),
    "GNSS RTK 0.02 m @ 10 Hz": (0.02, 10.0),
}
VARIANTS = {
    "ukf_dist + current": {"observer": "ukf_dist", "obs_current": 1},
    "ukf_dist": {"observer": "ukf_dist", "obs_current": 0},
    "ukf": {"observer": "ukf"},
    "ukf, kinematic q": {"observer": "ukf", "obs_q_vel": 0.5, "obs_q_rate": 0.5},
}
NO_VELOCITY = {"vel_enabled": 0, "rate_enabled": 0}
IDEAL_PLANT = {"current_speed": 0.0, "added_mass_scale": 1.0, "damping_scale": 1.0}


def run_case(case):
    """One closed-loop run; returns the per-axis RMSE (6) or the error message."""
    from controller.cosim.inprocess import tracking_rmse
    from controller.cosim.scenario import Scenario
    from controller.tracking import TrackingController
    from controller.vehicle.plant import Plant

    fix, variant, reduced, ideal, seed = case
    sigma, rate = FIXES[fix]
    sc = Scenario.load("paper")
    plant = {**sc.plant, "eta0[1]": 1.0, "eta0[2]": 2.0, "eta0[3]": 1.0, "eta0[6]": 0.1,
             "sensor_seed": seed, "pos_rate": rate,
             **{f"pos_noise[{i}]": sigma for i in (1, 2, 3)},
             **(NO_VELOCITY if reduced else {}), **(IDEAL_PLANT if ideal else {})}
    # nn_s_norm 0 as every output-feedback configuration (docs/observers.md, "Demand caps
    # on an estimate").
    ctl = {**sc.controller_params("ptnsmc"), "nn_s_norm": 0.0, **VARIANTS[variant], "nn_seed": seed,
           **{f"obs_r_pos[{i}]": sigma for i in (1, 2, 3)}}
    try:
        return case, tracking_rmse(Plant(plant), TrackingController(ctl), 0.01, 90.0, 60.0)
    except Exception as exc:       # a diverging variant is a result, not a crash of the bench
        return case, f"{type(exc).__name__}: {exc}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="UKF+dist+current only")
    args = ap.parse_args(argv)
    variants = ["ukf_dist + current"] if args.quick else list(VARIANTS)
    cases = [(fix, var, red, False, seed) for fix in FIXES for var in variants
             for red in (False, True) for seed in range(args.seeds)]
    cases += [(fix, "ukf_dist + current", red, True, seed) for fix in list(FIXES)[:2]
              for red in (False, True) for seed in range(args.seeds)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        results = dict(pool.map(run_case, cases))
    wall = time.perf_counter() - t0

    print(f"output feedback, paper scenario, {args.seeds} seeds, {len(cases)} runs, {wall:.0f} s wall")
    print("RMSE from t = 60 s, mean over seeds: x y z (m), phi theta psi (deg); ratio = "
          "no-velocity / full position RMSE per seed (min..max)")
    print(f"{'position fix':30s} {'observer':20s} {'sensors':8s} "
          f"{'x':>7s} {'y':>7s} {'z':>7s} {'phi':>6s} {'theta':>6s} {'psi':>6s} {'pos':>7s}  ratio")
    keys = sorted({c[:4] for c in cases}, key=lambda k: (k[3], list(FIXES).index(k[0]),
                                                         list(VARIANTS).index(k[1]), k[2]))
    for fix, var, red, ideal in keys:
        runs = [results[(fix, var, red, ideal, s)] for s in range(args.seeds)]
        label = fix + (" ideal plant" if ideal else "")
        if any(isinstance(r, str) for r in runs):
            failed = sum(isinstance(r, str) for r in runs)
            msg = next(r for r in runs if isinstance(r, str))
            print(f"{label:30s} {var:20s} {'no vel' if red else 'full':8s} {failed} of "
                  f"{len(runs)} runs failed: {msg[:70]}")
            continue
        rm = np.mean(runs, axis=0)
        pos = [float(np.sqrt(np.sum(r[:3] ** 2))) for r in runs]
        ratio = ""
        if red:
            full = [results[(fix, var, False, ideal, s)] for s in range(args.seeds)]
            if not any(isinstance(r, str) for r in full):
                q = [p / float(np.sqrt(np.sum(f[:3] ** 2))) for p, f in zip(pos, full)]
                ratio = f"{np.mean(q):5.2f} ({min(q):.2f}..{max(q):.2f})"
        deg = np.degrees(rm[3:])
        print(f"{label:30s} {var:20s} {'no vel' if red else 'full':8s} "
              f"{rm[0]:7.4f} {rm[1]:7.4f} {rm[2]:7.4f} {deg[0]:6.3f} {deg[1]:6.3f} {deg[2]:6.3f} "
              f"{np.mean(pos):7.4f}  {ratio}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
