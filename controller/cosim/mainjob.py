"""The main job (README command 1): build the FMUs, run the scenarios, write everything."""
from __future__ import annotations

import json
from pathlib import Path

#: The scenarios of the main job, in the README's order.
SCENARIOS = ("paper", "paper-event", "paper-nav", "fins", "otter", "paper-sea")


def run_main_job(out: Path) -> dict:
    """FMUs -> paper scenario (PTNSMC vs finite-time) -> event-triggered paper scenario ->
    the paper scenario with estimated velocities (paper-nav: auv_nav, ukf_dist) -> fin scenario -> the Otter USV on the circle (OtterPlant.fmu, PTNSMC vs finite-time) ->
    the paper scenario in a 2 m sea (paper-sea: the AUV's wave case) -> plant demo."""
    from ..fmi.build import build_all
    from .plant_demo import run_plant_demo
    from .scenario import Scenario, run_scenario, summary_table

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fmus = out / "fmus"
    print("building the FMUs ...")
    for path in build_all(fmus):
        print(f"  {path}")
    overview = {}
    for name in SCENARIOS:
        scenario = Scenario.load(name)
        print(f"co-simulating scenario '{name}' ({', '.join(scenario.laws)}) ...")
        summary = run_scenario(scenario, out / name, fmus)
        print(summary_table(summary))
        overview[name] = summary
    print("plant-only demo ...")
    overview["plant_demo"] = run_plant_demo(out / "plant_demo")
    (out / "summary.json").write_text(json.dumps(overview, indent=2))
    with open(out / "summary.md", "w") as fh:
        for name in SCENARIOS:
            fh.write(f"## {name}\n\n{overview[name]['description']}\n\n")
            fh.write(summary_table(overview[name]) + "\n")
    print(f"wrote {out / 'summary.json'}, {out / 'summary.md'} and the figures under {out}")
    return overview
