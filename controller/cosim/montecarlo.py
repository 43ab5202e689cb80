"""Monte Carlo of the predefined-time bound (seeded; library loop or FMU loop).

Initial conditions (DESIGN §5 evidence): positions uniform in +-50 m, angles in +-30 deg,
body velocities in +-1 m/s and +-0.1 rad/s, current direction uniform, added-mass and
damping scales uniform in [0.8, 1.2]. Each run reports whether ||e|| (weighted) entered
the settling band by T2 + T and stayed there.
"""
from __future__ import annotations

import math

import numpy as np

from ..params import ParamSet
from ..tracking import CONTROLLER_PARAMETERS, TrackingController
from ..vehicle.plant import Plant
from .inprocess import run_library_loop
from .metrics import settling_time
from .scenario import Scenario


def draw_cases(n: int, seed: int) -> list[dict]:
    """n seeded plant parameter sets (random initial state, current direction, uncertainty)."""
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(n):
        eta0 = np.r_[rng.uniform(-50, 50, 3), rng.uniform(-1, 1, 3) * math.radians(30)]
        nu0 = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-0.1, 0.1, 3)]
        case = {f"eta0[{i + 1}]": float(eta0[i]) for i in range(6)}
        case.update({f"nu0[{i + 1}]": float(nu0[i]) for i in range(6)})
        case.update(current_direction=float(rng.uniform(0, 2 * math.pi)),
                    added_mass_scale=float(rng.uniform(0.8, 1.2)),
                    damping_scale=float(rng.uniform(0.8, 1.2)))
        cases.append(case)
    return cases


def run_case(scenario: Scenario, case: dict, law: str = "ptnsmc") -> dict:
    """One closed loop with the library (plant + controller in process)."""
    plant = Plant({**scenario.plant, **case})
    params = scenario.controller_params(law)
    ctl = TrackingController(params)
    dt = scenario.step
    n = int(round(scenario.stop_time / dt))
    e = np.full(n + 1, math.inf)
    t = dt * np.arange(n + 1)
    error = None

    def record(k, _t, _plant, out):
        e[k] = out["e_norm"]

    try:
        run_library_loop(plant, ctl, dt, n, record)
    except (ValueError, ArithmeticError) as exc:
        error = f"{type(exc).__name__}: {exc}"
    ps = ParamSet(CONTROLLER_PARAMETERS, params)
    bound = ps["T2"] + ps["T_pre"]
    ts = settling_time(t, e, scenario.settling_band)
    return {"settling_time_s": ts, "bound_s": bound, "within_bound": bool(ts <= bound),
            "r0": float(e[0]), "error": error}
