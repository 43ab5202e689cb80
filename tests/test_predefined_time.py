"""The headline evidence of DESIGN §5 in closed loop with the truth plant."""
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from controller.cosim.inprocess import run_library_loop
from controller.cosim.metrics import settling_time
from controller.cosim.montecarlo import draw_cases, run_case
from controller.cosim.scenario import Scenario
from controller.tracking import TrackingController
from controller.vehicle.plant import Plant

N_RUNS = 50


def _case(i_case):
    i, case = i_case
    return i, run_case(Scenario.load("montecarlo"), case)


def test_bound_holds_for_random_initial_conditions():
    """>= 50 seeded runs: unbounded wrench, 0.5 m/s current, +-20 % model uncertainty,
    positions within +-50 m, angles within +-30 deg, random velocities: ||e|| (weighted)
    enters the settling band by T2 + T in every run."""
    cases = draw_cases(N_RUNS, seed=2023)
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = dict(pool.map(_case, enumerate(cases)))
    failures = {i: r for i, r in results.items() if not r["within_bound"]}
    assert not failures, failures
    times = [r["settling_time_s"] for r in results.values()]
    bound = results[0]["bound_s"]
    assert max(times) <= bound
    # The initial errors really were large (weighted r0 up to ~2) and the runs not trivial.
    assert max(r["r0"] for r in results.values()) > 1.5 and min(times) > 10.0


def _settle(law, x_offset, stop=70.0, dt=0.02):
    sc = Scenario.load("paper")
    plant = Plant({**sc.plant, "eta0[1]": x_offset, "eta0[2]": 0.0, "eta0[3]": 0.0})
    n = int(stop / dt)
    e = np.empty(n + 1)
    run_library_loop(plant, TrackingController(sc.controller_params(law)), dt, n,
                     lambda k, t, p, out: e.__setitem__(k, out["e_norm"]))
    return settling_time(dt * np.arange(n + 1), e, sc.settling_band)


def test_finite_time_settling_grows_with_initial_error():
    """The contrast of the comparison: FTSMC's settling time depends on the initial error,
    PTNSMC's stays within T2 + T whatever it is."""
    offsets = (2.0, 10.0, 40.0)
    ft = [_settle("ftsmc", x) for x in offsets]
    assert ft[0] < ft[1] < ft[2]
    pt = [_settle("ptnsmc", x) for x in offsets]
    assert max(pt) <= 50.0


def test_network_weights_stay_bounded_over_a_long_run():
    """sigma-modification: ||W_hat|| reaches a plateau in a 600 s run with a sea state."""
    sc = Scenario.load("paper")
    plant = Plant({**sc.plant, "disturbance_level": 1.0, "disturbance_seed": 4})
    ctl = TrackingController(sc.controller_params("ptnsmc"))
    dt, n = 0.02, 30000
    w = np.empty(n + 1)
    out = run_library_loop(plant, ctl, dt, n, lambda k, t, p, o: w.__setitem__(k, o["W_norm"]))
    w = w[:n]
    first, second = w[: n // 2].max(), w[n // 2:].max()
    assert np.all(np.isfinite(w))
    assert second <= 1.2 * first
    assert out["e_norm"] < 0.05           # and it still tracks at the end
