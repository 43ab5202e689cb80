"""``ptnsmc``: the project's one command, with a subcommand per job."""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def _cmd_build_fmus(args) -> int:
    from .fmi.build import build_all
    for path in build_all(Path(args.out), args.only or None):
        print(path)
    return 0


def _cmd_plant_demo(args) -> int:
    from .cosim.plant_demo import run_plant_demo
    summary = run_plant_demo(Path(args.out), stop_time=args.stop_time, step=args.step)
    for key, value in summary.items():
        print(f"{key}: {value}")
    return 0


def _cmd_simulate(args) -> int:
    from .cosim.scenario import Scenario, run_scenario
    scenario = Scenario.load(args.scenario)
    if args.sensors:
        scenario.use_sensors(args.sensors)
    if args.stop_time:
        scenario.stop_time = args.stop_time
    if args.law:
        unknown = set(args.law) - set(scenario.laws)
        if unknown:
            raise ValueError(f"law(s) {', '.join(sorted(unknown))} not in the scenario "
                             f"(it has {', '.join(scenario.laws)})")
        scenario.laws = {k: v for k, v in scenario.laws.items() if k in args.law}
    summary = run_scenario(scenario, Path(args.out), Path(args.fmus) if args.fmus else None,
                           progress=None if not args.quiet else False)
    from .cosim.scenario import summary_table
    print(summary_table(summary))
    print(f"wrote {Path(args.out) / 'summary.json'}")
    return 0


def _cmd_feasibility(args) -> int:
    import json
    import math
    from .feasibility import check
    report = check(args.e0, args.Lambda, args.T, args.T2, args.a, args.c, args.d, args.k,
                   reference_velocity=args.reference_velocity,
                   initial_velocity=args.initial_velocity, v_max=args.v_max,
                   tau_max=args.tau_max, band=args.band, bounding=not args.no_bounding,
                   rate_max=args.rate_max, accel_max=args.accel_max,
                   uncertainty_mass=args.uncertainty, envelope_deg=args.envelope,
                   vehicle=args.vehicle)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"initial weighted error r0 = {report['r0_weighted']:.4g}; honest bound T2 / lambda + T = "
          f"{report['bound_s']:.2f} s (lambda = {report['lambda']:.3f})")
    print(f"predicted settling time {report['predicted_settling_s']:.2f} s (reaching "
          f"{report['reaching_s']:.2f} s, sliding {report['sliding_s']:.2f} s of which capped "
          f"closing {report['capped_sliding_s']:.2f} s)")
    print(f"peak speed demand {report['peak_speed_m_s']:.3g} m/s, residual {report['residual']:.3g} "
          f"(weighted, against lambda k = {report['lambda'] * args.k:.3g})")
    print("peak wrench demand [X Y Z K M N]: " + " ".join(f"{x:.4g}" for x in report["peak_wrench"]))
    print(f"feasible: {'yes' if report['feasible'] else 'no'}")
    for reason in report["reasons"]:
        print(f"  - {reason}")
    best = report.get("smallest_feasible_T_s")
    print("smallest feasible T: " + (f"{best:.4g} s" if best is not None and math.isfinite(best)
                                     else "none up to T_max"))
    return 0


def _cmd_study(args) -> int:
    from .studies import run_study
    summary = run_study(args.file, Path(args.out), scheduler=args.scheduler, workers=args.workers,
                        fmu_dir=Path(args.fmus) if args.fmus else None)
    print(f"{summary['cases']} cases ({summary['ran']} run, {summary['skipped']} already done, "
          f"{summary['failed']} failed) on the {summary['backend']} in {summary['wall_s']:.1f} s")
    print(f"table: {summary['table']}")
    if summary["plot"]:
        print(f"plots: {summary['plot']}")
    return 0


def _cmd_montecarlo(args) -> int:
    from .cosim.montecarlo import run_montecarlo
    overrides = {}
    for item in args.set or []:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--set takes NAME=VALUE, got {item!r}")
        try:
            overrides[name] = float(value)
        except ValueError:
            overrides[name] = value
    summary = run_montecarlo(args.scenario, Path(args.out), n=args.n, seed=args.seed,
                             radius=args.radius, angles_deg=args.angles, laws=args.law or None,
                             stop_time=args.stop_time, workers=args.workers,
                             scheduler=args.scheduler, rerun_rejected=not args.no_rerun,
                             progress=not args.quiet, overrides=overrides, sensors=args.sensors)
    if summary["sensors"]:
        print(f"sensor suite {summary['sensors']}; settling measured on the "
              + ("true state (an observer ran; the estimate's figures are in montecarlo.json)"
                 if summary["settling_on"] == "true_state" else f"{summary['settling_on']}"))
    for law, m in summary["laws"].items():
        line = (f"{law}: {m['n']} starts, {m['crashed']} crashed, {m['not_settled']} did not settle "
                f"by {summary['horizon_s']:g} s")
        if "feasible" in m:
            line += (f"; {m['feasible']} feasible, {m['within_bound_feasible']} of them within the "
                     f"bound, {m['within_bound']} within the bound in all, "
                     f"{m['guaranteed_late']} guaranteed but late, "
                     f"{m.get('guaranteed_left_envelope', 0)} guaranteed runs left the attitude envelope")
            ub = m["failure_rate_feasible_upper95"]
            if ub is not None:
                line += f" (failure rate < {100 * ub:.2g} % at 95 %)"
            rr = m.get("rejected_rerun_unbounded")
            if rr:
                line += (f"; rejected starts without demand bounding: {rr['within_bound']} of "
                         f"{rr['n']} within the bound, {rr['within_bound_inside_envelope']} of them "
                         f"no faster than {rr['speed_envelope_m_s']:.3g} m/s (the bounded starts' peak)")
            if m["rejections"]:
                line += "; rejections: " + ", ".join(f"{k} {v}" for k, v in m["rejections"].items())
            pr = m.get("prediction")
            if pr:
                d = pr["measured_minus_predicted_s"]
                line += (f"; measured - predicted settling: median {d['median']:+.1f} s, "
                         f"{d['min']:+.1f} to {d['max']:+.1f} s")
                if pr["rejected"]:
                    line += (f"; {pr['rejected_within_bound_anyway']} of {pr['rejected']} rejected "
                             "starts met the bound anyway")
        print(line)
    print(f"{summary['per_start_s']:.2f} s per start, {summary['wall_s']:.0f} s in all; wrote "
          f"{Path(args.out) / 'montecarlo.json'}")
    return 0


def _cmd_mission(args) -> int:
    from .mission_run import legs_table, run_mission
    summary = run_mission(args.mission, Path(args.out), Path(args.fmus) if args.fmus else None,
                          progress=None if not args.quiet else False, stop_time=args.stop_time,
                          echo=print)
    print(legs_table(summary), end="")
    tot = summary["totals"]
    print(f"{tot['guaranteed']} of {tot['legs']} legs guaranteed at their start, "
          f"{tot['guaranteed_in_window']} of them arrived in their window; {tot['declared_lost']} "
          f"guarantees withdrawn ({tot['declared_lost_restored']} restored); "
          f"{tot['guaranteed_at_arrival_in_window']} of the {tot['guaranteed_at_arrival']} legs "
          f"guaranteed at their arrival in their window, {tot['guaranteed_missed']} missed; "
          f"{tot['replans']} re-plans")
    print(f"wrote {Path(args.out) / 'mission.json'}")
    return 0


def _cmd_mission_montecarlo(args) -> int:
    from .mission_montecarlo import run_mission_montecarlo
    summary = run_mission_montecarlo(Path(args.out), n=args.n, seed=args.seed, workers=args.workers,
                                     progress=not args.quiet)
    s = summary["totals"]
    print(f"{summary['missions']} missions, {s['legs']} legs: {s['guaranteed']} guaranteed at their "
          f"start ({100 * s['guaranteed_share']:.1f} %), {s['guaranteed_in_window']} of them arrived "
          f"in their window; {s['declared_lost']} guarantees withdrawn (median "
          f"{s['declared_lead_median_s']} s before the deadline, {s['declared_lost_restored']} "
          f"restored later); {s['guaranteed_at_arrival_in_window']} of the "
          f"{s['guaranteed_at_arrival']} legs guaranteed at their arrival were in their window; "
          f"{s['guaranteed_missed']} guaranteed legs missed")
    print(f"{summary['wall_s']:.0f} s; wrote {Path(args.out) / 'missions.json'}")
    return 0


def _cmd_main(args) -> int:
    from .cosim.mainjob import run_main_job
    run_main_job(Path(args.out))
    return 0


def _sensors_option(p) -> None:
    from .vehicle.sensors import SENSOR_SUITES
    p.add_argument("--sensors", choices=list(SENSOR_SUITES), metavar="SUITE",
                   help="navigation sensor suite, replacing the scenario's: "
                        + ", ".join(SENSOR_SUITES) + " (docs/observers.md); the observer is "
                        "chosen with the controller's parameters (e.g. --set observer=ukf_dist)")


def _bundled_missions() -> list:
    from .mission import bundled
    return bundled()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ptnsmc",
        description="Predefined-time neural sliding-mode control of the NPS AUV II as FMI "
                    "2.0 co-simulation components.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("build-fmus", help="build the plant and controller FMUs from fmu_src/",
                       description="Build the FMUs (FMI 2.0 co-simulation, linux64) from fmu_src/.")
    p.add_argument("--out", required=True, help="directory for the .fmu files")
    p.add_argument("--only", nargs="*", metavar="MODEL",
                   help="model identifiers to build (default: all)")
    p.set_defaults(func=_cmd_build_fmus)

    p = sub.add_parser("plant-demo", help="build the plant FMU and simulate a dive and turn",
                       description="Build the plant FMU, simulate a steady dive and turn with "
                                   "fixed fins under FMPy, write a CSV and a plot.")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--stop-time", type=float, default=120.0, help="simulated seconds (120)")
    p.add_argument("--step", type=float, default=0.01, help="communication step in s (0.01)")
    p.set_defaults(func=_cmd_plant_demo)

    p = sub.add_parser("simulate", help="co-simulate a scenario (FMUs under the FMPy master)",
                       description="Build the FMUs (unless --fmus is given) and co-simulate "
                                   "every law of a scenario; writes one CSV + JSON per law, "
                                   "figures and summary.json in OUT.")
    p.add_argument("scenario", help="scenario name (bundled: paper, fins, ...) or JSON file")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--fmus", help="directory with built FMUs (default: build into OUT/fmus)")
    p.add_argument("--law", nargs="*", help="run only these laws of the scenario")
    p.add_argument("--stop-time", type=float, help="override the scenario's stop time (s)")
    _sensors_option(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("feasibility", help="will a PTNSMC design settle within its honest bound from this start?",
                       description="Ideal closed-loop error response of the (demand-bounded) "
                                   "predefined-time law for an initial error: predicted settling "
                                   "time against the honest bound T2 / lambda + T, peak speed, "
                                   "residual and wrench demand, and the smallest feasible T.")
    p.add_argument("--e0", nargs=6, type=float, required=True, metavar="E",
                   help="initial error eta0 - eta_d(0): x y z (m) phi theta psi (rad)")
    p.add_argument("--T", type=float, required=True, help="sliding-phase time T (s)")
    p.add_argument("--T2", type=float, required=True, help="reaching-phase time T2 (s)")
    p.add_argument("--a", type=float, default=0.5, help="surface exponent (0.5)")
    p.add_argument("--c", type=float, default=2.0, help="reaching exponent c (2)")
    p.add_argument("--d", type=float, default=0.25, help="reaching exponent d (0.25)")
    p.add_argument("--k", type=float, default=0.05, help="switching gain (0.05)")
    p.add_argument("--Lambda", nargs=6, type=float, default=[0.1, 0.1, 0.1, 1, 1, 1], metavar="L",
                   help="error weighting diagonal (0.1 0.1 0.1 1 1 1)")
    p.add_argument("--reference-velocity", nargs=6, type=float, metavar="V",
                   help="eta_d_dot(0) (default 0)")
    p.add_argument("--initial-velocity", nargs=6, type=float, metavar="V",
                   help="eta_dot(0) of the vehicle (default at rest)")
    p.add_argument("--v-max", type=float, help="closing-speed cap / limit (m/s; default the "
                   "controller's cap_speed)")
    p.add_argument("--rate-max", type=float, help="closing-rate cap / limit (rad/s; default cap_rate)")
    p.add_argument("--accel-max", type=float, help="linear reaching-acceleration cap (m/s^2; "
                   "default the controller's cap_accel, 0 = none)")
    p.add_argument("--vehicle", default="npsauv", help="bundled nominal vehicle (npsauv, "
                   "bluerov2, boat; default npsauv)")
    p.add_argument("--tau-max", nargs=6, type=float, metavar="TAU",
                   help="wrench limits X Y Z K M N (0 = none)")
    p.add_argument("--no-bounding", action="store_true",
                   help="the paper's law without demand bounding: the caps become limits the "
                        "ideal demand must keep")
    p.add_argument("--uncertainty", type=float, default=0.2,
                   help="declared added-mass uncertainty mu (0.2)")
    p.add_argument("--envelope", type=float, default=45.0,
                   help="attitude envelope the bound is certified over, deg (45)")
    p.add_argument("--band", type=float, default=0.05, help="settling band (weighted, 0.05)")
    p.add_argument("--json", action="store_true", help="print the full report as JSON")
    p.set_defaults(func=_cmd_feasibility)

    p = sub.add_parser("study", help="run a study (variants x sweeps x seeds) of FMU co-simulations",
                       description="Expand a study file into cases, run each as a full FMU "
                                   "co-simulation on a local process pool or a Dask cluster, "
                                   "and write results.csv (+ .parquet), results.jsonl and box plots.")
    p.add_argument("file", help="study file (JSON)")
    p.add_argument("--out", required=True, help="output directory (re-running resumes)")
    p.add_argument("--scheduler", help="Dask scheduler address (default: local process pool)")
    p.add_argument("--workers", type=int, help="local worker processes (default: CPU count)")
    p.add_argument("--fmus", help="directory with built FMUs (default: build into OUT/fmus)")
    p.set_defaults(func=_cmd_study)

    p = sub.add_parser("montecarlo", help="Monte Carlo of the predefined-time bound over random starts",
                       description="Seeded random starts (position, depth, attitude, velocity, "
                                   "current, model uncertainty) for every law of a scenario, in "
                                   "process on a local pool or a Dask cluster; writes "
                                   "montecarlo.json, starts.csv and settling.png; re-running resumes.")
    p.add_argument("scenario", help="scenario name (bundled: paper, fins, montecarlo, ...) or JSON file")
    p.add_argument("--out", required=True, help="output directory (re-running resumes)")
    p.add_argument("--n", type=int, default=100, help="number of starts (100)")
    p.add_argument("--seed", type=int, default=2023, help="seed (2023); start i is the same for any --n")
    p.add_argument("--radius", type=float, help="position and depth range +-M m around the "
                   "reference's start (default: the scenario's, else 50)")
    p.add_argument("--angles", type=float, help="attitude range +-DEG (default: the scenario's, else 30)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="controller parameter for every law (repeatable), e.g. --set T_pre=20")
    p.add_argument("--law", nargs="*", help="run only these laws of the scenario")
    _sensors_option(p)
    p.add_argument("--stop-time", type=float, help="horizon (default: the scenario's stop time)")
    p.add_argument("--workers", type=int, help="local worker processes (default: CPU count)")
    p.add_argument("--scheduler", help="Dask scheduler address (default: local process pool)")
    p.add_argument("--no-rerun", action="store_true",
                   help="do not run the rejected starts again without demand bounding")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_montecarlo)

    p = sub.add_parser("mission", help="fly a deadline mission through the FMUs (plan against flight)",
                       description="Build the FMUs (unless --fmus is given), check the mission's "
                                   "legs (guaranteed or not, with the reason), fly it in "
                                   "co-simulation with re-planning, and write mission.json, the "
                                   "run's CSV and figures of the plan against the flight in OUT.")
    p.add_argument("mission", help="mission name (bundled: " + ", ".join(_bundled_missions())
                   + ") or JSON file (docs/missions.md)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--fmus", help="directory with built FMUs (default: build into OUT/fmus)")
    p.add_argument("--stop-time", type=float, help="simulated seconds (default: the mission's, or "
                   "the check's predicted end plus 20 %% and 30 s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_mission)

    p = sub.add_parser("mission-montecarlo", help="Monte Carlo over random deadline missions",
                       description="Seeded random missions (legs, windows around the nominal "
                                   "travel time, current, model error, force pulses) flown in "
                                   "process by the controller library: share of legs guaranteed, "
                                   "share of guaranteed legs that arrived in their window, how "
                                   "early a lost deadline was declared. Writes missions.json.")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--n", type=int, default=200, help="number of missions (200)")
    p.add_argument("--seed", type=int, default=19, help="seed (19); mission i is the same for any --n")
    p.add_argument("--workers", type=int, default=1, help="worker processes (1)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_mission_montecarlo)

    # The MAVLink side registers its own subcommands (bridge, vehicle). Only its absence is
    # tolerated; an error inside it must surface.
    try:
        from hil_bridge.cli import add_subcommands
    except ModuleNotFoundError as exc:
        if exc.name not in ("hil_bridge", "hil_bridge.cli"):
            raise
    else:
        add_subcommands(sub)

    p = sub.add_parser("main", help="the main job: build the FMUs, run the studies, write figures",
                       description="Build the FMUs, co-simulate the paper scenario and the "
                                   "plant demo, write figures, CSVs and summary.json.")
    p.add_argument("--out", default="results", help="output directory (results)")
    p.set_defaults(func=_cmd_main)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # the CLI's contract: one clear line, non-zero exit
        from .fmi.build import BuildError
        from .params import ParameterError
        # (MissionError is a ValueError: a bad mission is one clear line too.)
        if isinstance(exc, (BuildError, ParameterError, FileNotFoundError, ValueError)):
            print(f"ptnsmc {args.command}: error: {exc}", file=sys.stderr)
            return 2
        raise


def console_main() -> None:
    """The ``ptnsmc`` entry point: :func:`main`, then exit without the native teardown.

    pythonfmu's library can abort the process at exit after FMUs were used (pythonfmu issue
    228, DESIGN §11.8), which would turn a finished, successful command into exit status 134.
    Every output file is closed by then; only the interpreter's teardown is skipped.
    """
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(int(code or 0))


if __name__ == "__main__":
    console_main()
