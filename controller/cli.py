"""``ptnsmc``: the project's one command, with a subcommand per job."""
from __future__ import annotations

import argparse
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


def _cmd_main(args) -> int:
    from .cosim.plant_demo import run_plant_demo
    summary = run_plant_demo(Path(args.out) / "plant_demo")
    for key, value in summary.items():
        print(f"{key}: {value}")
    return 0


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
        if isinstance(exc, (BuildError, ParameterError, FileNotFoundError, ValueError)):
            print(f"ptnsmc {args.command}: error: {exc}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
