"""Missions over MAVLink (issue 19 item 4): the project vehicle's mission protocol, as
ArduPilot's (hil_bridge/vehicle_mission.py), and the bridge's download and mapping
(hil_bridge/mission_link.py).

Missions are uploaded with pymavlink alone (mavwp's loader and its MISSION_ITEM_INT
messages, :class:`hil_bridge.testing.PlainGcs`) or with MAVProxy's ``wp load``, over
loopback UDP to the vehicle, and read back with the bridge's code over its own link.
"""
from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavwp
from pymavlink.dialects.v20 import ardupilotmega as M

from hil_bridge.link import Link, free_udp_port
from hil_bridge.mission_link import (LATLON_TO_M, WINDOW_ABSOLUTE, WINDOW_PREVIOUS, Item, MissionDownload,
                                     MissionLinkError, to_mission)
from hil_bridge.testing import PlainGcs, VehicleFactory, wait_for

HOME = (36.6, -121.9)
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


@pytest.fixture
def vehicle(plant_fmu):
    with VehicleFactory(plant_fmu, gcs=True, step=0.01, prearm_delay=0.0, ekf_start_delay=0.0,
                        gps_origin_delay=0.05, position_delay=0.1, home=HOME) as factory:
        yield factory


def offset(north: float, east: float) -> tuple:
    """lat, lon (deg) of a point north/east (m) of HOME, ArduPilot's flat-earth scaling."""
    lat = HOME[0] + north / LATLON_TO_M * 1e-7
    lon = HOME[1] + east / (LATLON_TO_M * math.cos(math.radians(HOME[0]))) * 1e-7
    return lat, lon


def item(seq, command, p=(0, 0, 0, 0), ne=None, z=0.0, frame=REL):
    x = y = 0
    if ne is not None:
        lat, lon = offset(*ne)
        x, y = int(round(lat * 1e7)), int(round(lon * 1e7))
    return M.MAVLink_mission_item_int_message(1, 1, seq, frame, command, 0, 1, *map(float, p), x, y,
                                              float(z), 0)


def survey_items():
    """Home, a window (absolute [20, 80] s, radius 2.5 m), a waypoint 30 m north at 5 m depth
    with a 3.7 s hold, a speed change, a relative window, a second waypoint."""
    return [item(0, M.MAV_CMD_NAV_WAYPOINT, ne=(0, 0), frame=M.MAV_FRAME_GLOBAL),
            item(1, M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE, (WINDOW_ABSOLUTE, 20, 80, 2.5)),
            item(2, M.MAV_CMD_NAV_WAYPOINT, (3.7, 9.0, 0, 45), ne=(30, 0), z=-5.0),
            item(3, M.MAV_CMD_DO_CHANGE_SPEED, (1, 0.8, -1, 0)),
            item(4, M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE, (WINDOW_PREVIOUS, 5, 120, 0)),
            item(5, M.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, float("nan")), ne=(30, 20), z=-5.0)]


def upload(gcs: PlainGcs, items, timeout=5.0, answer=True):
    """pymavlink's own upload: MISSION_COUNT, then each requested item from mavwp's loader;
    returns (the vehicle's MISSION_ACK or None, the requests seen, texts)."""
    loader = mavwp.MAVWPLoader(target_system=1, target_component=1)
    for it in items:
        loader.add(it)
    gcs.mav.mission_count_send(1, 1, loader.count(), 0)
    requests, texts = [], []
    me = gcs.mav.srcSystem
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = gcs.conn.recv_match(blocking=True, timeout=0.05)
        if m is None:
            continue
        kind = m.get_type()
        if kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT") and m.target_system == me:
            requests.append((kind, m.seq))
            if answer:
                gcs.mav.send(loader.wp(m.seq))
        elif kind == "MISSION_ACK" and m.target_system == me:
            return m, requests, texts
        elif kind == "STATUSTEXT":
            texts.append(m.text)
    return None, requests, texts


class BridgeSide:
    """The bridge's link (hil_bridge.link.Link) to a vehicle, driving a MissionDownload."""

    def __init__(self, port):
        self.link = Link(f"udpout:127.0.0.1:{port}", 255, 190, self._on)
        self.download = None
        self.before_item = None
        self.seen = []

    def _on(self, msg, t_rx):
        self.seen.append(msg)
        if self.before_item is not None and msg.get_type() == "MISSION_ITEM_INT" and msg.seq == 0:
            hook, self.before_item = self.before_item, None
            hook()                    # before the download asks for item 1
        if self.download is not None:
            self.download.handle(msg, time.monotonic())

    def read(self, retry=0.3, retries=2, timeout=5.0, before_item=None) -> MissionDownload:
        self.link.send(self.link.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4))
        self.before_item = before_item
        self.download = d = MissionDownload(self.link.mav, self.link.send, (1, 1), retry, retries)
        d.start(time.monotonic())
        end = time.monotonic() + timeout
        while not d.done and time.monotonic() < end:
            self.link.poll(0.02)
            d.tick(time.monotonic())
        return d

    def close(self):
        self.link.close()


# ---------------------------------------------------------------------------- vehicle side
def test_upload_is_stored_as_ardupilot_stores_it_and_the_bridge_reads_it_back(vehicle):
    v, gcs = vehicle()
    assert wait_for(lambda: v.origin is not None, 5.0)
    ack, requests, texts = upload(gcs, survey_items())
    assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == 0
    # ArduPilot asks with the old MISSION_REQUEST, in order, once each
    assert requests == [("MISSION_REQUEST", i) for i in range(6)]
    assert "Flight plan received" in texts
    bridge = BridgeSide(v.port)
    try:
        d = bridge.read()
    finally:
        bridge.close()
    assert d.error is None and d.count == 6 and len(d.items) == 6
    wp = d.items[2]
    # lossy storage: the delay as a whole second, radius (param2) and yaw (param4) dropped,
    # the frame read back as GLOBAL_RELATIVE_ALT, the altitude in whole centimetres
    assert wp.params == (3.0, 0.0, 0.0, 0.0) and wp.frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert wp.z == pytest.approx(-5.0)
    assert d.items[0].frame == M.MAV_FRAME_GLOBAL and d.items[0].x == int(round(HOME[0] * 1e7))
    assert d.items[1].params == (WINDOW_ABSOLUTE, 20.0, 80.0, 2.5)   # the window item is intact
    mission, legs, notes = to_mission([d.items[i] for i in range(6)], (HOME[0], HOME[1], 0.0))
    assert legs == [2, 5] and notes == []
    l1, l2 = mission.legs
    assert l1.type == "waypoint" and l2.type == "line"
    assert l1.position == pytest.approx((30.0, 0.0, 5.0), abs=0.02)
    assert l2.position == pytest.approx((30.0, 20.0, 5.0), abs=0.02)
    assert (l1.window, l1.window_ref, l1.acceptance_radius, l1.hold_s) == ((20.0, 80.0), "absolute", 2.5, 3.0)
    assert (l2.window, l2.window_ref, l2.acceptance_radius) == ((5.0, 120.0), "previous", None)
    assert l1.speed_limit == 1.5 and l2.speed_limit == pytest.approx(0.8)
    # the vehicle's store, seen through its status: home + 5 items
    assert v.status()["mission"]["count"] == 6


def test_vehicle_mission_protocol_errors_as_ardupilot(vehicle):
    v, gcs = vehicle(speedup=4.0)
    assert wait_for(lambda: v.origin is not None, 5.0)
    home = item(0, M.MAV_CMD_NAV_WAYPOINT, ne=(0, 0), frame=M.MAV_FRAME_GLOBAL)
    # a local frame is refused (AP_Mission: only global positions), the upload ends
    ack, _, _ = upload(gcs, [home, item(1, M.MAV_CMD_NAV_WAYPOINT, frame=M.MAV_FRAME_LOCAL_NED, z=5.0)])
    assert ack.type == M.MAV_MISSION_UNSUPPORTED_FRAME
    # NaN in param1 of a waypoint, a command the store does not hold
    ack, _, _ = upload(gcs, [home, item(1, M.MAV_CMD_NAV_WAYPOINT, (float("nan"), 0, 0, 0), ne=(5, 0), z=-1)])
    assert ack.type == M.MAV_MISSION_INVALID_PARAM1
    ack, _, _ = upload(gcs, [home, item(1, M.MAV_CMD_DO_SET_SERVO, (5, 1500, 0, 0))])
    assert ack.type == M.MAV_MISSION_UNSUPPORTED
    # an item out of sequence: INVALID_SEQUENCE, the request stands
    gcs.mav.mission_count_send(1, 1, 2, 0)
    assert gcs.recv("MISSION_REQUEST", cond=lambda m: m.seq == 0) is not None
    gcs.mav.send(item(1, M.MAV_CMD_NAV_WAYPOINT, ne=(5, 0), z=-1))
    assert gcs.recv("MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
    # a second station is denied while the first one uploads; a download is denied too
    other = PlainGcs(v.port, sysid=254)
    try:
        other.mav.mission_count_send(1, 1, 3, 0)
        assert other.recv("MISSION_ACK", cond=lambda m: m.target_system == 254).type == M.MAV_MISSION_DENIED
        other.mav.mission_request_list_send(1, 1)
        assert other.recv("MISSION_ACK", cond=lambda m: m.target_system == 254).type == M.MAV_MISSION_DENIED
    finally:
        other.close()
    # then nothing: the request is re-sent every second, and after 8 s (vehicle time, 2 s
    # of wall time at speedup 4) the upload is cancelled
    t0 = time.monotonic()
    ack = gcs.recv("MISSION_ACK", timeout=6.0, cond=lambda m: m.target_system == 255)
    assert ack is not None and ack.type == M.MAV_MISSION_OPERATION_CANCELLED
    assert 1.0 < time.monotonic() - t0 < 4.5
    assert any(m.text == "Mission upload timeout" for m in gcs.seen_texts)
    assert v.mission.counters["requests_resent"] >= 4
    # fence and rally transfers are not served; a count above the store's size is NO_SPACE
    gcs.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_FENCE)
    assert gcs.recv("MISSION_ACK").type == M.MAV_MISSION_UNSUPPORTED
    gcs.mav.mission_count_send(1, 1, v.mission.max_items + 1, 0)
    assert gcs.recv("MISSION_ACK").type == M.MAV_MISSION_NO_SPACE
    # a request past the end: MISSION_COUNT (the real size) and INVALID_SEQUENCE; item 0
    # (home) exists even in an empty mission
    gcs.mav.mission_clear_all_send(1, 1)
    assert gcs.recv("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    gcs.mav.mission_request_int_send(1, 1, 3)
    assert gcs.recv("MISSION_COUNT").count == 0
    gcs.mav.mission_request_int_send(1, 1, 0)
    home_back = gcs.recv("MISSION_ITEM_INT")
    assert home_back.seq == 0 and home_back.x == int(round(HOME[0] * 1e7))
    cur = gcs.recv("MISSION_CURRENT")
    assert (cur.total, cur.mission_state) == (0, M.MISSION_STATE_NO_MISSION)
    # set-current: DENIED past the end; with a mission, the first NAV item at or after it
    assert gcs.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 1).result == M.MAV_RESULT_DENIED
    ack, _, _ = upload(gcs, survey_items())
    assert ack.type == M.MAV_MISSION_ACCEPTED
    assert gcs.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 3).result == M.MAV_RESULT_ACCEPTED
    cur = gcs.recv("MISSION_CURRENT", cond=lambda m: m.seq == 5)
    assert cur is not None and (cur.total, cur.mission_state, cur.mission_mode) == \
        (5, M.MISSION_STATE_NOT_STARTED, 0)


# ---------------------------------------------------------------------------- bridge side
def test_download_timeout_and_inconsistent_counts_are_named_errors(vehicle):
    # nobody answers: the request list is sent 1 + retries times, then a clear error
    silent = BridgeSide(free_udp_port())
    try:
        d = silent.read(retry=0.1, retries=2, timeout=3.0)
    finally:
        silent.close()
    assert d.done and d.requests == 3
    assert "mission download timed out: no MISSION_COUNT for MISSION_REQUEST_LIST after 3 request(s)" in d.error
    # the mission is cleared by another station between the count and the items: the
    # vehicle answers the next request with MISSION_COUNT 0 (and INVALID_SEQUENCE)
    v, gcs = vehicle()
    assert wait_for(lambda: v.origin is not None, 5.0)
    assert upload(gcs, survey_items())[0].type == M.MAV_MISSION_ACCEPTED
    bridge = BridgeSide(v.port)

    def clear():
        gcs.mav.mission_clear_all_send(1, 1)
        assert gcs.recv("MISSION_ACK") is not None
    try:
        d = bridge.read(before_item=clear)
    finally:
        bridge.close()
    assert d.error.startswith("inconsistent counts: MISSION_COUNT said 6 item(s), then 0")


def _items(*spec):
    return [Item(seq, frame, cmd, tuple(map(float, p)), x, y, z) for seq, frame, cmd, p, x, y, z in spec]


HOME_ITEM = (0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), int(HOME[0] * 1e7), int(HOME[1] * 1e7), 0.0)


def _wp(seq, north, east, depth, p=(0, 0, 0, 0), frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT):
    lat, lon = offset(north, east)
    return (seq, frame, M.MAV_CMD_NAV_WAYPOINT, p, int(round(lat * 1e7)), int(round(lon * 1e7)), -depth)


def _window(seq, ident, e, lt, r=0):
    return (seq, 0, M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE, (ident, e, lt, r), 0, 0, 0.0)


@pytest.mark.parametrize("spec, message", [
    ([HOME_ITEM, (1, 0, M.MAV_CMD_NAV_LOITER_UNLIM, (0, 0, 5, 0), 0, 0, 0.0)],
     "item 1: MAV_CMD_NAV_LOITER_UNLIM is not supported"),
    ([HOME_ITEM, _window(1, WINDOW_ABSOLUTE, 30, 20), _wp(2, 10, 0, 2)],
     "item 1 (arrival window): the window closes (20 s) before it opens (30 s)"),
    ([HOME_ITEM, _wp(1, 10, 0, 2), _window(2, WINDOW_ABSOLUTE, 0, 50)],
     "item 2: an arrival window with no waypoint after it"),
    ([HOME_ITEM, _window(1, WINDOW_ABSOLUTE, 0, 50), _window(2, WINDOW_PREVIOUS, 0, 50), _wp(3, 10, 0, 2)],
     "item 2: a second arrival window"),
    ([HOME_ITEM, _wp(1, 10, 0, 2, frame=M.MAV_FRAME_GLOBAL_TERRAIN_ALT)],
     "item 1 (MAV_CMD_NAV_WAYPOINT): frame MAV_FRAME_GLOBAL_TERRAIN_ALT is not supported"),
    ([HOME_ITEM, _wp(1, 10, 0, 2), _wp(2, 10.5, 0, 2)],
     "item 2 (leg 2, position): the leg is 0.5"),
    ([HOME_ITEM], "the vehicle's mission has no waypoint (1 item(s) with home)"),
    ([], "the vehicle holds no mission (MISSION_COUNT 0)"),
    ([HOME_ITEM, (1, 0, M.MAV_CMD_DO_CHANGE_SPEED, (1, 0, 0, 0), 0, 0, 0.0), _wp(2, 10, 0, 2)],
     "item 1 (DO_CHANGE_SPEED): param2 must be a speed > 0 m/s"),
])
def test_mapping_refuses_what_it_cannot_fly_naming_the_item(spec, message):
    with pytest.raises(MissionLinkError) as err:
        to_mission(_items(*spec), (HOME[0], HOME[1], 0.0))
    assert message in str(err.value)


def test_mapping_skips_other_script_messages_aloud_and_reads_local_and_absolute_frames():
    spec = [HOME_ITEM, (1, 0, M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE, (7, 1, 2, 3), 0, 0, 0.0),
            (2, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, (0, 4, 0, 0), 120_000, -50_000, 3.0),
            _wp(3, 20, 10, 7, frame=M.MAV_FRAME_GLOBAL),
            (4, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_LOITER_TIME, (12, 0, 0, 0),
             *(int(round(c * 1e7)) for c in offset(0, 10)), -1.0)]
    mission, legs, notes = to_mission(_items(*spec), (HOME[0], HOME[1], 1.0))
    assert legs == [2, 3, 4]
    assert notes == ["item 1: DO_SEND_SCRIPT_MESSAGE id 7 skipped (a message for the vehicle's scripts, "
                     "not an arrival window)"]
    a, b, c = mission.legs
    assert a.position == pytest.approx((12.0, -5.0, 3.0)) and a.acceptance_radius == 4.0
    # absolute altitude -7 m against an origin at +1 m: 8 m down in the origin's frame
    assert b.position == pytest.approx((20.0, 10.0, 8.0), abs=0.02)
    # relative to home (absolute 0 m): -1 m is 2 m below the origin at +1 m; loiter = hold
    assert c.position == pytest.approx((0.0, 10.0, 2.0), abs=0.02) and c.hold_s == 12.0


def test_mavproxy_wp_load_uploads_a_mission_the_bridge_reads(vehicle, tmp_path):
    """A stock ground station writes the convention: MAVProxy's ``wp load`` of a QGC WPL 110
    file (item 0 home, the window as command 217), typed at its prompt."""
    import subprocess
    import sys

    from hil_bridge.testing import child_env, mavproxy_executable
    v = vehicle()[0]
    assert wait_for(lambda: v.origin is not None, 5.0)
    (lat1, lon1), (lat2, lon2) = offset(25, 0), offset(25, 15)
    rows = [(0, 1, 0, 16, 0, 0, 0, 0, HOME[0], HOME[1], 0),
            (1, 0, 3, 217, WINDOW_ABSOLUTE, 10, 70, 2.5, 0, 0, 0),
            (2, 0, 3, 16, 2, 0, 0, 0, lat1, lon1, -4),
            (3, 0, 3, 217, WINDOW_PREVIOUS, 0, 45, 0, 0, 0, 0),
            (4, 0, 3, 16, 0, 0, 0, 0, lat2, lon2, -4)]
    wpl = tmp_path / "mission.txt"
    wpl.write_text("QGC WPL 110\n" + "".join("\t".join(str(c) for c in r) + "\t1\n" for r in rows))
    log = tmp_path / "mavproxy.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([sys.executable, mavproxy_executable(), f"--master=udpout:127.0.0.1:{v.port}",
                                 "--no-state", "--streamrate=-1", "--default-modules=wp", "--mav20",
                                 "--source-system=250"], cwd=str(tmp_path), env=child_env(), stdout=out,
                                stderr=subprocess.STDOUT, stdin=subprocess.PIPE, text=True)
    try:
        assert wait_for(lambda: "online system 1" in log.read_text(), 30.0), log.read_text()
        proc.stdin.write(f"wp load {wpl}\n")
        proc.stdin.flush()
        assert wait_for(lambda: "Got MISSION_ACK: TYPE_MISSION: ACCEPTED" in log.read_text(), 20.0), log.read_text()
    finally:
        proc.terminate()
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    assert "Flight plan received" in log.read_text()
    bridge = BridgeSide(v.port)
    try:
        d = bridge.read()
    finally:
        bridge.close()
    assert d.error is None and d.count == 5
    mission, legs, _ = to_mission([d.items[i] for i in range(5)], (HOME[0], HOME[1], 0.0))
    assert legs == [2, 4]
    a, b = mission.legs
    assert a.position == pytest.approx((25.0, 0.0, 4.0), abs=0.02) and a.hold_s == 2.0
    assert (a.window, a.window_ref, a.acceptance_radius) == ((10.0, 70.0), "absolute", 2.5)
    assert b.position == pytest.approx((25.0, 15.0, 4.0), abs=0.02)
    assert (b.window, b.window_ref) == ((0.0, 45.0), "previous")


# ---------------------------------------------------------------------------- flight
#: the mission design (controller/mission_run.DESIGN) without its wrench limit: the bridge
#: gives the controller its own full-stick wrench as tau_limit
FLIGHT_DESIGN = {"law": "ptnsmc", "T_pre": 20.0, "T2": 5.0, "T_mode": "auto", "k": 0.5,
                 "boundary_layer": 0.02, "actuation": "wrench"}
FLIGHT_PLANT = {"eta0[1]": 0.0, "eta0[2]": 0.0, "eta0[3]": 2.0, "current_speed": 0.1}


def two_leg_items(far=15.0):
    """Home; leg 1 to (far, 0, 3) in [5, 40] s with a 2 s hold; leg 2 to (far, 10, 3) within
    [0, 30] s after leg 1 ended (the planner aims at the windows' centres: ~40 s in all)."""
    return [item(0, M.MAV_CMD_NAV_WAYPOINT, ne=(0, 0), frame=M.MAV_FRAME_GLOBAL),
            item(1, M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE, (WINDOW_ABSOLUTE, 5, 40, 2.0)),
            item(2, M.MAV_CMD_NAV_WAYPOINT, (2, 0, 0, 0), ne=(far, 0), z=-3.0),
            item(3, M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE, (WINDOW_PREVIOUS, 0, 30, 2.0)),
            item(4, M.MAV_CMD_NAV_WAYPOINT, ne=(far, 10), z=-3.0)]


def fly(tmp_path, plant_fmu, controller_fmu, items, duration, during=None):
    """Upload ``items`` to a lock-step project vehicle with pymavlink, then the bridge flies
    the vehicle's mission (``--mission vehicle``); ``during(vehicle, gcs)`` runs in a thread
    while it flies. Returns (vehicle, summary, the frames the bridge sent)."""
    import threading

    from pymavlink import mavutil

    from hil_bridge.bridge import Bridge, BridgeConfig
    from hil_bridge.testing import SUITE_BOOT
    from hil_bridge.vehicle import Vehicle, VehicleConfig
    port = free_udp_port()
    veh = Vehicle(VehicleConfig(listen=f"udpin:127.0.0.1:{port}", plant_fmu=plant_fmu, home=HOME,
                                plant_params=FLIGHT_PLANT, step=0.02, lockstep=True, **SUITE_BOOT)).start()
    gcs = PlainGcs(port, sysid=250)
    try:
        gcs.heartbeat()
        assert wait_for(lambda: veh.origin is not None, 10.0)
        assert upload(gcs, items)[0].type == M.MAV_MISSION_ACCEPTED
        cfg = BridgeConfig(connect=f"udpout:127.0.0.1:{port}", controller_fmu=controller_fmu,
                           controller_params=dict(FLIGHT_DESIGN), rate_hz=50.0, duration=duration,
                           lockstep=True, arm=True, log_dir=tmp_path / "run", tlog=True,
                           connect_timeout=20.0, mission="vehicle")
        bridge = Bridge(cfg)
        worker = None
        if during is not None:
            worker = threading.Thread(target=during, args=(veh, gcs), daemon=True)
            worker.start()
        summary = bridge.run()
        if worker is not None:
            worker.join(10.0)
    finally:
        gcs.close()
        veh.stop()
    sent = []
    tlog = mavutil.mavlink_connection(str(tmp_path / "run" / "bridge.tlog"))
    while True:
        m = tlog.recv_match()
        if m is None:
            break
        if m.get_srcSystem() == 255:
            sent.append(m)
    return veh, summary, sent


def test_bridge_flies_the_vehicles_two_leg_mission_and_reports_as_ardupilot(tmp_path, plant_fmu,
                                                                             controller_fmu):
    veh, summary, sent = fly(tmp_path, plant_fmu, controller_fmu, two_leg_items(), duration=55.0)
    m = summary["mission"]
    assert m["reads"] == 1 and m["leg_items"] == [2, 4] and m["error"] is None
    legs = m["legs"]
    assert [r["leg"] for r in legs] == [1, 2]
    for r in legs:
        # guaranteed at the start, arrived inside the window, the leg's end reported
        assert r["guaranteed"] and r["in_window"] and r["guaranteed_at_arrival"], r
        assert r["arrival_s"] <= r["bound_s"] + 1e-6 and r["reached_s"] is not None
    assert legs[0]["window_s"] == [5.0, 40.0]
    # leg 1 is over after its arrival, its reference's end and the 2 s hold; leg 2's window
    # counts from then, and MISSION_ITEM_REACHED of leg 1 goes out then
    assert legs[1]["start_s"] >= legs[0]["arrival_s"] + 2.0 - 0.05
    assert legs[1]["window_s"][0] == pytest.approx(legs[1]["start_s"], abs=0.05)
    assert legs[0]["reached_s"] == pytest.approx(legs[1]["start_s"], abs=0.05)
    # on the wire: the current item set per leg, MISSION_ITEM_REACHED 2 then 4, the verdicts
    set_current = [int(x.param1) for x in sent if x.get_type() == "COMMAND_LONG"
                   and x.command == M.MAV_CMD_DO_SET_MISSION_CURRENT]
    assert set_current == [2, 4]
    assert [x.seq for x in sent if x.get_type() == "MISSION_ITEM_REACHED"] == [2, 4]
    texts = [x.text for x in sent if x.get_type() == "STATUSTEXT"]
    assert any(t.startswith("Leg 1 (item 2): guaranteed, arrival by") for t in texts), texts
    assert any(t.startswith("Leg 2 arrived at") and "in its window" in t for t in texts), texts
    assert "Reached command #4" in texts
    # the vehicle took the current item (MISSION_CURRENT reports it) and holds the mission
    assert veh.mission.current == 4 and veh.mission.count == 5
    assert summary["counters"]["neutral_steps"] == 0
    for r in legs:
        print(f"leg {r['leg']} (item {r['item']}): window [{r['window_s'][0]:.1f}, {r['window_s'][1]:.1f}] s, "
              f"bound {r['bound_s']:.1f} s, arrival {r['arrival_s']:.2f} s, reached {r['reached_s']:.2f} s")


def test_a_mission_changed_in_flight_is_read_again(tmp_path, plant_fmu, controller_fmu):
    """Another station uploads a shorter mission 10 s into the flight: the bridge notices
    (MISSION_CURRENT's total), holds neutral, reads it and flies it from where it is."""
    uploaded = []

    def change(veh, gcs):
        # (this thread reads the vehicle's whole telemetry to find its requests: in lock step
        # the flight runs on meanwhile, so the upload ends some simulated seconds later)
        assert wait_for(lambda: veh.t > 10.0, 60.0)
        new = [item(0, M.MAV_CMD_NAV_WAYPOINT, ne=(0, 0), frame=M.MAV_FRAME_GLOBAL),
               item(1, M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE, (WINDOW_PREVIOUS, 0, 40, 2.0)),
               item(2, M.MAV_CMD_NAV_WAYPOINT, ne=(0, 8), z=-2.0)]
        ack = upload(gcs, new, timeout=20.0)[0]
        uploaded.append((ack.type if ack is not None else None, veh.t))
    veh, summary, sent = fly(tmp_path, plant_fmu, controller_fmu, two_leg_items(), duration=50.0,
                             during=change)
    assert uploaded and uploaded[0][0] == M.MAV_MISSION_ACCEPTED, uploaded
    m = summary["mission"]
    assert m["reads"] == 2 and m["leg_items"] == [2] and m["items"] == 3
    legs = m["legs"]
    assert legs[0]["leg"] == 1 and legs[0]["item"] == 2 and legs[0]["arrival_s"] is None
    new_leg = legs[-1]
    assert new_leg["item"] == 2 and new_leg["start_s"] > 10.0 and new_leg["in_window"]
    assert 0 < summary["counters"]["neutral_steps"] < 100      # held while it was read again
    texts = [x.text for x in sent if x.get_type() == "STATUSTEXT"]
    assert "Mission changed on the vehicle: re-reading" in texts
    assert veh.mission.current == 2
    print(f"re-read: uploaded by t = {uploaded[0][1]:.2f} s, {summary['counters']['neutral_steps']} "
          f"neutral periods; new leg from "
          f"{new_leg['start_s']:.2f} s, window {new_leg['window_s']}, arrival {new_leg['arrival_s']:.2f} s")


def test_a_mission_the_bridge_cannot_fly_ends_the_run_before_any_command(tmp_path, plant_fmu,
                                                                          controller_fmu):
    from hil_bridge.bridge import BridgeError
    items = two_leg_items()[:3] + [item(3, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)]
    with pytest.raises(BridgeError, match="item 3: MAV_CMD_NAV_RETURN_TO_LAUNCH is not supported"):
        fly(tmp_path, plant_fmu, controller_fmu, items, duration=10.0)
    summary = __import__("json").loads((tmp_path / "run" / "bridge_summary.json").read_text())
    c = summary["counters"]
    assert c["control_steps"] == 0 and c["arm_attempts"] == 0      # neither armed nor flown


# ---------------------------------------------------------------------------- the SITL missions
#: ArduSub SITL's vehicle (own physics) at the starts of the 4 legs of the SITL mission, as
#: the bridge gave them to the controller: mission time -> (eta, nu) (bridge_steps.csv of the
#: run of 2026-12-22, test_ardusub_flies_a_four_leg_mission_uploaded_with_mavproxy)
SITL_LEG_STARTS = {
    0.0: ((-0.00357157, 0.0036061, 0.0488339, 0.00172158, 0.00151084, 0.0044986),
          (-0.0144916, 0.0144699, 0.00392801, 0.000307379, 0.000234386, 0.000342712)),
    81.04: ((6.00378, -0.00698362, 2.07988, -0.000950027, 0.00165815, 0.000788404),
            (-0.0198507, 0.0313482, 0.000386461, 3.61719e-05, 0.000411749, 0.00404667)),
    142.0: ((6.00808, 6.01054, 2.08031, -0.00230291, 0.00117652, 1.5767),
            (-0.0151434, 0.0190899, -0.000321347, -0.00353351, -0.000319337, -0.00526593)),
    202.96: ((-0.00490815, 6.00893, 2.08167, 0.000319198, 0.00134987, -3.12878),
             (-0.0210871, 0.0156851, -0.00706192, -0.00157046, -0.000530211, 0.0286445)),
}


def sitl_controller(physics: str, origin_alt: float = 0.0):
    """The controller the bridge runs for hil_bridge/sitl_mission.py's mission (``physics``):
    the scenario's design, the nominal model the bridge picks, the full-stick wrench as
    tau_limit, the vehicle's mission as the bridge maps it."""
    from controller.cosim.scenario import Scenario
    from controller.tracking import TrackingController
    from hil_bridge.defaults import DEFAULT_JS_GAIN
    from hil_bridge.sitl import SITL_BLUEROV2
    from hil_bridge.cli import param_overrides
    from hil_bridge.sitl_mission import (HOME as SITL_HOME, JSON_FRAME, JSON_RADIUS, JSON_SCENARIO,
                                         JSON_THRUST, MISSIONS, mission_items)
    from hil_bridge.thrusters import ThrusterFrame
    if physics == "own":
        cap = ThrusterFrame("vectored", SITL_BLUEROV2["thrust"], SITL_BLUEROV2["mount_radius"]).axis_capacity(
            DEFAULT_JS_GAIN)
        cap[4] = 1.0
        scenario, model = "sitl_station", "bluerov2"
    else:
        cap = ThrusterFrame(JSON_FRAME, JSON_THRUST, JSON_RADIUS).axis_capacity(DEFAULT_JS_GAIN)
        scenario, model = JSON_SCENARIO, "npsauv"
    params = dict(Scenario.load(scenario).controller_params("ptnsmc"), vehicle=model)
    params.update(param_overrides(list(MISSIONS[physics].params)))      # the bridge's --param
    params.update({f"tau_limit[{i + 1}]": float(v) for i, v in enumerate(cap)})
    mission, _, _ = to_mission(mission_items(physics), (SITL_HOME[0], SITL_HOME[1], origin_alt), "vehicle")
    params.update(mission.to_params())
    return TrackingController(params), mission


def test_the_sitl_missions_legs_are_guaranteed_at_their_first_check():
    """Every leg of the own-physics SITL mission, from the state SITL's vehicle had at its
    start, is guaranteed by its first check, and that verdict is the one the re-check of the
    same state along the timing chosen gives. (The first check once ran along the leg's
    placeholder timing, 6 m in 1 s, and refused every leg on SITL: "wrench demand on axis 1
    (985.4) exceeds tau_limit[1] = 51.48"; the re-check 1 s later restored each one.)"""
    # SITL's home is 8 cm below its EKF origin in that run: the legs at 2.08 m
    ctl, mission = sitl_controller("own", origin_alt=0.08)
    times = sorted(SITL_LEG_STARTS)
    eta, nu = SITL_LEG_STARTS[0.0]
    ctl.evaluate(0.0, list(eta), list(nu))
    sup = ctl.mission
    assert [p.guaranteed for p in sup.preview] == [True] * 4, [p.detail for p in sup.preview]
    for k, t in enumerate(times):
        eta, nu = SITL_LEG_STARTS[t]
        if k:
            sup._begin_leg(k, t, list(eta), list(nu))
        plan, leg = sup.plan, mission.legs[k]
        assert plan.guaranteed and plan.reason == "ok", (k + 1, plan.reason, plan.detail)
        assert plan.window[0] <= plan.predicted <= plan.bound <= plan.window[1]
        e, ed = sup._errors(list(eta), list(nu), sup.path, t)
        again, _ = sup.planner.plan(k + 1, leg, leg.radius(mission), plan.window, sup.path, t, e, ed, False,
                                    leg.speed_limit)
        assert again.guaranteed and again.T == plan.T and again.bound == pytest.approx(plan.bound)
        print(f"leg {k + 1} at {t:.2f} s: T = {plan.T:g} s, B = {plan.settle_bound:.2f} s, predicted "
              f"{plan.predicted:.2f} s, bound {plan.bound:.2f} s in [{plan.window[0]:.2f}, {plan.window[1]:.2f}]")
    # leg 1's numbers as SITL's run showed them after the re-check: arrival by 66.5 s
    assert sup.records[0]["bound_s"] == pytest.approx(66.53, abs=0.05)


def test_the_json_physics_sitl_mission_is_guaranteed_leg_by_leg_from_the_nps_auvs_start():
    """The JSON-physics SITL mission (the NPS AUV at rest at its scenario start (10, 30, 5),
    10 kN thrusters, T >= 30 s): the check of the whole mission guarantees all 4 legs, each
    bound in its window with room for the current; the absolute altitudes put the legs 8 m
    down against the EKF origin at the surface (0 m, the bridge's --origin)."""
    ctl, mission = sitl_controller("json")
    assert [leg.position[2] for leg in mission.legs] == pytest.approx([8.0, 8.0, 8.0, 5.0], abs=0.01)
    assert mission.legs[0].position[:2] == pytest.approx((40.0, 30.0), abs=0.02)
    ctl.evaluate(0.0, [10.0, 30.0, 5.0, 0.0, 0.0, 0.0], [0.0] * 6)
    plans = ctl.mission.preview
    assert [p.guaranteed for p in plans] == [True] * 4, [p.detail for p in plans]
    for p in plans:
        lo, hi = p.window
        assert p.T >= 30.0 and lo + 10.0 <= p.predicted <= p.bound <= hi - 10.0, p.as_dict()


def test_a_refused_legs_reason_is_said_in_the_event_log_and_the_statustext(tmp_path, plant_fmu,
                                                                           controller_fmu):
    """The check's own words reach the user: two legs whose windows close before they can
    arrive (15 m by 12 s, then 10 m within 8 s, at 1.5 m/s) are refused as late, and each
    mission-leg event, STATUSTEXT and summary row carries the controller's reason text (leg
    2's comes with the controller step after the one its outputs show); the controller's
    log lines are in the event log (mission-plan)."""
    import csv
    items = [item(0, M.MAV_CMD_NAV_WAYPOINT, ne=(0, 0), frame=M.MAV_FRAME_GLOBAL),
             item(1, M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE, (WINDOW_ABSOLUTE, 5, 12, 2.0)),
             item(2, M.MAV_CMD_NAV_WAYPOINT, ne=(15, 0), z=-3.0),
             item(3, M.MAV_CMD_DO_SEND_SCRIPT_MESSAGE, (WINDOW_PREVIOUS, 0, 8, 2.0)),
             item(4, M.MAV_CMD_NAV_WAYPOINT, ne=(15, 10), z=-3.0)]
    _, summary, sent = fly(tmp_path, plant_fmu, controller_fmu, items, duration=26.0)
    legs = summary["mission"]["legs"]
    assert [r["leg"] for r in legs] == [1, 2], legs
    with open(tmp_path / "run" / "bridge_events.csv") as fh:
        rows = list(csv.DictReader(fh))
    events = [r["detail"] for r in rows if r["kind"] == "mission-leg"]
    from hil_bridge.supervision import StatusTextAssembler
    joined = StatusTextAssembler()
    texts = [t for x in sent if x.get_type() == "STATUSTEXT" for t in joined.add(x)]
    assert legs[0]["window_s"] == [5.0, 12.0] and legs[1]["window_s"][1] == pytest.approx(
        legs[1]["start_s"] + 8.0, abs=0.05)
    for leg in legs:
        assert not leg["guaranteed"] and leg["reason"] == "late", leg
        detail = leg["detail"]
        assert detail.startswith("the earliest arrival it can guarantee, ") \
            and detail.endswith(f"is after the window closes ({leg['window_s'][1]:g} s)"), leg
        head = f"Leg {leg['leg']} (item {leg['item']}): NOT guaranteed (late); earliest "
        assert any(e.startswith(head) and e.endswith(": " + detail) for e in events), events
        assert any(t.startswith(head) and t.endswith(detail) for t in texts), texts
    assert legs[1]["window_s"][0] == pytest.approx(legs[1]["start_s"], abs=0.05)
    plan_lines = [r["detail"] for r in rows if r["kind"] == "mission-plan"]
    assert any(x.startswith("check: leg 1: not guaranteed (late: ") for x in plan_lines), plan_lines
