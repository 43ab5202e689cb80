"""The plant-only demo: a steady dive and turn with fixed fins, simulated as an FMU.

The plant FMU is built, then simulated by FMPy's ``simulate_fmu`` with the fin and
propeller commands as start values of its inputs: no project code in the loop.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

DEMO_INPUTS = {"n_rpm": 1000.0, "delta_r": math.radians(5.0), "delta_s": math.radians(5.0)}
DEMO_START = {"nu0[1]": 1.5, "eta0[3]": 5.0}


def run_plant_demo(out: Path, stop_time: float = 120.0, step: float = 0.01) -> dict:
    """Build the plant FMU into ``out``, simulate the dive and turn, write CSV + plot."""
    from fmpy import simulate_fmu
    from fmpy.util import write_csv

    from ..fmi.build import build_fmu
    from .plots import plot_plant_demo

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fmu = build_fmu("NpsAuvPlant", out / "fmus")
    outputs = ([f"eta[{i}]" for i in range(1, 7)] + [f"nu[{i}]" for i in range(1, 7)]
               + ["speed", "delta_r_actual", "delta_s_actual", "n_rpm_actual"])
    result = simulate_fmu(str(fmu), stop_time=stop_time, output_interval=step,
                          start_values={**DEMO_START, **DEMO_INPUTS}, output=outputs)
    csv = out / "plant_demo.csv"
    write_csv(str(csv), result)
    png = out / "plant_demo.png"
    plot_plant_demo(result, png, DEMO_INPUTS)
    tail = result[result["time"] >= stop_time - 30.0]
    psi_rate = np.gradient(np.unwrap(tail["eta[6]"]), tail["time"])
    z_rate = np.gradient(tail["eta[3]"], tail["time"])
    summary = {
        "fmu": str(fmu), "csv": str(csv), "plot": str(png),
        "final_speed_m_s": round(float(result["speed"][-1]), 4),
        "final_depth_m": round(float(result["eta[3]"][-1]), 3),
        "steady_turn_rate_deg_s": round(math.degrees(float(np.mean(psi_rate))), 4),
        "steady_dive_rate_m_s": round(float(np.mean(z_rate)), 4),
        "final_pitch_deg": round(math.degrees(float(result["eta[5]"][-1])), 3),
        "turn_radius_m": round(float(np.mean(tail["speed"]) / abs(np.mean(psi_rate))), 2),
    }
    (out / "plant_demo_summary.json").write_text(json.dumps(summary, indent=2))
    return summary
