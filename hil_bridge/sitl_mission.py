"""A deadline mission on ArduSub SITL (issue 19 item 5): uploaded with MAVProxy, flown by the bridge.

``python -m hil_bridge.sitl_mission --out DIR [--fmus DIR] [--physics own|json]`` (enters a
private network namespace as :mod:`hil_bridge.sitl` does): ArduSub SITL, MAVProxy on SERIAL1
(tcp:5762) typing ``wp load`` of a 4-leg QGC WPL 110 file (a window item before every
waypoint, :data:`MISSIONS`), then ``ptnsmc bridge --mission vehicle --arm`` on SERIAL0
(tcp:5760).

* ``own`` (default): SITL's own physics (the vectored BlueROV2-class vehicle), a 6 m square
  at 2 m depth at 0.3 m/s, ``--scenario sitl_station``;
* ``json``: the NPS AUV plant FMU as SITL's JSON physics (``ptnsmc vehicle --sitl-json``, as
  :func:`hil_bridge.sitl.run_json_physics`: vectored_6dof, 10 kN thrusters, current
  0.5 m/s), a 30 m square from its start at 5 m, dived to 8 m, at 1 m/s,
  ``--scenario sitl_json_6dof --param T_min=30``.

The result (DIR/result.json): the bridge's per-leg verdicts and arrivals, the MISSION_CURRENT
seqs ArduSub reported, the mission events (the controller's own log lines among them), the
frames of the upload from MAVProxy's log.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from .sitl import SITL_BLUEROV2, Sitl, _fmus, _key_lines, _Proc, available, in_netns_command, ptnsmc
from .testing import child_env, mavproxy_executable, wait_for

HOME = (36.6, -121.9)


@dataclass(frozen=True)
class SitlMission:
    """One SITL mission: waypoints (north, east, depth m of the EKF origin, = home), windows
    (earliest, latest) s -- leg 1 in mission time, the others after the previous leg ended --,
    speed (m/s), acceptance radius (m), the bridge's duration (s), the waypoints' altitude
    frame (``relative``: above ArduSub's home; ``absolute``: above mean sea level, the
    surface at SITL's home altitude 0 m) and the bridge's extra ``--param`` overrides."""

    waypoints: tuple
    windows: tuple
    speed: float
    radius: float
    duration: float
    frame: str = "relative"
    params: tuple = ()


MISSIONS = {
    # SITL's BlueROV2 (51.5 N thrusters): a 6 m square at 2 m depth at 0.3 m/s
    "own": SitlMission(((6.0, 0.0, 2.0), (6.0, 6.0, 2.0), (0.0, 6.0, 2.0), (0.0, 0.0, 2.0)),
                       ((10.0, 120.0), (5.0, 90.0), (5.0, 90.0), (5.0, 90.0)), 0.3, 1.0, 260.0),
    # The NPS AUV as JSON physics (sitl_json_6dof: it starts at rest at (10, 30, 5), current
    # 0.5 m/s towards 30 deg, model error): a 30 m square dived to 8 m and back up to the
    # start at 1 m/s, windows about the fastest timing's travel (D = L / v + 10 s: 40-42 s)
    # plus room for the bound. Absolute altitudes: ArduSub's home is where the vehicle
    # booted, 5 m down (its barometer zeroed there), so a relative -8 m read 13 m (measured).
    # T >= 30 s: the planner's smallest feasible T (5.8 s) asked 14.8 kN m of pitch at a
    # 0.002 error and SITL's vehicle rolled over and over; the 5 m radius allows T <= 32 s.
    "json": SitlMission(((40.0, 30.0, 8.0), (40.0, 60.0, 8.0), (10.0, 60.0, 8.0), (10.0, 30.0, 5.0)),
                        ((20.0, 90.0), (15.0, 75.0), (15.0, 75.0), (15.0, 75.0)), 1.0, 5.0, 280.0,
                        "absolute", ("T_min=30",)),
}
# (the own-physics names the first version exported)
SQUARE = tuple(w[:2] for w in MISSIONS["own"].waypoints)
WINDOWS = MISSIONS["own"].windows
DEPTH, SPEED, RADIUS = 2.0, MISSIONS["own"].speed, MISSIONS["own"].radius


def mission_rows(physics: str = "own") -> list:
    """The QGC WPL rows (seq, current, frame, command, p1..p4, lat, lon, alt): home,
    DO_CHANGE_SPEED, then per leg a window item and a NAV_WAYPOINT (relative altitude =
    minus the depth)."""
    from .mission_link import LATLON_TO_M, WINDOW_ABSOLUTE, WINDOW_PREVIOUS
    spec = MISSIONS[physics]
    rows = [(0, 1, 0, 16, 0, 0, 0, 0, HOME[0], HOME[1], 0), (1, 0, 3, 178, 1, spec.speed, -1, 0, 0, 0, 0)]
    for k, ((n, e, d), (w0, w1)) in enumerate(zip(spec.waypoints, spec.windows)):
        lat = HOME[0] + n / LATLON_TO_M * 1e-7
        lon = HOME[1] + e / (LATLON_TO_M * math.cos(math.radians(HOME[0]))) * 1e-7
        ident = WINDOW_ABSOLUTE if k == 0 else WINDOW_PREVIOUS
        rows.append((len(rows), 0, 3, 217, ident, w0, w1, spec.radius, 0, 0, 0))
        rows.append((len(rows), 0, 3 if spec.frame == "relative" else 0, 16, 0, 0, 0, 0, lat, lon, -d))
    return rows


def wpl_text(physics: str = "own") -> str:
    """The QGC WPL 110 file MAVProxy's ``wp load`` uploads."""
    def line(r):
        cells = [str(c) for c in r]
        if r[3] == 16 and r[0] > 0:                 # a waypoint's lat, lon to 1e-8 deg
            cells[8], cells[9] = f"{r[8]:.8f}", f"{r[9]:.8f}"
        return "\t".join(cells) + "\t1\n"
    return "QGC WPL 110\n" + "".join(line(r) for r in mission_rows(physics))


def mission_items(physics: str = "own") -> list:
    """The mission as ArduPilot stores and returns it (MISSION_ITEM_INT: lat/lon x 1e7, the
    window item's frame as MAVProxy sends it), for the bridge's mapping
    (mission_link.to_mission)."""
    from .mission_link import Item
    return [Item(r[0], r[2], r[3], tuple(float(x) for x in r[4:8]), int(round(r[8] * 1e7)),
                 int(round(r[9] * 1e7)), float(r[10])) for r in mission_rows(physics)]


#: the JSON physics' vehicle: the NPS AUV plant in ArduSub's vectored_6dof frame, eight
#: 10 kN thrusters on a 1.5 m arm (hil_bridge.sitl.run_json_physics); its scenario
JSON_FRAME, JSON_THRUST, JSON_RADIUS, JSON_SCENARIO = "vectored_6dof", 10000.0, 1.5, "sitl_json_6dof"


def run(out: Path, fmu_dir: Path | None = None, duration: float | None = None,
        physics: str = "own") -> dict:
    """The mission of ``physics`` (:data:`MISSIONS`): ``own``, ArduSub's own physics and the
    sitl_station design with the frame's full-stick wrench; ``json``, the NPS AUV plant FMU as
    SITL's JSON physics (``ptnsmc vehicle --sitl-json``, held at its start until armed) and
    the sitl_json_6dof design, the limits from FRAME_CONFIG and ``--thrusters`` (the bridge
    then picks the npsauv model), depth from the pressure sensor."""
    from pymavlink import mavutil

    from .defaults import DEFAULT_JS_GAIN
    from .thrusters import FRAME_CONFIG, ThrusterFrame
    if physics not in MISSIONS:
        raise ValueError(f"physics must be one of {', '.join(MISSIONS)}, got {physics!r}")
    spec = MISSIONS[physics]
    duration = spec.duration if duration is None else float(duration)
    out.mkdir(parents=True, exist_ok=True)
    fmus = _fmus(fmu_dir, out)
    wpl = out / "mission.txt"
    wpl.write_text(wpl_text(physics))
    # SERIAL0 without ":wait": SITL boots before the bridge connects, so that MAVProxy can
    # upload the mission on SERIAL1 first (SERIAL1 opens only once SITL runs)
    if physics == "own":
        cap = ThrusterFrame("vectored", SITL_BLUEROV2["thrust"], SITL_BLUEROV2["mount_radius"]).axis_capacity(
            DEFAULT_JS_GAIN)
        cap[4] = 1.0
        sitl = Sitl("ardusub", "vectored", out / "sitl", home=(*HOME, 0.0, 0.0),
                    extra_args=["--serial0", "tcp:0"]).start()
        vehicle_args = ("--scenario", "sitl_station", "--max-wrench", *(f"{v:g}" for v in cap))
    else:
        sitl = Sitl("ardusub", "JSON:127.0.0.1", out / "sitl", params={"FRAME_CONFIG": FRAME_CONFIG[JSON_FRAME]},
                    home=(*HOME, 0.0, 0.0), extra_args=["--serial0", "tcp:0"]).start()
        vehicle_args = ("--scenario", JSON_SCENARIO, "--thrusters", JSON_THRUST, JSON_RADIUS,
                        "--depth-source", "pressure", "--density", "1024")
    for override in spec.params:
        vehicle_args += ("--param", override)
    physics_proc = None
    mp = bridge = None
    res = {"name": "ardusub_mission" if physics == "own" else "ardusub_mission_json", "physics": physics,
           "mission_file": wpl.read_text()}
    try:
        if physics == "json":
            # SITL's clock runs only while the physics answers: started before the upload
            physics_proc = _Proc(ptnsmc("vehicle", "--sitl-json", "127.0.0.1:9002", "--scenario", JSON_SCENARIO,
                                        "--frame", JSON_FRAME, "--thrust", JSON_THRUST, "--mount-radius",
                                        JSON_RADIUS, "--hold-until-armed", "tcp:127.0.0.1:5763",
                                        "--plant-fmu", fmus["plant"]), out / "physics.log")
        log = out / "mavproxy.log"
        with open(log, "w") as fh:
            mp = subprocess.Popen([sys.executable, mavproxy_executable(), "--master=tcp:127.0.0.1:5762",
                                   "--no-state", "--streamrate=-1", "--default-modules=wp", "--mav20",
                                   "--source-system=250"], cwd=str(out), env=child_env(), stdout=fh,
                                  stderr=subprocess.STDOUT, stdin=subprocess.PIPE, text=True)
        # ArduSub answers an upload before its mission store is set up with NO_SPACE, "Only 0
        # items are supported" (measured): wait for "ArduPilot Ready"
        if not wait_for(lambda: "ArduPilot Ready" in log.read_text(), 120.0):
            raise RuntimeError("MAVProxy saw no ready vehicle:\n" + log.read_text()[-2000:])
        time.sleep(1.0)
        mp.stdin.write(f"wp load {wpl}\n")
        mp.stdin.flush()
        if not wait_for(lambda: "Got MISSION_ACK: TYPE_MISSION: ACCEPTED" in log.read_text(), 60.0):
            raise RuntimeError("MAVProxy's upload was not accepted:\n" + log.read_text()[-2000:])
        res["upload_s"] = time.monotonic()
        bridge = _Proc(ptnsmc("bridge", "--connect", "tcp:127.0.0.1:5760", *vehicle_args,
                              "--mission", "vehicle", "--arm", "--origin", *HOME, "--duration", duration,
                              "--tlog", "--fmu", fmus["controller"], "--log-dir", out / "bridge"),
                       out / "bridge.log")
        res["bridge_exit"] = bridge.wait(duration + 300)
    finally:
        for p in (bridge, physics_proc):
            if p is not None:
                p.stop()
        if mp is not None:
            mp.terminate()
            try:
                mp.wait(10)
            except subprocess.TimeoutExpired:
                mp.kill()
        sitl.stop()
    res["mavproxy_output"] = (out / "mavproxy.log").read_text()[-3000:]
    res["bridge_output"] = bridge.output()[-3000:] if bridge is not None else ""
    if physics_proc is not None:
        res["physics_output"] = physics_proc.output()[-1500:]
    logdir = out / "bridge"
    if (logdir / "bridge_summary.json").exists():
        summary = json.loads((logdir / "bridge_summary.json").read_text())
        res["summary"] = summary
        res["mission"] = summary.get("mission")
    tlog = logdir / "bridge.tlog"
    if tlog.exists():
        conn = mavutil.mavlink_connection(str(tlog))
        seqs, reached, texts = [], [], []
        while True:
            m = conn.recv_match()
            if m is None:
                break
            kind = m.get_type()
            if kind == "MISSION_CURRENT" and m.get_srcSystem() == 1 and (not seqs or seqs[-1] != m.seq):
                seqs.append(int(m.seq))
            elif kind == "MISSION_ITEM_REACHED":
                reached.append((m.get_srcSystem(), int(m.seq)))
            elif kind == "STATUSTEXT" and m.get_srcSystem() == 255:
                texts.append(m.text)
        res.update(mission_current_seqs=seqs, item_reached=reached, bridge_texts=texts)
    res["key_lines"] = _key_lines(logdir, res["bridge_output"])
    ev = logdir / "bridge_events.csv"
    if ev.exists():
        import csv
        with open(ev) as fh:
            res["mission_events"] = [f"{row['t_s'] or '-':>8} {row['kind']}: {row['detail']}"
                                     for row in csv.DictReader(fh) if row["kind"].startswith("mission")]
    return res


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--fmus")
    ap.add_argument("--duration", type=float, help="the bridge's --duration, s (the mission's: own 260, json 280)")
    ap.add_argument("--physics", choices=tuple(MISSIONS), default="own",
                    help="own: ArduSub's own BlueROV2 physics; json: the NPS AUV plant FMU as JSON physics")
    args = ap.parse_args(argv)
    if os.environ.get("PTNSMC_IN_NETNS") != "1":
        reason = available("ardusub")
        if reason:
            print(f"SITL not available: {reason}", file=sys.stderr)
            return 2
        env = dict(os.environ, PTNSMC_IN_NETNS="1")
        return subprocess.call(in_netns_command([sys.executable, "-m", "hil_bridge.sitl_mission",
                                                 *(argv or sys.argv[1:])]), env=env)
    res = run(Path(args.out), Path(args.fmus) if args.fmus else None, args.duration, args.physics)
    Path(args.out, "result.json").write_text(json.dumps(res, indent=1, default=str))
    print(json.dumps({k: v for k, v in res.items() if k not in ("summary", "bridge_output", "mavproxy_output",
                                                                 "physics_output", "mission_file")}, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
