"""Scenarios as data files, and the job that co-simulates one (``ptnsmc simulate``).

A scenario file (JSON) holds ``stop_time``, ``step``, ``order``, ``settling_band``, ``rmse_from`` (start of the common window of
the RMSE and the steady-state chattering, s; default: the largest honest bound of the
scenario's laws, rounded up to 5 s), the plant's and the controller's parameters (FMI names; vectors may be given as lists,
``eta0: [...]``; a scalar key ending in ``_deg`` is given in degrees and stored in rad
under the name without the suffix), and ``laws``: a name -> controller-parameter
overrides map, one co-simulation per entry. ``sensors`` names a navigation suite
(``controller.vehicle.sensors.SENSOR_SUITES``: full, auv_nav, no_velocity, rtk, lbl): its
sensor parameters go under the plant's and its declared noise under the controller's, the
scenario's own keys on top (``ptnsmc simulate/montecarlo --sensors`` replaces the suite).
Bundled scenarios live in controller/scenarios/ and are found by name. ``plant_fmu`` selects
the plant (a ``controller.vehicle.plant.plant_spec`` vehicle: ``npsauv``, the default, the
NPS AUV II of NpsAuvPlant.fmu; ``otter``, the Otter USV of OtterPlant.fmu); the plant keys
are checked against that plant's parameters, and the master connects the controller's
outputs to that plant's inputs name to name (the Otter's propellers: ``n_left``, ``n_right``,
driven with ``actuation = thrusters``).
"""
from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..params import ParamSet, expand_vectors
from ..tracking import CONTROLLER_PARAMETERS
from ..vehicle.plant import plant_spec
from ..vehicle.sensors import sensor_suite

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios"


def bundled_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.json"))


def _normalize(values: dict) -> dict:
    out = {}
    for key, value in values.items():
        if key.endswith("_deg") and not isinstance(value, (list, tuple)):
            out[key[:-4]] = math.radians(float(value))
        else:
            out[key] = value
    return expand_vectors(out)


@dataclass
class Scenario:
    """A closed-loop experiment: plant, controller, laws to compare, time grid."""

    name: str
    description: str = ""
    stop_time: float = 90.0
    step: float = 0.01
    order: str = "gauss-seidel"
    settling_band: float = 0.05
    rmse_from: float | None = None
    montecarlo: dict = field(default_factory=dict)
    plant: dict = field(default_factory=dict)
    controller: dict = field(default_factory=dict)
    laws: dict = field(default_factory=lambda: {"ptnsmc": {"law": "ptnsmc"}})
    sensors: str = ""
    plant_fmu: str = "npsauv"
    source: str = ""

    @classmethod
    def load(cls, name_or_path) -> "Scenario":
        path = Path(name_or_path)
        if not path.is_file():
            candidate = SCENARIO_DIR / f"{name_or_path}.json"
            if not candidate.exists():
                raise FileNotFoundError(
                    f"no scenario file {name_or_path!r}; bundled scenarios: "
                    + ", ".join(bundled_scenarios()))
            path = candidate
        data = json.loads(path.read_text(encoding="utf-8"))
        return cls.from_dict(data, source=str(path))

    @classmethod
    def from_dict(cls, data: dict, source: str = "") -> "Scenario":
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown scenario keys: {', '.join(sorted(unknown))}")
        sc = cls(**{k: copy.deepcopy(v) for k, v in data.items() if k != "source"}, source=source)
        sc.plant = _normalize(sc.plant)
        sc.controller = _normalize(sc.controller)
        sc.laws = {name: _normalize(over) for name, over in sc.laws.items()}
        if sc.sensors:
            sc.use_sensors(sc.sensors)
        sc.validate()
        return sc

    def use_sensors(self, name: str) -> None:
        """Fly the named sensor suite: its parameters under the scenario's own plant and
        controller keys (which win); a second call replaces the first suite. ValueError for an
        unknown name (listing the suites) or a combination validate() refuses."""
        suite = sensor_suite(name)
        own = self.__dict__.setdefault("_own", (dict(self.plant), dict(self.controller)))
        self.plant = {**suite["plant"], **own[0]}
        self.controller = {**suite["controller"], **own[1]}
        self.sensors = name
        self.validate()

    def validate(self) -> None:
        """Every value checked against the parameter tables before anything runs."""
        try:
            spec = plant_spec(self.plant_fmu)
        except ValueError as exc:
            raise ValueError(f"scenario {self.name!r}: plant_fmu: {exc}") from None
        plant = ParamSet(list(spec.parameters), self.plant)
        observed = []
        for name in self.laws:
            if ParamSet(CONTROLLER_PARAMETERS, self.controller_params(name))["observer"] != "none":
                observed.append(name)
        if (self.sensors or observed) and not plant["pos_enabled"]:
            # x, y come from the position fix alone: without it an observer's horizontal
            # estimate drifts without bound (a suite always has one; an override removed it).
            what = f"sensor suite {self.sensors!r}" if self.sensors else "the sensors"
            who = f"the observer of {', '.join(observed)}" if observed else "an observer"
            raise ValueError(f"scenario {self.name!r}: {what} with pos_enabled = 0 has no position "
                             f"source, so {who} could not estimate x and y; keep pos_enabled = 1")
        if not (self.step > 0 and self.stop_time > self.step):
            raise ValueError(f"need 0 < step < stop_time, got step = {self.step}, stop_time = {self.stop_time}")

    def controller_params(self, law: str) -> dict:
        """The controller's parameters for one law; the scenario's settling band is the one
        the controller's feasibility check predicts for."""
        return {"settling_band": self.settling_band, **self.controller, **self.laws[law]}

    @property
    def plant_fmu_name(self) -> str:
        """The plant FMU's model identifier (NpsAuvPlant, OtterPlant)."""
        from ..fmi.native import MODEL_NAMES
        return MODEL_NAMES[plant_spec(self.plant_fmu).vehicle]

    def plant_class(self):
        """The in-process plant (controller.vehicle.plant.Plant or OtterPlant)."""
        from ..vehicle.plant import OtterPlant, Plant
        return OtterPlant if self.plant_fmu == "otter" else Plant

    def bound(self, law: str) -> float | None:
        """The honest bound T2 / lambda + T of a PTNSMC law (controller.bounds), else None.

        With T_mode = auto the bound depends on the start: the controller reports it
        (``bound_s``); this is the bound for T = T_pre."""
        params = ParamSet(CONTROLLER_PARAMETERS, self.controller_params(law))
        if params["law"] != "ptnsmc":
            return None
        # the controller's own (with envelope_check: lambda over every roll angle, envelope.py)
        from ..tracking import TrackingController
        return TrackingController(self.controller_params(law)).bound

    def window_from(self) -> float:
        """Start of the common window: ``rmse_from``, or the largest bound rounded up to 5 s;
        half the run when that is not before the stop time (a shortened run)."""
        if self.rmse_from is not None:
            w = float(self.rmse_from)
        else:
            bounds = [b for b in (self.bound(law) for law in self.laws)
                      if b is not None and math.isfinite(b)]
            w = 5.0 * math.ceil(max(bounds) / 5.0) if bounds else 0.5 * self.stop_time
        return w if w < self.stop_time else 0.5 * self.stop_time


def run_scenario(scenario: Scenario, out: Path, fmu_dir: Path | None = None,
                 progress: bool | None = None, figures: bool = True) -> dict:
    """Co-simulate every law of ``scenario`` with the FMUs; write CSV, JSON, figures, summary."""
    from ..fmi.build import build_all
    from ..vehicle.nominal import NominalModel
    from .master import CoSimulation
    from .metrics import run_metrics
    from .plots import paper_figures

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if fmu_dir is None:
        fmu_dir = out / "fmus"
        build_all(fmu_dir)
    fmu_dir = Path(fmu_dir)
    runs, summary = {}, {"scenario": scenario.name, "description": scenario.description,
                         "source": scenario.source, "window_from_s": scenario.window_from(),
                         "laws": {}}
    for law in scenario.laws:
        params = scenario.controller_params(law)
        ps = ParamSet(CONTROLLER_PARAMETERS, params)
        cosim = CoSimulation(fmu_dir / f"{scenario.plant_fmu_name}.fmu", fmu_dir / "PtnsmcController.fmu",
                             scenario.plant, params, scenario.step, scenario.order)
        result = cosim.run(scenario.stop_time, progress=progress)
        nominal = NominalModel.from_params(ps)
        metrics = run_metrics(result, scenario.settling_band, scenario.bound(law), nominal,
                              scenario.window_from(),
                              ps.vector("Lambda", 6) if ps["observer"] != "none" else None)
        result.meta["scenario"] = scenario.name
        result.meta["law"] = law
        result.meta["metrics"] = metrics
        result.write(out / f"{scenario.name}_{law}.csv")
        runs[law] = result
        summary["laws"][law] = {**metrics, "real_time_factor": result.meta["real_time_factor"],
                                "us_per_step": result.meta["us_per_step"]}
    if figures:
        summary["figures"] = paper_figures(runs, out / "figures", scenario.bound(next(iter(runs))),
                                           scenario.settling_band)
        if any(r.has("event") and float(np.mean(r["event"])) < 1.0 for r in runs.values()):
            from .plots import event_figures
            summary["figures"] += event_figures(runs, out / "figures")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "summary.md").write_text(summary_table(summary), encoding="utf-8")
    return summary


def summary_table(summary: dict) -> str:
    """Markdown table of the headline metrics, one row per law (DESIGN §9).

    RMSE and steady-state chattering over the common window from ``window_from_s``, the
    same for every law; transient chattering before it.
    """
    def fmt(x, spec=".2f"):
        return "-" if x is None else format(x, spec)
    w = summary.get("window_from_s")
    rows = [f"| law | settling time (s) | honest bound (s) | within bound | RMSE pos from {fmt(w, 'g')} s (m) | "
            "chattering 0-window (N/s) | chattering window (N/s) | peak X (N) | peak Y (N) | "
            "peak Z (N) | peak N (N m) | NN error (rel) | saturated (% of time) | commands (% of steps) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for law, m in summary["laws"].items():
        peak = m["peak_tau"]
        rows.append(f"| {law} | {fmt(m['settling_time_s'])} | {fmt(m['bound_s'], '.1f')} | "
                    f"{'-' if m['within_bound'] is None else ('yes' if m['within_bound'] else 'no')} | "
                    f"{fmt(m['rmse_position_m'], '.5f')} | {fmt(m.get('chattering_transient'), '.0f')} | "
                    f"{fmt(m.get('chattering_steady'), '.1f')} | "
                    f"{peak[0]:.0f} | {peak[1]:.0f} | {peak[2]:.0f} | {peak[5]:.0f} | "
                    f"{fmt(m.get('nn_error_relative'), '.3f')} | {100 * m['saturated_fraction']:.0f} | "
                    f"{fmt(None if m.get('event_share') is None else 100 * m['event_share'], '.1f')} |")
    if any(m.get("settling_on") == "true_state" for m in summary["laws"].values()):
        # An observer ran: the verdict and the settling are about the TRUE error.
        rows += ["", "| law | settling on | band (weighted) | settling, true (s) | into the scenario's band, true (s) | "
                 "settling, estimate (s) | bound (s) | guaranteed | within bound |", "|---|---|---|---|---|---|---|---|---|"]
        for law, m in summary["laws"].items():
            if m.get("settling_on") != "true_state":
                continue
            rows.append(f"| {law} | true state | {fmt(m['band_true'], '.3f')} | {fmt(m['settling_time_s'])} | "
                        f"{fmt(m['settling_time_strict_s'])} | {fmt(m['settling_time_estimate_s'])} | "
                        f"{fmt(m['bound_s'], '.1f')} | {'-' if m['guaranteed'] is None else ('yes' if m['guaranteed'] else 'no')} | "
                        f"{'-' if m['within_bound'] is None else ('yes' if m['within_bound'] else 'no')} |")
    if any(m.get("cross_track_rms_m") is not None for m in summary["laws"].values()):
        # LOS guidance (the Otter, the boat): the cross-track error and the propellers.
        rows += ["", "| law | cross-track RMS (m) | cross-track max (m) | from (s) | cross-track RMS from "
                 f"{fmt(w, 'g')} s (m) | propeller at its limit (% of time) |", "|---|---|---|---|---|---|"]
        for law, m in summary["laws"].items():
            at = m.get("propeller_at_limit_fraction")
            rows.append(f"| {law} | {fmt(m.get('cross_track_rms_m'), '.3f')} | {fmt(m.get('cross_track_max_m'), '.3f')} | "
                        f"{fmt(m.get('cross_track_from_s'), '.1f')} | {fmt(m.get('cross_track_rms_window_m'), '.3f')} | "
                        f"{fmt(None if at is None else 100 * at, '.1f')} |")
    return "\n".join(rows) + "\n"
