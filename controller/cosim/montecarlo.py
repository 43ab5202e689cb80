"""Monte Carlo of the predefined-time guarantee (``ptnsmc montecarlo``; seeded, resumable).

Every start is drawn from its own seed (``numpy.random.SeedSequence([seed, index])``), so
start i is the same whatever ``n`` is: the first 50 starts of ``--seed 2023`` are those of
the 500-start run. A start: position within +-radius of the reference's start in x, y and
depth (reflected at 1 m, so always below the surface; z down), angles within +-angles, body
velocities within +-speed_range and +-rate_range of the scenario's own nu0, a current of 0
to ``current`` m/s in a random direction, and added-mass and damping scales within
1 +- ``uncertainty``. A scenario may declare its own ranges (key ``montecarlo``: the fin
scenario's vehicle cruises at 1.3 m/s and draws small errors); the command line overrides
them. Each start runs in process
(controller.cosim.inprocess) for every law of the scenario; the runs go through the
studies' executor (local process pool or Dask) and are appended to ``results.jsonl`` as they
finish, so a re-run resumes.

Outputs in OUT: ``montecarlo.json`` (per law: ``n``, ``crashed`` (runs that ended with any
error), ``not_settled`` (ran to the horizon without settling), ``feasible`` (starts the
feasibility check accepted at the first step), ``within_bound``, ``within_bound_feasible``,
``max_settling_over_bound``, the one-sided 95 % Clopper-Pearson upper bounds of the crash
rate and of the failure rate among feasible starts, the reasons of the rejections, and the
false rejections: rejected starts run again *without* demand bounding that settle within
the bound anyway), ``guaranteed_late`` (accepted at the first step, late on the true state),
``settling_on``, ``starts.csv`` (one row per start and law), and ``settling.png``
(settling time against the initial error, PTNSMC against the finite-time baseline).

What the settling is measured on (``settling_on``, top level and per law): ``state`` when the
law acts on the true state (no observer: the controller's own ``e_norm``), ``true_state``
when an observer runs: then the plant's true pose against the reference
(``TrackingController.error_norm``), the estimate's own figures beside it (``estimate``). A named
sensor suite (``sensors``, ``--sensors``) replaces the scenario's.

A surface vessel (the Otter, ``plant_fmu: otter``) declares ``planar: true`` in its
``montecarlo`` draw: the same random numbers are drawn (start i is the same start), and the
start is then put on the surface, level: z = the reference's depth, roll = pitch = 0, heave,
roll and pitch rates 0. ``current_min`` (default 0) makes the current's speed uniform in
[current_min, current] (the Otter's 0.3 m/s current: both 0.3).
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import time
from collections import Counter
from pathlib import Path

import numpy as np

from ..params import ParamSet
from .inprocess import run_library_loop
from .metrics import settling_time
from .scenario import Scenario

#: Draw ranges of a start unless the scenario or the command line says otherwise.
DRAW_DEFAULTS = {"radius": 50.0, "angles_deg": 30.0, "speed_range": 1.0, "rate_range": 0.1,
                 "current": 0.5, "uncertainty": 0.2}


def draw_start(seed: int, index: int, radius: float = 50.0, angles_deg: float = 30.0,
               current: float = 0.5, uncertainty: float = 0.2, origin=(0.0, 0.0, 0.0),
               speed_range: float = 1.0, rate_range: float = 0.1, nu_center=(0.0,) * 6,
               planar: bool = False, current_min: float = 0.0) -> dict:
    """Plant parameters of start ``index`` of seed ``seed`` (module docstring)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))
    x, y = rng.uniform(-radius, radius, 2) + np.asarray(origin[:2], dtype=float)
    z = abs(float(origin[2]) + rng.uniform(-radius, radius) - 1.0) + 1.0   # reflected at 1 m
    ang = rng.uniform(-1.0, 1.0, 3) * math.radians(angles_deg)
    nu0 = np.asarray(nu_center, dtype=float) + np.r_[rng.uniform(-speed_range, speed_range, 3),
                                                     rng.uniform(-rate_range, rate_range, 3)]
    eta0 = np.r_[x, y, z, ang]
    if planar:              # on the surface, level (the same draws: start i stays start i)
        eta0[2], eta0[3], eta0[4] = float(origin[2]), 0.0, 0.0
        nu0[2], nu0[3], nu0[4] = 0.0, 0.0, 0.0
    start = {f"eta0[{i + 1}]": float(eta0[i]) for i in range(6)}
    start.update({f"nu0[{i + 1}]": float(nu0[i]) for i in range(6)})
    start.update(current_speed=float(rng.uniform(current_min, current)),
                 current_direction=float(rng.uniform(0.0, 2.0 * math.pi)),
                 added_mass_scale=float(rng.uniform(1.0 - uncertainty, 1.0 + uncertainty)),
                 damping_scale=float(rng.uniform(1.0 - uncertainty, 1.0 + uncertainty)))
    return start


def scenario_start(scenario: Scenario, seed: int, index: int, radius: float | None = None,
                   angles_deg: float | None = None) -> dict:
    """Start ``index`` of ``seed`` as ``ptnsmc montecarlo SCENARIO`` draws it (the scenario's
    draw ranges, its reference's origin and its initial body velocity as the centre)."""
    draw = {**DRAW_DEFAULTS, **scenario.montecarlo}
    c = scenario.controller
    origin = (c.get("traj_x0", 0.0), c.get("traj_y0", 0.0), c.get("traj_z0", 0.0))
    nu_center = [float(scenario.plant.get(f"nu0[{i + 1}]", 0.0)) for i in range(6)]
    return draw_start(seed, index, draw["radius"] if radius is None else radius,
                      draw["angles_deg"] if angles_deg is None else angles_deg, draw["current"],
                      draw["uncertainty"], origin, draw["speed_range"], draw["rate_range"], nu_center,
                      bool(draw.get("planar", False)), float(draw.get("current_min", 0.0)))


def draw_cases(n: int, seed: int, **kwargs) -> list[dict]:
    """Starts 0 .. n-1 of ``seed`` (see :func:`draw_start`)."""
    return [draw_start(seed, i, **kwargs) for i in range(n)]


def run_case(scenario: Scenario, start: dict, law: str = "ptnsmc", overrides: dict | None = None,
             stop_time: float | None = None) -> dict:
    """One closed loop in process; never raises (an error is the row's ``error``).

    The settling is measured on the true state (``settling_on``): the controller's own
    ``e_norm`` when it acts on the true state (no observer), else ``TrackingController.error_norm`` of
    the plant's pose into the promise's band (the scenario's plus the controller's
    ``estimate_band``, ``band_true``; into the scenario's own: ``settling_time_strict_s``),
    with the estimate's settling beside it (``*_estimate`` keys)."""
    from ..tracking import CONTROLLER_PARAMETERS, TrackingController

    # The allocation outputs are not part of a Monte Carlo row: do not compute them.
    params = {"report_allocation": "off", **scenario.controller_params(law), **(overrides or {})}
    dt = scenario.step
    horizon = stop_time or scenario.stop_time
    n = int(round(horizon / dt))
    e = np.full(n + 1, math.inf)
    e_hat = None            # the estimate's error, when an observer runs
    peak = {"speed": 0.0, "tau": [0.0] * 6, "capped": 0, "roll": 0.0, "pitch": 0.0}
    row = {"law": law, "error": None}
    t0 = time.perf_counter()
    ctl = None

    def record(k, _t, plant, out):
        if e_hat is None:
            e[k] = out["e_norm"]
        else:
            e_hat[k] = out["e_norm"]
            e[k] = ctl.error_norm(plant.eta)
        peak["speed"] = max(peak["speed"], plant.speed)
        # the true attitude the run reaches, against the envelope its bound assumed (issue 16)
        eta = plant.eta
        roll, pitch = abs(math.remainder(eta[3], 2.0 * math.pi)), abs(math.remainder(eta[4], 2.0 * math.pi))
        if roll > peak["roll"]:
            peak["roll"] = roll
        if pitch > peak["pitch"]:
            peak["pitch"] = pitch
        # np.maximum(peak, |tau|) in floats (a NaN, once seen, stays: p != p keeps it)
        peak["tau"] = [p if (p >= a or p != p) else a
                       for p, a in zip(peak["tau"], map(abs, out["tau"]))]
        peak["capped"] += out["capped"] > 0.0

    try:
        plant = scenario.plant_class()({**scenario.plant, **start})
        ctl = TrackingController(params)
        if ctl.observer is not None:
            e_hat = np.full(n + 1, math.inf)
        run_library_loop(plant, ctl, dt, n, record)
    except Exception as exc:  # recorded: a crash is a result of the Monte Carlo
        row["error"] = f"{type(exc).__name__}: {exc}"
    t = dt * np.arange(n + 1)
    band = scenario.settling_band
    # With an observer the promise is on the true error, into the band widened by the
    # estimate's ultimate bound (estimate_bound.py): that is what settling_time_s measures;
    # the scenario's own band on the true error is beside it (settling_time_strict_s).
    widen = float(ctl.out.get("estimate_band", 0.0)) if (ctl is not None and e_hat is not None) else 0.0
    ts = settling_time(t, e, band + widen) if row["error"] is None else math.inf
    ps = ParamSet(CONTROLLER_PARAMETERS, params)
    report = (ctl.feasibility if ctl is not None else None) or {}
    bound = ctl.out["bound_s"] if (ctl is not None and ps["law"] == "ptnsmc") else None

    def final(x):
        return float(x[np.isfinite(x)][-1]) if np.isfinite(x).any() else None

    row.update({
        "settling_on": "true_state" if ps["observer"] != "none" else "state",
        "horizon_s": horizon,
        "r0": float(e[0]) if math.isfinite(e[0]) else None,
        "settling_time_s": ts if math.isfinite(ts) else None,
        "bound_s": bound,
        "within_bound": bool(bound is not None and math.isfinite(ts) and ts <= bound),
        "settled": bool(math.isfinite(ts)),
        "feasible": report.get("feasible"),
        "predicted_settling_s": report.get("predicted_settling_s"),
        "T_used": report.get("T_s"),
        "T2_used": report.get("T2_s"),
        "reason": (report.get("reasons") or [""])[0] if report else "",
        "peak_speed_m_s": peak["speed"],
        "peak_roll_deg": math.degrees(peak["roll"]),
        "peak_pitch_deg": math.degrees(peak["pitch"]),
        "att_envelope_deg": math.degrees(ps["att_envelope"]),
        "envelope_check": ps["envelope_check"],
        "peak_tau": peak["tau"],
        "capped_fraction": peak["capped"] / (n + 1),
        "final_e_norm": final(e),
        "wall_s": time.perf_counter() - t0,
    })
    if e_hat is not None:
        ts_hat = settling_time(t, e_hat, band) if row["error"] is None else math.inf
        ts_strict = settling_time(t, e, band) if row["error"] is None else math.inf
        row.update({
            "band_true": band + widen,
            "settling_time_strict_s": ts_strict if math.isfinite(ts_strict) else None,
            "r0_estimate": float(e_hat[0]) if math.isfinite(e_hat[0]) else None,
            "settling_time_estimate_s": ts_hat if math.isfinite(ts_hat) else None,
            "within_bound_estimate": bool(bound is not None and math.isfinite(ts_hat) and ts_hat <= bound),
            "settled_estimate": bool(math.isfinite(ts_hat)),
            "final_e_norm_estimate": final(e_hat)})
    return row


def _task(task: dict, scenario_dict) -> dict:
    """Executor entry: one (start, law, variant) task; the scenario travels as ``shared``."""
    scenario = Scenario.from_dict(scenario_dict["data"], source=scenario_dict["source"])
    row = run_case(scenario, task["start"], task["law"], task.get("overrides"), task.get("stop_time"))
    row.update(id=task["id"], index=task["index"], seed=task["seed"], variant=task["variant"])
    return row


def clopper_pearson_upper(failures: int, n: int, confidence: float = 0.95) -> float | None:
    """One-sided upper confidence bound of a binomial rate (0 of 500 -> 0.6 %)."""
    if n <= 0:
        return None
    if failures >= n:
        return 1.0
    from scipy.stats import beta
    return float(beta.ppf(confidence, failures + 1, n - failures))


def guaranteed_late(rows: list[dict], key: str = "settling_time_s") -> int:
    """Accepted at the first step (``feasible``: bound_guaranteed = 1) and settled after the
    bound, or not settled by a horizon that reaches past it: the broken promise. On the true
    state for ``settling_time_s`` (``settling_on``), on the estimate for ``..._estimate_s``."""
    late = 0
    for r in rows:
        if r["error"] or not r.get("feasible") or not r.get("bound_s"):
            continue
        ts = r.get(key)
        if ts is None:
            late += (r.get("horizon_s") or math.inf) >= r["bound_s"]
        else:
            late += ts > r["bound_s"]
    return late


def summarize(rows: list[dict]) -> dict:
    """The ``montecarlo.json`` entry of one law (module docstring)."""
    n = len(rows)
    crashed = [r for r in rows if r["error"]]
    ok = [r for r in rows if not r["error"]]
    feasible = [r for r in ok if r.get("feasible")]
    within = [r for r in ok if r["within_bound"]]
    within_f = [r for r in feasible if r["within_bound"]]
    ratios = [r["settling_time_s"] / r["bound_s"] for r in ok
              if r["settling_time_s"] is not None and r.get("bound_s")]
    ratios_f = [r["settling_time_s"] / r["bound_s"] for r in feasible
                if r["settling_time_s"] is not None and r.get("bound_s")]
    settled = [r["settling_time_s"] for r in ok if r["settling_time_s"] is not None]
    has_bound = any(r.get("bound_s") for r in rows)
    bases = sorted({r.get("settling_on", "state") for r in rows})
    out = {
        "settling_on": bases[0] if len(bases) == 1 else "mixed",
        "n": n, "crashed": len(crashed), "not_settled": sum(1 for r in ok if not r["settled"]),
        "crash_rate_upper95": clopper_pearson_upper(len(crashed), n),
        "settling_time_s": {"median": float(np.median(settled)) if settled else None,
                            "max": float(np.max(settled)) if settled else None},
        "errors": dict(Counter(r["error"].split(":")[0] for r in crashed)),
    }
    if has_bound:
        fails = len(feasible) - len(within_f)
        out.update({
            "feasible": len(feasible), "within_bound": len(within),
            "within_bound_feasible": len(within_f),
            "guaranteed_late": guaranteed_late(rows),
            # guaranteed runs whose true pitch (with envelope_check the roll is covered by the
            # bound: lambda over every roll) or, without it, roll or pitch left att_envelope
            "guaranteed_left_envelope": sum(1 for r in feasible if r.get("peak_pitch_deg") is not None and (
                r["peak_pitch_deg"] > r["att_envelope_deg"] or (
                    r.get("envelope_check") != "on" and r["peak_roll_deg"] > r["att_envelope_deg"]))),
            "max_settling_over_bound": float(max(ratios)) if ratios else None,
            "max_settling_over_bound_feasible": float(max(ratios_f)) if ratios_f else None,
            "failure_rate_feasible_upper95": clopper_pearson_upper(fails, len(feasible)),
            "rejections": dict(Counter(_reason_kind(r["reason"]) for r in ok if r.get("feasible") is False)),
            "prediction": prediction_summary(ok),
        })
    estimated = [r for r in ok if "settling_time_estimate_s" in r]
    if estimated:
        # The controller's own (estimated) error, beside the true state's figures above.
        est = [r["settling_time_estimate_s"] for r in estimated if r["settling_time_estimate_s"] is not None]
        ratios_e = [r["settling_time_estimate_s"] / r["bound_s"] for r in estimated
                    if r["settling_time_estimate_s"] is not None and r.get("bound_s")]
        out["estimate"] = {
            "n": len(estimated),
            "not_settled": sum(1 for r in estimated if not r["settled_estimate"]),
            "settling_time_s": {"median": float(np.median(est)) if est else None,
                                "max": float(np.max(est)) if est else None},
            "within_bound": sum(1 for r in estimated if r["within_bound_estimate"]),
            "within_bound_feasible": sum(1 for r in estimated
                                         if r.get("feasible") and r["within_bound_estimate"]),
            "guaranteed_late": guaranteed_late(estimated, "settling_time_estimate_s"),
            "max_settling_over_bound": float(max(ratios_e)) if ratios_e else None,
            "final_e_norm_max": max((r["final_e_norm_estimate"] for r in estimated
                                     if r["final_e_norm_estimate"] is not None), default=None)}
    return out


def prediction_summary(rows: list[dict]) -> dict | None:
    """How close the check's predicted settling time is to the measured one (its sharpness for
    the law it certifies, this run's plants): measured - predicted over the settled starts,
    and the rejected starts whose own demand-bounded run met the bound anyway."""
    pairs = [(r["settling_time_s"], r["predicted_settling_s"], r) for r in rows
             if r["settling_time_s"] is not None and r.get("predicted_settling_s") is not None
             and math.isfinite(r["predicted_settling_s"])]
    if not pairs:
        return None
    late = np.array([a - p for a, p, _ in pairs])
    rejected = [r for _, _, r in pairs if r.get("feasible") is False]
    over = [r["predicted_settling_s"] - r["bound_s"] for r in rejected if r.get("bound_s")]
    return {"n": len(pairs),
            "measured_minus_predicted_s": {"median": float(np.median(late)), "min": float(late.min()),
                                           "max": float(late.max())},
            "rejected": len(rejected),
            "rejected_within_bound_anyway": sum(1 for r in rejected if r["within_bound"]),
            "rejected_predicted_over_bound_s": [float(min(over)), float(max(over))] if over else None}


def _reason_kind(reason: str) -> str:
    """The rejection reason without its numbers, to count them."""
    for key in ("predicted settling", "attitude", "residual", "wrench demand", "propeller demand", "demand exceeds",
                "closing speed exceeds", "reaching phase does not end", "not finite", "lambda",
                "no T <="):
        if key in reason:
            return key
    return reason or "unknown"


def run_montecarlo(scenario_name: str, out: Path, n: int = 100, seed: int = 2023,
                   radius: float | None = None, angles_deg: float | None = None, laws=None,
                   stop_time: float | None = None, workers: int | None = None,
                   scheduler: str | None = None, client=None, rerun_rejected: bool = True,
                   progress: bool = True, overrides: dict | None = None,
                   sensors: str | None = None) -> dict:
    """Run (or resume) a Monte Carlo; returns the ``montecarlo.json`` content.

    ``overrides`` are controller parameters applied to every law (``--set NAME=VALUE``);
    ``sensors`` a named sensor suite replacing the scenario's (``--sensors SUITE``), applied
    before the overrides.
    """
    from ..studies import _load_done, run_logged

    scenario = Scenario.load(scenario_name)
    if sensors:
        scenario.use_sensors(sensors)
    if overrides:
        scenario.controller = {**scenario.controller, **overrides}
        scenario.laws = {k: {**v, **overrides} for k, v in scenario.laws.items()}
        scenario.validate()
    draw = {**DRAW_DEFAULTS, **scenario.montecarlo}
    if radius is not None:
        draw["radius"] = radius
    if angles_deg is not None:
        draw["angles_deg"] = angles_deg
    radius, angles_deg = draw["radius"], draw["angles_deg"]
    laws = list(laws or scenario.laws)
    unknown = set(laws) - set(scenario.laws)
    if unknown:
        raise ValueError(f"law(s) {', '.join(sorted(unknown))} not in scenario {scenario.name!r} "
                         f"(it has {', '.join(scenario.laws)})")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    starts = [scenario_start(scenario, seed, i, radius, angles_deg) for i in range(n)]
    shared = {"data": _scenario_data(scenario), "source": scenario.source}
    horizon = stop_time or scenario.stop_time

    def task(i, law, variant="design", overrides=None):
        # A named suite changes the runs: its tasks are others (none named: the ids as before).
        key = [draw, overrides or {}] + ([scenario.sensors] if scenario.sensors else [])
        tag = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:8]
        return {"id": f"{law}-{variant}-{seed}-{i}-{horizon:g}-{tag}",
                "index": i, "seed": seed, "law": law, "variant": variant, "start": starts[i],
                "overrides": overrides, "stop_time": horizon}

    log = out / "results.jsonl"
    done = _load_done(log)

    def execute(tasks, desc):
        return run_logged(_task, tasks, shared, log, done, desc, progress, scheduler, workers,
                          client)

    t0 = time.perf_counter()
    design = execute([task(i, law) for law in laws for i in range(n)], "montecarlo")
    by_law = {law: [r for r in design if r["law"] == law] for law in laws}
    summary = {"scenario": scenario.name, "seed": seed, "n": n, "radius_m": radius,
               "angles_deg": angles_deg, "draw": draw, "overrides": overrides or {},
               "sensors": scenario.sensors or None, "horizon_s": horizon, "laws": {}}
    rerun_rows = []
    for law, rows in by_law.items():
        entry = summarize(rows)
        rejected = [r["index"] for r in rows if r.get("feasible") is False and not r["error"]]
        if rerun_rejected and rejected and "feasible" in entry:
            again = execute([task(i, law, "unbounded", {"demand_bounding": "off"}) for i in rejected],
                            "rejected, unbounded")
            rerun_rows += again
            false = [r for r in again if r["within_bound"]]
            # A rerun that meets the bound only by flying faster than any demand-bounded start
            # of this run did is not a design the vehicle flies: counted apart.
            envelope = max((r["peak_speed_m_s"] for r in rows if not r["error"]), default=math.inf)
            flyable = [r for r in false if r["peak_speed_m_s"] <= envelope]
            entry["rejected_rerun_unbounded"] = {
                "n": len(again), "within_bound": len(false), "crashed": sum(1 for r in again if r["error"]),
                "not_settled": sum(1 for r in again if not r["error"] and not r["settled"]),
                "false_rejection_rate": len(false) / len(again),
                "speed_envelope_m_s": envelope,
                "within_bound_inside_envelope": len(flyable),
                "false_rejection_rate_inside_envelope": len(flyable) / len(again),
                "peak_speed_within_bound_m_s": ([min(r["peak_speed_m_s"] for r in false),
                                                  max(r["peak_speed_m_s"] for r in false)] if false else None)}
        summary["laws"][law] = entry
    bases = {entry["settling_on"] for entry in summary["laws"].values()}
    # What the settling figures were measured on: the true state in either case ("state": the
    # controller acted on it; "true_state": an observer ran, its estimate's figures beside).
    summary["settling_on"] = bases.pop() if len(bases) == 1 else "per law"
    summary["wall_s"] = time.perf_counter() - t0
    summary["per_start_s"] = float(np.mean([r["wall_s"] for r in design])) if design else None
    _write_starts(design + rerun_rows, out / "starts.csv")
    summary["figure"] = settling_figure(by_law, out / "settling.png")
    (out / "montecarlo.json").write_text(json.dumps(summary, indent=2, default=float))
    return summary


def _scenario_data(scenario: Scenario) -> dict:
    return {k: getattr(scenario, k) for k in ("name", "description", "stop_time", "step", "order",
                                              "settling_band", "rmse_from", "montecarlo", "plant",
                                              "controller", "laws", "sensors", "plant_fmu")}


def _write_starts(rows: list[dict], path: Path) -> None:
    columns = ["law", "variant", "seed", "index", "r0", "feasible", "settling_time_s", "bound_s",
               "within_bound", "settled", "predicted_settling_s", "T_used", "T2_used", "peak_speed_m_s", "peak_roll_deg", "peak_pitch_deg",
               *[f"peak_tau[{i + 1}]" for i in range(6)], "capped_fraction", "final_e_norm",
               "reason", "error", "settling_on", "settling_time_estimate_s", "within_bound_estimate",
               "final_e_norm_estimate"]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in sorted(rows, key=lambda r: (r["law"], r["variant"], r["index"])):
            peaks = r.get("peak_tau") or [None] * 6
            values = {**r, **{f"peak_tau[{i + 1}]": v for i, v in enumerate(peaks)}}
            w.writerow(["" if values.get(c) is None else values.get(c) for c in columns])


def settling_figure(by_law: dict, path: Path) -> str | None:
    """Settling time against the initial weighted error, one marker set per law."""
    from .plots import _pyplot
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    top = 0.0
    bounds = []
    for law, rows in by_law.items():
        ok = [r for r in rows if r["r0"] is not None]
        if not ok:
            continue
        r0 = [r["r0"] for r in ok]
        ts = [r["settling_time_s"] if r["settling_time_s"] is not None else math.nan for r in ok]
        top = max(top, np.nanmax(ts) if np.isfinite(ts).any() else 0.0)
        ax.plot(r0, ts, "o", ms=3, alpha=0.7, label=law)
        failed = [r["r0"] for r in ok if r["settling_time_s"] is None]
        if failed:
            ax.plot(failed, [0.0] * len(failed), "x", ms=5, label=f"{law}: did not settle")
        bounds += [r["bound_s"] for r in ok if r.get("bound_s")]
    if bounds:
        ax.axhline(max(bounds), color="grey", ls="--", lw=0.8, label="honest bound")
    ax.set_xlabel("initial error ||e(0)|| (weighted)")
    ax.set_ylabel("settling time (s)")
    ax.grid(True, alpha=0.4)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path)
