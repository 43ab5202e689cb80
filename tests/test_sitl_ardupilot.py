"""The bridge against real ArduPilot SITL (issue 11 "Done when"), in a private network namespace.

Runs only when ``ARDUPILOT_SITL_DIR`` points at built ArduSub and ArduRover SITL binaries
(``build/sitl/bin`` of an ArduPilot checkout, see shared/ardupilot-sitl.md) and
``unshare``/``ip`` exist; skipped otherwise, and not meant for .ci/run (each case runs SITL
in real time: ~1 min boot plus the run itself; ~15 minutes in all)::

    ARDUPILOT_SITL_DIR=~/ardupilot/build/sitl/bin python -m pytest tests/test_sitl_ardupilot.py -v -s

Every case is one ``python -m hil_bridge.sitl NAME`` in a fresh namespace (``unshare --net
--map-root-user``, loopback up): SITL, ``ptnsmc vehicle``/``ptnsmc bridge`` through the real
CLI and, where needed, a second ground station, all on 127.0.0.1 inside it. The figures
are printed (``-s``) for the closing note.
"""
import json
import os
import sys
from pathlib import Path

import pytest

from hil_bridge.sitl import available, python_in_netns

REASON = available("ardusub", "ardurover")
pytestmark = pytest.mark.skipif(REASON is not None, reason=f"ArduPilot SITL not available: {REASON}")
FIXTURES = Path(__file__).resolve().parent / "fixtures" / "sitl"


def run(name, tmp_path, fmu_dir, timeout=900, **kw):
    out = tmp_path / name
    args = [name, "--out", out, "--fmus", fmu_dir]
    for k, v in kw.items():
        args += [f"--{k}"] if v is True else [f"--{k}", v]
    env = dict(os.environ, PTNSMC_IN_NETNS="1")
    proc = python_in_netns("hil_bridge.sitl", *args, timeout=timeout, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    res = json.loads((out / "result.json").read_text())
    print(f"\n== {name}: " + json.dumps({k: v for k, v in res.items()
                                          if k not in ("summary", "bridge_output", "physics_output", "events")},
                                         default=str))
    for line in res.get("key_lines", []):
        print("   " + line)
    return res


def test_fixtures_are_what_sitl_answers_today(tmp_path):
    """Re-record the quick fixtures and compare the facts the suite relies on."""
    env = dict(os.environ)
    script = FIXTURES / "record_sitl.py"
    out = tmp_path / "fixtures"
    env["PTNSMC_FIXTURE_DIR"] = str(out)
    import subprocess
    proc = subprocess.run([sys.executable, str(script), "ardusub_manual_control", "ardurover_rates"],
                          env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for name, keys in (("ardusub_manual_control", ("js_gain_default", "rc_override_time", "cases")),
                       ("ardurover_rates", ("mav_type", "sched_loop_rate", "attitude_50hz_result",
                                            "attitude_40hz_result"))):
        new = json.loads((out / f"{name}.json").read_text())
        old = json.loads((FIXTURES / f"{name}.json").read_text())
        for k in keys:
            assert new[k] == old[k], (name, k, new[k], old[k])
        print(f"\n== fixture {name}: " + ", ".join(f"{k} = {new[k]}" for k in keys if k != "cases"))


def test_ardusub_json_physics_vectored_6dof_settles_and_stays_settled(tmp_path, fmu_dir):
    res = run("json_physics", tmp_path, fmu_dir)
    assert res["feasibility"]["feasible"], res["feasibility"]  # the design fits the frame's thrust
    assert res["bridge_exit"] == 0, res["bridge_output"]
    # issue 21 items 2, 3: the limits from FRAME_CONFIG and the thrusters, the model that fits
    assert res["summary"]["max_wrench"] == pytest.approx(res["max_wrench"])
    assert res["summary"]["vehicle_model"] == res["summary"]["vehicle_model_fits"] == "npsauv"
    c = res["summary"]["counters"]
    assert c["neutral_steps"] <= 2                              # the first period(s) only
    # Issue 21 item 1: within the bound the check stated for this start, not a looser
    # horizon; the bridge ticks on SITL's clock (its JSON physics runs slower than wall time).
    timing = res["summary"]["timing"]
    print(f"json physics: settling {res['settling_time_s']:.2f} s (bound {res['feasibility']['bound_s']:.1f} s), "
          f"settled for {res['settled_for_s']:.1f} s, max after {res['e_max_after_settling']}, "
          f"vehicle clock rate {timing.get('vehicle_clock_rate')}, reanchors {timing.get('reanchors')}")
    assert res["summary"]["clock"] == "vehicle"
    assert res["settling_time_s"] <= res["feasibility"]["bound_s"]   # settled (band 0.05) ...
    assert res["settled_for_s"] >= 90.0                        # ... and stays so for 90 s
    assert res["e_max_after_settling"] < res["band"]


@pytest.fixture(scope="module")
def ardusub_station(tmp_path_factory, fmu_dir):
    """One ``ardusub_station`` run shared by the tests that read it (SITL runs in real time)."""
    return run("ardusub_station", tmp_path_factory.mktemp("station"), fmu_dir)


def test_ardusub_own_physics_station_keeping_and_takeover(ardusub_station):
    """SITL's BlueROV2 (vectored frame) with the BlueROV2-class nominal model: the bridge
    started with SITL waits, arms and keeps station; a second GCS then switches to ALT_HOLD,
    back to MANUAL, and disarms: neutral within one period after the vehicle reports it,
    then one release of the overrides and nothing more until the vehicle is handed back."""
    res = ardusub_station
    assert res["bridge_exit"] == 0, res["bridge_output"]
    assert res["roll_rms_deg"] <= 10.0 and res["position_rms_m"] <= 0.25
    period = 1.0 / res["summary"]["rate_hz"]
    changes = {c["event"]: c for c in res["takeovers"]}
    alt_hold, manual, disarmed = changes["mode 2"], changes["mode 19"], changes["disarmed"]
    for c in (alt_hold, disarmed):
        assert c["neutral"] and c["next_command_after_s"] <= period
        assert c["all_neutral_until_next_change"] and c["commands_until_next_change"] <= 1
        assert c["releases_until_next_change"] == 1 and c["first_release_after_s"] <= 4 * period
    assert not manual["all_neutral_until_next_change"]          # handed back: control resumed
    assert manual["commands_until_next_change"] > 10
    assert res["summary"]["takeovers"] == 2
    assert res["summary"]["vehicle_model"] == res["summary"]["vehicle_model_fits"] == "bluerov2"
    # issue 21 item 7: the first command within one period of the arming ACK (was 1.55-2.3 s)
    assert res["first_command_after_arm_ack_s"] is not None
    assert res["first_command_after_arm_ack_s"] <= period, res["frames_before_first_command"]


def test_ardusub_takeover_releases_the_sticks_to_a_joystick(ardusub_station):
    """Issue 21 item 4 on SITL: during the ALT_HOLD takeover a joystick station (system 255,
    ArduSub's MAV_GCS_SYSID, as QGroundControl) sends MANUAL_CONTROL half forward: ArduSub's
    RC channel 5 reads 1600 us in every RC_CHANNELS it reports (nobody else pins it) and the
    vehicle moves."""
    js = ardusub_station["joystick"]
    assert js["sent"] > 20 and js["rc_samples"] > 10, js
    assert js["ch5_all_1600"], js
    assert js["moved_m"] > 0.2, js


@pytest.mark.parametrize("delay_ms", [10, 25, 50])
def test_ardusub_station_keeping_through_a_delaying_relay(tmp_path, fmu_dir, ardusub_station, delay_ms):
    """Issue 21 item 6: the station keeping of ``ardusub_station`` through hil_bridge.relay
    (one-way delay both ways, +- 5 ms seeded jitter): one point of the tolerance curve each,
    printed against the direct run; it must stay a closed loop (no neutral period, roll
    within 30 deg). The figures go into docs/bridge.md's table."""
    res = run("ardusub_station", tmp_path, fmu_dir, **{"relay-delay": delay_ms})
    assert res["bridge_exit"] == 0, res["bridge_output"]
    direct = ardusub_station
    print(f"   direct: position RMS {direct['position_rms_m']:.4f} m, roll max {direct['roll_max_deg']:.2f} deg; "
          f"{delay_ms} ms: position RMS {res['position_rms_m']:.4f} m "
          f"({res['position_rms_m'] / direct['position_rms_m']:.2f}x), roll max {res['roll_max_deg']:.2f} deg "
          f"({res['roll_max_deg'] / max(direct['roll_max_deg'], 1e-9):.2f}x); relay {res['relay']}")
    assert res["summary"]["counters"]["neutral_steps"] <= 2
    assert res["roll_max_deg"] <= 30.0


def test_ardusub_station_keeping_through_mavproxy_as_good_as_direct(tmp_path, fmu_dir, ardusub_station):
    """Issue 21 item 6: three runs through a MAVProxy router (docs/bridge.md section 1:
    ``--streamrate=-1 --source-system=250``) against three direct ones (the shared run and
    two of station keeping alone), the same window (20-120 s after control start): the
    routed mean position RMS and the routed worst roll within 1.5x of direct (the roll
    with a 0.5 deg floor: direct rolls are a few tenths of a degree, where 1.5x is noise),
    the final error within 1.5x of direct's largest plus 2 cm; the spread is printed."""
    direct = [ardusub_station] + [run("ardusub_station", tmp_path / f"direct{i}", fmu_dir, duration=125,
                                      **{"no-takeover": True}) for i in (2, 3)]
    routed = [run("ardusub_station", tmp_path / f"mavproxy{i}", fmu_dir, duration=125, **{"via-mavproxy": True})
              for i in (1, 2, 3)]
    for r in routed:
        assert r["bridge_exit"] == 0 and r["via"] == "mavproxy", r["bridge_output"]
        assert r["summary"]["counters"]["neutral_steps"] <= 2
    fig = {}
    for key in ("position_rms_m", "position_last_m", "roll_max_deg"):
        d, m = [r[key] for r in direct], [r[key] for r in routed]
        fig[key] = (d, m)
        print(f"   {key}: direct {min(d):.4f}-{max(d):.4f} (mean {sum(d) / 3:.4f}), "
              f"MAVProxy {min(m):.4f}-{max(m):.4f} (mean {sum(m) / 3:.4f}), ratio of means "
              f"{sum(m) / max(sum(d), 1e-12):.2f}")
    d, m = fig["position_rms_m"]
    assert sum(m) <= 1.5 * sum(d)
    d, m = fig["roll_max_deg"]
    assert max(m) <= 1.5 * max(max(d), 0.5)
    d, m = fig["position_last_m"]
    assert max(m) <= 1.5 * max(d) + 0.02


def test_ardurover_motorboat_follows_a_circle(tmp_path, fmu_dir):
    """ArduRover motorboat at its default 50 Hz loop (streams capped at 40 Hz): no neutral
    period from stale telemetry; a 50 m circle at >= 1.5 m/s for 2 laps, cross-track RMS
    <= 2 m over the second lap."""
    res = run("rover_circle", tmp_path, fmu_dir, timeout=1200)
    assert res["bridge_exit"] == 0, res["bridge_output"]
    rates = res["summary"]["telemetry_rates"]
    assert rates["accepted_hz"]["ATTITUDE"] == 40.0
    assert res["stale_neutral_events"] == 0
    assert res["laps"] >= 2.0 and res["mean_speed_laps_m_s"] >= 1.5
    assert res["cross_track_rms_lap2_m"] <= 2.0
    assert res["summary"]["vehicle_model"] == res["summary"]["vehicle_model_fits"] == "boat"


def test_ardurover_skid_steer_boat_on_the_otter_follows_a_circle(tmp_path, fmu_dir):
    """Issue 17 item 4: ArduRover SITL as a skid-steer boat (FRAME_CLASS 2, SERVO1/3_FUNCTION
    73/74, MOT_THST_EXPO 1, MOT_THST_ASYM 1.794; a defaults file of the run's own) on the Otter
    plant FMU as JSON physics, the bridge driving it with the Otter's nominal model: scenario
    ``otter`` (50 m circle at 1.5 m/s, 0.3 m/s current, model uncertainty) for 2 laps,
    cross-track RMS <= 0.5 m over the second, 0 neutral periods."""
    res = run("rover_otter_json", tmp_path, fmu_dir, timeout=1200)
    assert res["bridge_exit"] == 0, res["bridge_output"]
    assert res["summary"]["vehicle_model"] == "otter"
    assert res["summary"]["max_wrench"] == pytest.approx(res["max_wrench"])
    assert res["neutral_rows"] == 0 and res["stale_neutral_events"] == 0
    assert res["summary"]["counters"]["neutral_steps"] == 0
    assert res["laps"] >= 2.0, res["laps"]
    assert res["cross_track_rms_lap2_m"] <= 0.5
    assert 1.2 <= res["mean_speed_lap2_m_s"] <= 1.8


def fly_sitl_mission(tmp_path, fmu_dir, physics):
    """hil_bridge/sitl_mission.py with ``--physics``; the shared assertions: one read, the
    leg items, every leg arrived, every leg still guaranteed at its arrival inside its
    window, MISSION_CURRENT 3 -> 5 -> 7 -> 9 from ArduSub. Returns the result."""
    out = tmp_path / "mission"
    env = dict(os.environ, PTNSMC_IN_NETNS="1")
    proc = python_in_netns("hil_bridge.sitl_mission", "--out", out, "--fmus", fmu_dir, "--physics", physics,
                           timeout=1200, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    res = json.loads((out / "result.json").read_text())
    assert res["bridge_exit"] == 0, res["bridge_output"]
    m = res["mission"]
    assert m["reads"] == 1 and m["leg_items"] == [3, 5, 7, 9], m
    for r in m["legs"]:
        print(f"   leg {r['leg']} (item {r['item']}): guaranteed at start {r['guaranteed']} ({r['reason']}"
              + (f": {r['detail']}" if r.get("detail") else "") + f"), window {r['window_s']}, "
              f"bound {r['bound_s']:.1f} s, arrival {r['arrival_s']}, in window {r['in_window']}, "
              f"guaranteed at arrival {r.get('guaranteed_at_arrival')}, restored {r.get('restored_at_s')}")
    for line in res.get("key_lines", []):
        print("   " + line)
    assert [r["leg"] for r in m["legs"]] == [1, 2, 3, 4]
    assert all(r["arrival_s"] is not None for r in m["legs"])
    assert all(r["in_window"] for r in m["legs"] if r.get("guaranteed_at_arrival"))
    # ArduSub took each leg's item as current (DO_SET_MISSION_CURRENT) and said so
    assert [s for s in res["mission_current_seqs"] if s] == [3, 5, 7, 9], res["mission_current_seqs"]
    print(f"   MISSION_CURRENT from ArduSub: {res['mission_current_seqs']}; MISSION_ITEM_REACHED "
          f"(system, seq): {res['item_reached']}")
    return res


def test_ardusub_flies_a_four_leg_mission_uploaded_with_mavproxy(tmp_path, fmu_dir):
    """Issue 19 item 5 on SITL: ArduSub's own physics; MAVProxy's ``wp load`` puts a 4-leg
    deadline mission on the autopilot (a 6 m square at 2 m depth, 0.3 m/s, a window item
    before each waypoint); ``ptnsmc bridge --mission vehicle`` reads it and flies it; ArduSub
    reports each leg's item in MISSION_CURRENT. Every leg still guaranteed at its arrival
    must arrive inside its window (hil_bridge/sitl_mission.py). Each leg is guaranteed by
    its first check (it was refused as infeasible once, the check running along a placeholder
    timing: tests/test_mission_link.py)."""
    res = fly_sitl_mission(tmp_path, fmu_dir, "own")
    assert all(r["guaranteed"] for r in res["mission"]["legs"]), res["mission"]["legs"]


def test_ardusub_flies_a_four_leg_mission_on_json_physics(tmp_path, fmu_dir):
    """The same on SITL's JSON physics: the NPS AUV plant FMU (vectored_6dof, 10 kN
    thrusters, 0.5 m/s current, model error) behind ArduSub; a 30 m square at 1 m/s dived
    from 5 to 8 m and back (absolute altitudes), acceptance radius 5 m, T >= 30 s; the bridge
    picks the npsauv model and the limits from FRAME_CONFIG."""
    res = fly_sitl_mission(tmp_path, fmu_dir, "json")
    summary = res["summary"]
    assert summary["vehicle_model"] == summary["vehicle_model_fits"] == "npsauv"
    assert summary["max_wrench"] == pytest.approx([10000.0, 10000.0, 10000.0, 15000.0, 15000.0, 15000.0])
    # the waypoints where the mission put them: 8 m below the surface (the EKF origin, 0 m)
    assert res["mission"]["positions_m"][0] == pytest.approx([40.0, 30.0, 8.0], abs=0.1)
