"""ArduPilot SITL as a child process, inside a private network namespace (tests, recordings).

ArduPilot is not part of the project: point ``ARDUPILOT_SITL_DIR`` at a directory holding
built ``ardusub`` / ``ardurover`` SITL binaries (``build/sitl/bin`` of an ArduPilot
checkout, see ``shared/ardupilot-sitl.md``). The default parameter files are taken from
that checkout (``Tools/autotest/default_params``), or from ``ARDUPILOT_DEFAULTS_DIR``.

Every process that talks to SITL runs in one private network namespace
(``unshare --net --map-root-user``, loopback up): SITL's fixed ports (TCP 5760, 5762,
5763, UDP 9002 for JSON physics) then cannot collide with anything else on the machine,
and nothing leaves it. :func:`run_in_netns` runs a command there; :class:`Sitl` starts
a SITL binary from within it.

SITL's MAVLink: SERIAL0 on ``tcp:5760`` (SITL boots only once a client connects there;
:meth:`Sitl.start` connects once to see it up, which starts the boot), SERIAL1 on
``tcp:5762``, SERIAL2 on ``tcp:5763`` (opened only once the vehicle runs: with JSON
physics, once the physics answers).
"""
from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

from .testing import ROOT, _Child, child_env

SITL_ENV = "ARDUPILOT_SITL_DIR"
DEFAULTS_ENV = "ARDUPILOT_DEFAULTS_DIR"
BINARIES = {"ardusub": "ardusub", "ardurover": "ardurover"}
#: default parameter files per (binary, model), relative to Tools/autotest/default_params
DEFAULTS = {("ardusub", "vectored"): ["sub.parm"], ("ardusub", "vectored_6dof"): ["sub.parm", "sub-6dof.parm"],
            ("ardusub", "JSON"): ["sub.parm"], ("ardurover", "JSON"): ["rover.parm"],
            ("ardurover", "motorboat"): ["rover.parm", "motorboat.parm"], ("ardurover", "rover"): ["rover.parm"]}
SERIAL_PORTS = {0: 5760, 1: 5762, 2: 5763}


class SitlError(RuntimeError):
    """SITL is not available or did not start; the message says what is missing."""


def sitl_dir() -> Path | None:
    """The directory of the SITL binaries (``ARDUPILOT_SITL_DIR``), or None if unset."""
    d = os.environ.get(SITL_ENV)
    return Path(d).expanduser() if d else None


def binary(name: str) -> Path:
    d = sitl_dir()
    if d is None:
        raise SitlError(f"set {SITL_ENV} to the directory of the built SITL binaries (build/sitl/bin)")
    path = d / BINARIES.get(name, name)
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise SitlError(f"no executable {path} ({SITL_ENV}={d})")
    return path


def defaults_dir() -> Path:
    d = os.environ.get(DEFAULTS_ENV)
    if d:
        return Path(d).expanduser()
    base = sitl_dir()
    if base is None:
        raise SitlError(f"set {SITL_ENV} (or {DEFAULTS_ENV})")
    # <checkout>/build/sitl/bin -> <checkout>/Tools/autotest/default_params
    for parent in base.resolve().parents:
        cand = parent / "Tools" / "autotest" / "default_params"
        if cand.is_dir():
            return cand
    raise SitlError(f"no Tools/autotest/default_params above {base}; set {DEFAULTS_ENV}")


def available(*names: str) -> str | None:
    """None if SITL (these binaries), unshare and ip are usable, else why not (a skip reason)."""
    try:
        for n in names or ("ardusub",):
            binary(n)
        defaults_dir()
    except SitlError as exc:
        return str(exc)
    for tool in ("unshare", "ip"):
        if shutil.which(tool) is None:
            return f"{tool} not found (needed for a private network namespace)"
    return None


def in_netns_command(argv: list) -> list:
    """``argv`` wrapped to run in a new private network namespace with loopback up."""
    return ["unshare", "--net", "--map-root-user", "bash", "-c", 'ip link set lo up && exec "$@"', "netns",
            *[str(a) for a in argv]]


def run_in_netns(argv: list, timeout: float, env: dict | None = None, cwd=None) -> subprocess.CompletedProcess:
    """Run ``argv`` in a private network namespace; returns the completed process (text output)."""
    return subprocess.run(in_netns_command(argv), capture_output=True, text=True, timeout=timeout,
                          env=env, cwd=cwd)


def python_in_netns(module: str, *args, timeout: float, env: dict | None = None) -> subprocess.CompletedProcess:
    """``python -m module args`` of this interpreter in a private network namespace."""
    return run_in_netns([sys.executable, "-m", module, *args], timeout, env=env)


def _port_open(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        try:
            s.connect((host, port))
        except OSError:
            return False
    return True


class Sitl(_Child):
    """One SITL binary in a fresh working directory (call from inside the namespace).

    Parameters
    ----------
    vehicle : {"ardusub", "ardurover"}
    model : str
        SITL ``--model``: ``vectored``, ``vectored_6dof``, ``motorboat``, ``JSON:127.0.0.1`` ...
    workdir : path
        A fresh directory (SITL writes eeprom.bin and logs there).
    params : dict
        Extra parameters (a defaults file of their own, after ArduPilot's).
    home : (lat, lon, alt, heading)
    speedup : float
    extra_args : list
        More SITL options (``--serial5 udpclient:127.0.0.1:14550`` ...).
    """

    def __init__(self, vehicle: str, model: str, workdir, params: dict | None = None,
                 home=(36.6, -121.9, 0.0, 0.0), speedup: float = 1.0, extra_args=()):
        self.vehicle, self.model = vehicle, model
        self.workdir = Path(workdir)
        self.params = dict(params or {})
        self.home, self.speedup = tuple(home), float(speedup)
        self.extra_args = list(extra_args)
        self.proc: subprocess.Popen | None = None

    def command(self) -> list:
        key = (self.vehicle, self.model.split(":")[0])
        files = [str(defaults_dir() / f) for f in DEFAULTS.get(key, [])]
        if self.params:
            extra = self.workdir / "extra.parm"
            extra.write_text("".join(f"{k} {v}\n" for k, v in self.params.items()))
            files.append(str(extra))
        cmd = [str(binary(self.vehicle)), "--model", self.model, "--speedup", f"{self.speedup:g}", "-I0",
               "--home", ",".join(f"{v:g}" for v in self.home)]
        if files:
            cmd += ["--defaults", ",".join(files)]
        return cmd + self.extra_args

    def start(self, timeout: float = 30.0) -> "Sitl":
        self.workdir.mkdir(parents=True, exist_ok=True)
        for stale in ("eeprom.bin",):
            (self.workdir / stale).unlink(missing_ok=True)
        self.log_path = self.workdir / "sitl.log"
        out = open(self.log_path, "w")
        self.proc = subprocess.Popen(self.command(), cwd=str(self.workdir), stdout=out, stderr=subprocess.STDOUT)
        out.close()
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise SitlError(f"SITL exited with {self.proc.returncode}:\n{self.output()[-2000:]}")
            if _port_open(SERIAL_PORTS[0]):
                return self
            time.sleep(0.1)
        self.stop()
        raise SitlError(f"SITL did not open tcp:{SERIAL_PORTS[0]} within {timeout:g} s:\n{self.output()[-2000:]}")


# ---------------------------------------------------------------------- acceptance runs
# Each run starts SITL, the project's processes through the real CLI (``ptnsmc vehicle``,
# ``ptnsmc bridge``: the walkthrough of docs/bridge.md), waits for the bridge to finish and
# returns its figures. Call them inside the namespace: ``python -m hil_bridge.sitl NAME``.

def ptnsmc(*args) -> list:
    """The ``ptnsmc`` command of this checkout, as a child-process argv."""
    return [sys.executable, "-m", "controller.cli", *[str(a) for a in args]]


class _Proc(_Child):
    """A child process of the checkout's interpreter, its output in ``log_path``."""

    def __init__(self, argv, log_path, cwd=None):
        self.log_path = Path(log_path)
        with open(self.log_path, "w") as out:
            self.proc = subprocess.Popen(argv, cwd=str(cwd or ROOT), env=child_env(), stdout=out,
                                         stderr=subprocess.STDOUT)

    def wait(self, timeout: float) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.stop(20.0)
            raise


def _bridge_figures(log_dir: Path, band: float) -> dict:
    """Settling and error figures of a bridge run from its logs."""
    import json

    import numpy as np

    from controller.cosim.metrics import settling_time

    from .runlog import read_steps
    steps = read_steps(log_dir / "bridge_steps.csv")
    summary = json.loads((log_dir / "bridge_summary.json").read_text(encoding="utf-8"))
    t, e = steps["t_s"], steps["e_norm"]
    ok = np.isfinite(e)
    ts = settling_time(t[ok], e[ok], band) if ok.any() else float("nan")
    out = {"summary": summary, "rows": int(len(t)), "t_end_s": float(t[-1]) if len(t) else None,
           "settling_time_s": float(ts), "band": band,
           "settled_for_s": float(t[-1] - ts) if np.isfinite(ts) else 0.0,
           "e_max_after_settling": float(np.nanmax(e[t >= ts])) if np.isfinite(ts) else None,
           "e_final": float(e[-1]) if len(e) else None,
           "neutral_rows": int(np.sum(steps["neutral"] == 1))}
    return out


def run_json_physics(out: Path, scenario: str = "sitl_json_6dof", duration: float = 180.0,
                     frame: str = "vectored_6dof", thrust: float = 10000.0, radius: float = 1.5,
                     fmu_dir: Path | None = None, home=(36.6, -121.9), clock: str = "vehicle") -> dict:
    """ArduSub SITL with the plant FMU as JSON physics (``--frame``), flown by the bridge
    (``clock``: its ``--clock``, vehicle or wall: the A/B of issue 21 item 1)."""
    from .defaults import DEFAULT_JS_GAIN
    from .thrusters import FRAME_CONFIG, ThrusterFrame
    out.mkdir(parents=True, exist_ok=True)
    fmus = _fmus(fmu_dir, out)
    from controller.cosim.scenario import Scenario
    band = Scenario.load(scenario).settling_band
    cap = ThrusterFrame(frame, thrust, radius).axis_capacity(DEFAULT_JS_GAIN)
    sitl = Sitl("ardusub", "JSON:127.0.0.1", out / "sitl", params={"FRAME_CONFIG": FRAME_CONFIG[frame]},
                home=(*home, 0.0, 0.0)).start()
    physics = bridge = None
    try:
        physics = _Proc(ptnsmc("vehicle", "--sitl-json", "127.0.0.1:9002", "--scenario", scenario, "--frame", frame,
                               "--thrust", thrust, "--mount-radius", radius, "--hold-until-armed", "tcp:127.0.0.1:5763",
                               "--plant-fmu", fmus["plant"]), out / "physics.log")
        bridge = _Proc(ptnsmc("bridge", "--connect", "tcp:127.0.0.1:5760", "--scenario", scenario, "--arm",
                              "--origin", *home, "--thrusters", thrust, radius,       # full stick from FRAME_CONFIG
                              "--depth-source", "pressure", "--density", "1024", "--duration", duration,
                              "--fmu", fmus["controller"], "--log-dir", out / "bridge", "--clock", clock),
                       out / "bridge.log")
        code = bridge.wait(duration + 240)
    finally:
        for p in (bridge, physics):
            if p is not None:
                p.stop()
        sitl.stop()
    res = {"name": "json_physics", "scenario": scenario, "frame": frame, "thrust_n": thrust, "mount_radius_m": radius,
           "max_wrench": cap.tolist(), "feasibility": scenario_feasibility(scenario, cap),
           "bridge_exit": code, "bridge_output": bridge.output()[-3000:],
           "physics_output": physics.output()[-1500:]}
    if (out / "bridge" / "bridge_summary.json").exists():
        res.update(_bridge_figures(out / "bridge", band))
    res["key_lines"] = _key_lines(out / "bridge", bridge.output())
    return res


def scenario_feasibility(scenario: str, tau_max) -> dict:
    """``controller.feasibility.check`` of a scenario's PTNSMC design for its initial error,
    the reference's initial velocity and the wrench ``tau_max`` (the frame at full stick)."""
    import numpy as np

    from controller.cosim.scenario import Scenario
    from controller.feasibility import check
    from controller.trajectory import make_trajectory
    sc = Scenario.load(scenario)
    p = dict(sc.controller_params("ptnsmc"))
    get = lambda k, d: float(p.get(k, d))  # noqa: E731
    traj = make_trajectory(p.get("traj_type", "circle"), x0=get("traj_x0", 0), y0=get("traj_y0", 0),
                           z0=get("traj_z0", 0), heading0=get("traj_heading0", 0), speed=get("traj_speed", 1.5),
                           radius=get("traj_radius", 50), depth_change=get("traj_depth_change", 0),
                           depth_time=get("traj_depth_time", 60))
    eta_d, deta_d, _ = traj(0.0)
    eta0 = np.array([sc.plant.get(f"eta0[{i}]", 0.0) for i in range(1, 7)])
    lam = [get(f"Lambda[{i}]", 1.0) for i in range(1, 7)]
    kw = {}
    for key, arg in (("cap_speed", "v_max"), ("cap_rate", "rate_max"), ("cap_accel", "accel_max")):
        if key in p:
            kw[arg] = float(p[key])
    r = check(eta0 - eta_d, lam, get("T_pre", 40), get("T2", 10), get("a", 0.5), get("c", 2), get("d", 0.25),
              get("k", 0.05), reference_velocity=deta_d, tau_max=list(tau_max), auto=False, **kw)
    return {"feasible": bool(r.get("feasible")), "peak_wrench": [float(x) for x in r["peak_wrench"]],
            "predicted_settling_s": r.get("predicted_settling_s"), "bound_s": r.get("bound_s")}


def _key_lines(log_dir: Path, output: str) -> list:
    """The lines of a run worth quoting: the bridge's summary and its main events."""
    import csv
    lines = [ln for ln in output.splitlines() if ln and not ln.startswith("log:")]
    ev = log_dir / "bridge_events.csv"
    if ev.exists():
        keep = ("armed", "telemetry", "telemetry-rate", "origin", "takeover", "handed-back", "vehicle-mode",
                "vehicle-disarmed", "neutral", "resume", "waiting", "not-disarming", "disarm", "exit", "error")
        for row in csv.DictReader(open(ev)):
            if row["kind"] in keep:
                lines.append(f"{float(row['wall_s']):8.3f} s  {row['kind']}: {row['detail']}")
    return lines


def _fmus(fmu_dir: Path | None, out: Path, plant: str = "NpsAuvPlant") -> dict:
    from controller.fmi.build import build_fmu
    d = Path(fmu_dir) if fmu_dir else out / "fmus"
    paths = {"plant": d / f"{plant}.fmu", "controller": d / "PtnsmcController.fmu"}
    for key, ident in (("plant", plant), ("controller", "PtnsmcController")):
        if not paths[key].exists():
            d.mkdir(parents=True, exist_ok=True)
            build_fmu(ident, d)
    return paths


#: SITL's own BlueROV2 (libraries/SITL/SIM_Submarine.h): thrust per thruster, moment arm
SITL_BLUEROV2 = {"thrust": 51.48, "mount_radius": 0.25}


def _wait_control_start(log_dir: Path, timeout: float) -> float | None:
    """Wall time (time.monotonic) at which the bridge's first controlled period was logged."""
    import csv
    ev = log_dir / "bridge_events.csv"
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if ev.exists():
            with open(ev) as fh:
                if any(row["kind"] == "resume" for row in csv.DictReader(fh)):
                    return time.monotonic()
        time.sleep(0.2)
    return None


def takeover_latency(tlog: Path, t_from: float = 0.0) -> list:
    """From the bridge's tlog: for every change the vehicle reported (a HEARTBEAT with another
    mode, or disarmed), the delay to the bridge's next pilot input and whether it was neutral.

    Returns [{"event", "t", "next_command_after_s", "neutral", "commands_until_next_change",
    "all_neutral_until_next_change", "releases_until_next_change", "first_release_after_s"}]
    (t in s since the tlog's first frame; a release is an RC_CHANNELS_OVERRIDE of the bridge
    whose channels 1..8 are all 0 or 65535)."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega", robust_parsing=True)
    frames = []
    while True:
        m = log.recv_match()
        if m is None:
            break
        frames.append(m)
    if not frames:
        return []
    t0 = frames[0]._timestamp
    out, mode, armed, pending = [], None, None, None
    # the bridge's own frames (255/190), not a joystick station's on the same system id (191)
    bridge = lambda m: m.get_srcSystem() == 255 and m.get_srcComponent() == 190  # noqa: E731
    for m in frames:
        t = m._timestamp - t0
        kind = m.get_type()
        if kind == "HEARTBEAT" and m.get_srcSystem() == 1:
            is_armed = bool(m.base_mode & 128)
            change = None
            if mode is not None and m.custom_mode != mode:
                change = f"mode {m.custom_mode}"
            elif armed and not is_armed:
                change = "disarmed"
            mode, armed = m.custom_mode, is_armed
            if change and t >= t_from:
                pending = {"event": change, "t": round(t, 4), "next_command_after_s": None, "neutral": None,
                           "commands_until_next_change": 0, "all_neutral_until_next_change": True,
                           "releases_until_next_change": 0, "first_release_after_s": None}
                out.append(pending)
        elif kind == "RC_CHANNELS_OVERRIDE" and bridge(m) and pending is not None:
            chans = [getattr(m, f"chan{i}_raw") for i in range(1, 9)]
            if all(c in (0, 65535) for c in chans):
                pending["releases_until_next_change"] += 1
                if pending["first_release_after_s"] is None:
                    pending["first_release_after_s"] = round(t - pending["t"], 4)
            else:
                pending["commands_until_next_change"] += 1
                pending["all_neutral_until_next_change"] = False
        elif kind == "MANUAL_CONTROL" and bridge(m) and pending is not None:
            neutral = (m.x, m.y, m.z, m.r, m.s, m.t) == (0, 0, 500, 0, 0, 0)
            if pending["next_command_after_s"] is None:
                pending["next_command_after_s"] = round(t - pending["t"], 4)
                pending["neutral"] = neutral
            pending["commands_until_next_change"] += 1
            pending["all_neutral_until_next_change"] &= neutral
    return out


def first_command_after_arming(tlog: Path) -> tuple:
    """From the bridge's tlog: (s from the vehicle's accepted arming COMMAND_ACK to the bridge's
    first pilot input, the types of the bridge's frames in between) -- (None, [...]) if there
    was none (issue 21 item 7: within one period)."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega", robust_parsing=True)
    t_ack, between = None, []
    while True:
        m = log.recv_match()
        if m is None:
            return None, between
        if t_ack is None:
            if m.get_srcSystem() != 255 and m.get_type() == "COMMAND_ACK" and m.command == 400 and m.result == 0:
                t_ack = m._timestamp
        elif m.get_srcSystem() == 255 and m.get_srcComponent() == 190:
            if m.get_type() in ("MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE"):
                return round(m._timestamp - t_ack, 4), between
            between.append(m.get_type())


def run_ardusub_station(out: Path, scenario: str = "sitl_station", duration: float = 150.0,
                        fmu_dir: Path | None = None, home=(36.6, -121.9), window=(20.0, 120.0),
                        takeover_at=(125.0, 132.0, 140.0), joystick=(126.0, 131.0),
                        relay_delay_ms: float | None = None, relay_jitter_ms: float = 5.0,
                        via_mavproxy: bool = False, takeover: bool = True,
                        vehicle_model: str | None = None) -> dict:
    """ArduSub SITL's own physics (vectored BlueROV2), station keeping, then a second GCS
    (system 250, SERIAL1) switches to ALT_HOLD, back to MANUAL, and disarms. While in ALT_HOLD
    (``joystick``, s after control start) a pilot's joystick station -- system 255, ArduSub's
    MAV_GCS_SYSID, as QGroundControl, on SERIAL2 -- sends MANUAL_CONTROL half forward at
    10 Hz and watches RC_CHANNELS and LOCAL_POSITION_NED: after the bridge's release its
    input alone must set the channels (ch5 1600 us) and move the vehicle.

    ``relay_delay_ms``: the bridge talks to SITL through :class:`~hil_bridge.relay.DelayRelay`
    (that one-way delay both ways, +- ``relay_jitter_ms``, seeded) instead of directly, and
    there is no takeover: one point of the routed-link tolerance curve (issue 21 item 6).
    ``via_mavproxy``: the bridge talks to SITL through a MAVProxy router as docs/bridge.md
    section 1 sets it up (``--streamrate=-1``, ``--source-system=250``), no takeover.
    ``takeover=False``: station keeping alone (the direct runs those are compared with).
    ``vehicle_model``: the bridge's ``--vehicle-model`` (a mismatched one is the held-out
    case of issue 21 item 2: ``--scenario paper --vehicle-model npsauv``)."""
    import numpy as np

    from pymavlink.dialects.v20 import ardupilotmega as m2

    from .defaults import DEFAULT_JS_GAIN
    from .thrusters import ThrusterFrame
    out.mkdir(parents=True, exist_ok=True)
    fmus = _fmus(fmu_dir, out)
    cap = ThrusterFrame("vectored", SITL_BLUEROV2["thrust"], SITL_BLUEROV2["mount_radius"]).axis_capacity(DEFAULT_JS_GAIN)
    cap[4] = 1.0                      # no pitch authority on this frame; a positive placeholder
    sitl = Sitl("ardusub", "vectored", out / "sitl", home=(*home, 0.0, 0.0)).start()
    bridge = other = relay = router = None
    marks = {}
    connect = "tcp:127.0.0.1:5760"
    if not takeover:
        takeover_at = joystick = ()
    if relay_delay_ms is not None:
        from .relay import DelayRelay
        takeover_at = joystick = ()
        relay = DelayRelay(connect, relay_delay_ms / 1e3, relay_jitter_ms / 1e3, seed=1).start()
        connect = f"udpout:127.0.0.1:{relay.port}"
    elif via_mavproxy:
        from .testing import MavproxyRouter
        takeover_at = joystick = ()
        router = MavproxyRouter(connect, "udpin:127.0.0.1:14560", out / "mavproxy.log",
                                extra=["--source-system=250"]).start()
        connect = "udpout:127.0.0.1:14560"
    try:
        bridge = _Proc(ptnsmc("bridge", "--connect", connect, "--scenario", scenario, "--arm",
                              "--origin", *home, "--max-wrench", *(f"{v:g}" for v in cap), "--duration", duration,
                              "--tlog", "--fmu", fmus["controller"], "--log-dir", out / "bridge",
                              *(("--vehicle-model", vehicle_model) if vehicle_model else ())), out / "bridge.log")
        start = _wait_control_start(out / "bridge", 180.0)
        if start is not None and takeover_at:
            from pymavlink import mavutil
            other = mavutil.mavlink_connection("tcp:127.0.0.1:5762", source_system=250, source_component=190)
            other.mav = m2.MAVLink(other, 250, 190)
            if joystick:
                js = mavutil.mavlink_connection("tcp:127.0.0.1:5763", source_system=255, source_component=191)
                js.mav = m2.MAVLink(js, 255, 191)
                for msg_id in (m2.MAVLINK_MSG_ID_RC_CHANNELS, m2.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                    js.mav.command_long_send(1, 1, m2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 100000, 0, 0, 0, 0, 0)
                js_log = {"sent": [], "rc": [], "pos": []}
            for at, cmd in zip(takeover_at, ("ALT_HOLD", "MANUAL", "DISARM")):
                while time.monotonic() < start + at and bridge.proc.poll() is None:
                    other.recv_match(blocking=True, timeout=0.1)
                    other.mav.heartbeat_send(m2.MAV_TYPE_GCS, m2.MAV_AUTOPILOT_INVALID, 0, 0, 4)
                    if joystick:
                        now = time.monotonic() - start
                        if joystick[0] <= now <= joystick[1]:
                            js.mav.manual_control_send(1, 500, 0, 500, 0, 0)
                            js_log["sent"].append(round(now, 3))
                        while True:
                            m = js.recv_match(blocking=False)
                            if m is None:
                                break
                            if m.get_type() == "RC_CHANNELS":
                                js_log["rc"].append((round(now, 3), m.chan5_raw, m.chan3_raw))
                            elif m.get_type() == "LOCAL_POSITION_NED":
                                js_log["pos"].append((round(now, 3), m.x, m.y, m.z))
                if cmd == "DISARM":
                    other.mav.command_long_send(1, 1, m2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
                else:
                    number = {"ALT_HOLD": 2, "MANUAL": 19}[cmd]
                    other.mav.command_long_send(1, 1, m2.MAV_CMD_DO_SET_MODE, 0, 1, number, 0, 0, 0, 0, 0)
                marks[cmd] = round(time.monotonic() - start, 3)
        code = bridge.wait(duration + 300)
    finally:
        if relay is not None:
            relay_stats = relay.stats()
            relay.close()
        if router is not None:
            router.stop()
        if other is not None:
            other.close()
        if bridge is not None:
            bridge.stop()
        sitl.stop()
    res = {"name": "ardusub_station", "scenario": scenario, "max_wrench": cap.tolist(), "bridge_exit": code,
           "other_gcs_commands_s_after_control_start": marks, "bridge_output": bridge.output()[-3000:]}
    if joystick and start is not None and takeover_at:
        js.close()
        res["joystick"] = joystick_figures(js_log, joystick)
    if relay is not None:
        res["relay"] = relay_stats
    if router is not None:
        res["via"] = "mavproxy"
    log = out / "bridge"
    if (log / "bridge_steps.csv").exists():
        from .runlog import read_steps
        st = read_steps(log / "bridge_steps.csv")
        t = st["t_s"]
        w = (t >= window[0]) & (t <= window[1]) & (st["neutral"] == 0)
        pos_err = np.linalg.norm(np.column_stack([st[f"eta{i}"] - st[f"ref{i}"] for i in (1, 2, 3)]), axis=1)
        res.update({"window_s": list(window), "window_rows": int(w.sum()),
                    "roll_rms_deg": float(np.degrees(np.sqrt(np.mean(st["eta4"][w] ** 2)))),
                    "roll_max_deg": float(np.degrees(np.max(np.abs(st["eta4"][w])))),
                    "pitch_rms_deg": float(np.degrees(np.sqrt(np.mean(st["eta5"][w] ** 2)))),
                    "position_rms_m": float(np.sqrt(np.mean(pos_err[w] ** 2))),
                    "position_max_m": float(np.max(pos_err[w])),
                    "position_last_m": float(pos_err[w][-1]),
                    "roll_max_run_deg": float(np.degrees(np.max(np.abs(st["eta4"][st["neutral"] == 0])))),
                    "summary": __import__("json").loads((log / "bridge_summary.json").read_text(encoding="utf-8"))})
        if (log / "bridge.tlog").exists():
            res["takeovers"] = takeover_latency(log / "bridge.tlog")
            res["first_command_after_arm_ack_s"], res["frames_before_first_command"] = \
                first_command_after_arming(log / "bridge.tlog")
    res["key_lines"] = _key_lines(log, bridge.output())
    return res


def joystick_figures(js_log: dict, window) -> dict:
    """What the joystick station saw while it sent (``window``, s): RC channel 5 (forward)
    from 0.5 s after its first input to its last, and how far the vehicle moved meanwhile."""
    import numpy as np
    sent = js_log["sent"]
    if not sent:
        return {"sent": 0}
    lo, hi = sent[0] + 0.5, sent[-1]
    ch5 = [c for t, c, _ in js_log["rc"] if lo <= t <= hi]
    pos = np.array([p[1:] for p in js_log["pos"] if sent[0] <= p[0] <= hi + 0.5]) if js_log["pos"] else np.zeros((0, 3))
    moved = float(np.linalg.norm(pos[-1, :2] - pos[0, :2])) if len(pos) > 1 else 0.0
    return {"sent": len(sent), "window_s": list(window), "rc_samples": len(ch5),
            "ch5_values": sorted(set(ch5)), "ch5_all_1600": bool(ch5) and all(c == 1600 for c in ch5),
            "moved_m": moved}


#: the boat's full-stick wrench (docs/controller.md): 50 N at full throttle; steering as
#: D_r r_max, r_max = 2 u / 1.8 m the SITL boat's full-steering turn rate at 1.5 m/s
SITL_BOAT_WRENCH = (50.0, 1.0, 1.0, 1.0, 1.0, 1.0 * 2.0 * 1.5 / 1.8)


def run_rover_circle(out: Path, scenario: str = "sitl_boat", duration: float = 480.0,
                     fmu_dir: Path | None = None, home=(36.6, -121.9), max_wrench=SITL_BOAT_WRENCH) -> dict:
    """ArduRover motorboat SITL at its default loop rate following the scenario's circle."""
    out.mkdir(parents=True, exist_ok=True)
    fmus = _fmus(fmu_dir, out)
    sitl = Sitl("ardurover", "motorboat", out / "sitl", home=(*home, 0.0, 0.0)).start()
    bridge = None
    try:
        bridge = _Proc(ptnsmc("bridge", "--connect", "tcp:127.0.0.1:5760", "--scenario", scenario, "--arm",
                              "--origin", *home, "--max-wrench", *(f"{v:.6g}" for v in max_wrench),
                              "--duration", duration, "--fmu", fmus["controller"], "--log-dir", out / "bridge"),
                       out / "bridge.log")
        code = bridge.wait(duration + 300)
    finally:
        if bridge is not None:
            bridge.stop()
        sitl.stop()
    res = {"name": "rover_circle", "scenario": scenario, "max_wrench": list(max_wrench), "bridge_exit": code,
           "bridge_output": bridge.output()[-3000:]}
    log = out / "bridge"
    if (log / "bridge_steps.csv").exists():
        res.update(circle_figures(log, scenario))
    res["key_lines"] = _key_lines(log, bridge.output())
    return res


def circle_figures(log: Path, scenario: str) -> dict:
    """Laps of the scenario's circle and the second lap's figures from a bridge run's logs:
    laps counted by the angle about the circle's centre from the first row, cross-track
    error = | distance from the centre - radius |, speed over ground from nu1, nu2."""
    import json

    import numpy as np

    from controller.cosim.scenario import Scenario

    from .runlog import read_steps
    st = read_steps(log / "bridge_steps.csv")
    summary = json.loads((log / "bridge_summary.json").read_text(encoding="utf-8"))
    sc = Scenario.load(scenario)
    p = sc.controller_params(next(iter(sc.laws)))
    R, psi0 = float(p.get("traj_radius", 50.0)), float(p.get("traj_heading0", 0.0))
    cx = float(p.get("traj_x0", 0.0)) - R * np.sin(psi0)
    cy = float(p.get("traj_y0", 0.0)) + R * np.cos(psi0)
    x, y, t = st["eta1"], st["eta2"], st["t_s"]
    ang = np.unwrap(np.arctan2(y - cy, x - cx))
    laps = np.abs(ang - ang[0]) / (2 * np.pi)
    xt = np.abs(np.hypot(x - cx, y - cy) - abs(R))
    speed = np.hypot(st["nu1"], st["nu2"])
    done1 = np.argmax(laps >= 1.0) if np.any(laps >= 1.0) else None
    done2 = np.argmax(laps >= 2.0) if np.any(laps >= 2.0) else None
    events = (log / "bridge_events.csv").read_text(encoding="utf-8")
    res = {"summary": summary, "laps": float(laps[-1]),
           "stale_neutral_events": events.count("telemetry stale"),
           "neutral_rows": int(np.sum(st["neutral"] == 1)),
           "lap1_end_s": float(t[done1]) if done1 else None, "lap2_end_s": float(t[done2]) if done2 else None}
    if done1 and done2:
        lap2 = slice(done1, done2 + 1)
        res.update({"cross_track_rms_lap2_m": float(np.sqrt(np.mean(xt[lap2] ** 2))),
                    "cross_track_max_lap2_m": float(np.max(xt[lap2])),
                    "mean_speed_laps_m_s": float(np.mean(speed[:done2 + 1][t[:done2 + 1] > 5.0])),
                    "mean_speed_lap2_m_s": float(np.mean(speed[lap2])),
                    "lap2_duration_s": float(t[done2] - t[done1])})
    return res


def otter_skid_steer():
    """The Otter's skid-steer mapping of the JSON physics (:class:`~hil_bridge.json_physics.SkidSteer`,
    throttle left on servo output 1, right on 3, 1000..2000 us)."""
    from .json_physics import SkidSteer
    return SkidSteer(1, 3, (1000, 1500, 2000))


def run_rover_otter_json(out: Path, scenario: str = "otter", duration: float = 520.0,
                         fmu_dir: Path | None = None, home=(36.6, -121.9)) -> dict:
    """ArduRover SITL as a skid-steer boat on the Otter plant FMU (JSON physics), the bridge
    driving it with the controller FMU: the scenario's circle (``otter``: 50 m at 1.5 m/s,
    0.3 m/s current, model uncertainty) with the Otter's nominal model and the planar law, the
    wrench sent as ArduRover throttle and steering (``--param actuation=wrench``: ArduRover's
    mixer does the differential thrust).

    SITL's defaults: rover.parm, then the skid-steer boat's parameters
    (:meth:`~hil_bridge.json_physics.SkidSteer.ardurover_params`, written to a defaults file
    of the run's own); the physics: ``python -m hil_bridge.json_physics --vehicle otter``,
    held until armed; the bridge: ``--max-wrench`` the mapping's full stick (239.4 N,
    94.5 N m), ``--vehicle-model scenario`` (the Otter: the bridge's automatic choice for
    ArduRover knows only ``boat`` and ``npsauv``)."""
    out.mkdir(parents=True, exist_ok=True)
    fmus = _fmus(fmu_dir, out, plant="OtterPlant")
    skid = otter_skid_steer()
    params = skid.ardurover_params()
    full = skid.full_stick()
    sitl = Sitl("ardurover", "JSON:127.0.0.1", out / "sitl", params=params, home=(*home, 0.0, 0.0)).start()
    physics = bridge = None
    try:
        physics = _Proc([sys.executable, "-m", "hil_bridge.json_physics", "--vehicle", "otter",
                         "--bind", "127.0.0.1:9002", "--scenario", scenario, "--plant-fmu", fmus["plant"],
                         "--hold-until-armed", "tcp:127.0.0.1:5763"], out / "physics.log")
        bridge = _Proc(ptnsmc("bridge", "--connect", "tcp:127.0.0.1:5760", "--scenario", scenario,
                              "--param", "actuation=wrench", "--vehicle-model", "scenario", "--arm",
                              "--origin", *home, "--max-wrench", *(f"{v:.6g}" for v in full),
                              "--duration", duration, "--fmu", fmus["controller"], "--log-dir", out / "bridge"),
                       out / "bridge.log")
        code = bridge.wait(duration + 300)
    finally:
        for p in (bridge, physics):
            if p is not None:
                p.stop()
        sitl.stop()
    res = {"name": "rover_otter_json", "scenario": scenario, "ardurover_params": params,
           "max_wrench": [float(v) for v in full], "bridge_exit": code, "bridge_output": bridge.output()[-3000:],
           "physics_output": physics.output()[-1500:]}
    log = out / "bridge"
    if (log / "bridge_steps.csv").exists() and (log / "bridge_summary.json").exists():
        res.update(circle_figures(log, scenario))
    res["key_lines"] = _key_lines(log, bridge.output())
    res["key_lines"] += [ln for ln in physics.output().splitlines() if ln.startswith(("SITL JSON", "servo packets"))]
    return res


RUNS = {"json_physics": run_json_physics, "ardusub_station": run_ardusub_station, "rover_circle": run_rover_circle,
        "rover_otter_json": run_rover_otter_json}
#: the SITL binaries each run needs
RUN_BINARIES = {"json_physics": ("ardusub",), "ardusub_station": ("ardusub",), "rover_circle": ("ardurover",),
                "rover_otter_json": ("ardurover",)}


def main(argv=None) -> int:
    """``python -m hil_bridge.sitl NAME --out DIR [--fmus DIR]``: one acceptance run, in a
    private network namespace (entered here if not already), results as JSON on stdout and
    in DIR/result.json."""
    import argparse
    import json
    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("name", choices=sorted(RUNS))
    ap.add_argument("--out", required=True)
    ap.add_argument("--fmus")
    ap.add_argument("--duration", type=float)
    ap.add_argument("--relay-delay", type=float, help="ardusub_station: through a delaying relay, one-way ms")
    ap.add_argument("--relay-jitter", type=float, default=5.0, help="ms (5)")
    ap.add_argument("--via-mavproxy", action="store_true", help="ardusub_station: through a MAVProxy router")
    ap.add_argument("--no-takeover", action="store_true", help="ardusub_station: station keeping alone")
    ap.add_argument("--scenario", help="ardusub_station: the bridge's scenario (sitl_station)")
    ap.add_argument("--vehicle-model", help="ardusub_station: the bridge's --vehicle-model (auto)")
    ap.add_argument("--clock", choices=("vehicle", "wall"), help="json_physics: the bridge's --clock (vehicle)")
    args = ap.parse_args(argv)
    if os.environ.get("PTNSMC_IN_NETNS") != "1":
        reason = available(*RUN_BINARIES[args.name])
        if reason:
            print(f"SITL not available: {reason}", file=sys.stderr)
            return 2
        env = dict(os.environ, PTNSMC_IN_NETNS="1")
        return subprocess.call(in_netns_command([sys.executable, "-m", "hil_bridge.sitl", *(argv or sys.argv[1:])]),
                               env=env)
    kw = {"fmu_dir": Path(args.fmus) if args.fmus else None}
    if args.duration:
        kw["duration"] = args.duration
    if args.relay_delay is not None:
        kw.update(relay_delay_ms=args.relay_delay, relay_jitter_ms=args.relay_jitter)
    if args.clock is not None:
        kw["clock"] = args.clock
    if args.via_mavproxy:
        kw["via_mavproxy"] = True
    if args.no_takeover:
        kw["takeover"] = False
    if args.scenario:
        kw["scenario"] = args.scenario
    if args.vehicle_model:
        kw["vehicle_model"] = args.vehicle_model
    res = RUNS[args.name](Path(args.out), **kw)
    Path(args.out, "result.json").write_text(json.dumps(res, indent=1, default=str))
    print(json.dumps({k: v for k, v in res.items() if k not in ("summary", "bridge_output", "physics_output")},
                     default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
