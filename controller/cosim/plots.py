"""Figures (matplotlib, Agg backend: no screen needed)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_plant_demo(result, path: Path, inputs: dict) -> None:
    """3-D track, depth, attitude and speed of the fixed-fin dive and turn."""
    plt = _pyplot()
    t = result["time"]
    fig = plt.figure(figsize=(11, 8))
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    ax.plot(result["eta[2]"], result["eta[1]"], result["eta[3]"])
    ax.set_xlabel("east y (m)"), ax.set_ylabel("north x (m)"), ax.set_zlabel("depth z (m)")
    ax.invert_zaxis()
    ax.set_title("track")
    ax2 = fig.add_subplot(2, 2, 2)
    ax2.plot(t, result["eta[3]"])
    ax2.set_ylabel("depth z (m)"), ax2.invert_yaxis(), ax2.grid(True)
    ax3 = fig.add_subplot(2, 2, 3)
    for i, name in ((4, "roll"), (5, "pitch"), (6, "yaw")):
        ax3.plot(t, np.degrees(result[f"eta[{i}]"]), label=name)
    ax3.set_ylabel("angle (deg)"), ax3.set_xlabel("t (s)"), ax3.legend(), ax3.grid(True)
    ax4 = fig.add_subplot(2, 2, 4)
    ax4.plot(t, result["speed"], label="speed")
    ax4.plot(t, result["nu[1]"], "--", label="u")
    ax4.set_ylabel("m/s"), ax4.set_xlabel("t (s)"), ax4.legend(), ax4.grid(True)
    fig.suptitle("NPS AUV II plant FMU, fixed inputs: "
                 + ", ".join(f"{k} = {math.degrees(v):.1f} deg" if k != "n_rpm" else f"n = {v:g} rpm"
                             for k, v in inputs.items()))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
