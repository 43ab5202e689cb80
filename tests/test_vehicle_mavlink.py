"""The MAVLink vehicle seen from a plain pymavlink ground station (not the bridge's code):
the ArduSub subset, its acceptance rules and failsafes (DESIGN §10)."""
import time

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from controller.cosim.scenario import Scenario
from hil_bridge.link import free_udp_port
from hil_bridge.profiles import DEFAULT_MAX_WRENCH
from hil_bridge.testing import wait_for
from hil_bridge.vehicle import Vehicle, VehicleConfig

MAX = np.array(DEFAULT_MAX_WRENCH)


class PlainGcs:
    """mavutil transport + pymavlink's MAVLink 2 packer/parser, nothing of hil_bridge."""

    def __init__(self, port, sysid=255):
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid,
                                               source_component=190)
        self.conn.mav = mavlink2.MAVLink(self.conn, sysid, 190)
        self.mav = self.conn.mav

    def heartbeat(self):
        self.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 4)

    def recv(self, kind, timeout=3.0, cond=lambda m: True):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = self.conn.recv_match(type=kind, blocking=True, timeout=0.05)
            if m is not None and cond(m):
                return m
        return None

    def command(self, cmd, *p, target=1):
        p = list(p) + [0.0] * (7 - len(p))
        self.mav.command_long_send(target, 1, cmd, 0, *p)
        return self.recv("COMMAND_ACK", cond=lambda m: m.command == cmd)

    def close(self):
        self.conn.close()


@pytest.fixture
def vehicle(plant_fmu):
    made = []

    def make(**kw):
        port = free_udp_port()
        cfg = dict(listen=f"udpin:127.0.0.1:{port}", plant_fmu=plant_fmu,
                   plant_params=Scenario.load("paper").plant, step=0.01)
        cfg.update(kw)
        v = Vehicle(VehicleConfig(**cfg)).start()
        g = PlainGcs(port)
        g.heartbeat()
        made.append((v, g))
        return v, g
    yield make
    for v, g in made:
        g.close()
        v.stop()


def test_heartbeat_identity_arm_and_mode(vehicle):
    veh, gcs = vehicle()
    hb = gcs.recv("HEARTBEAT")
    assert (hb.type, hb.autopilot) == (mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.custom_mode == 19 and not hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED   # MANUAL
    ack = gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert gcs.recv("HEARTBEAT", cond=lambda m: m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
    ack = gcs.command(mavlink2.MAV_CMD_DO_SET_MODE, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    assert gcs.recv("HEARTBEAT", cond=lambda m: m.custom_mode == 2)             # ALT_HOLD
    assert gcs.command(mavlink2.MAV_CMD_DO_SET_MODE, 1, 77).result == mavlink2.MAV_RESULT_DENIED
    gcs.mav.set_mode_send(1, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)     # legacy SET_MODE
    assert gcs.recv("HEARTBEAT", cond=lambda m: m.custom_mode == 9)             # SURFACE
    assert gcs.command(31337).result == mavlink2.MAV_RESULT_UNSUPPORTED
    assert gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mavlink2.MAV_RESULT_ACCEPTED
    assert not veh.armed


def test_message_interval_in_vehicle_time(vehicle):
    veh, gcs = vehicle()
    ack = gcs.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink2.MAVLINK_MSG_ID_ATTITUDE, 20000)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    stamps = []
    first = gcs.recv("ATTITUDE")
    for _ in range(10):
        stamps.append(gcs.recv("ATTITUDE").time_boot_ms)
    assert first is not None and set(np.diff(stamps)) == {20}       # every 20 ms of vehicle time
    assert gcs.command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 999, 1000).result == mavlink2.MAV_RESULT_DENIED
    ack = gcs.command(mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_SCALED_PRESSURE)
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    sp = gcs.recv("SCALED_PRESSURE")
    eta = veh.plant.eta
    assert sp.press_abs == pytest.approx(1013.25 + 1000 * 9.80665 * eta[2] / 100, abs=0.05)


def test_pilot_input_only_from_gcs_sysid_and_addressed_to_us(vehicle, plant_fmu):
    veh, gcs = vehicle()
    gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    other = PlainGcs(veh.cfg.listen.rsplit(":", 1)[1], sysid=254)
    try:
        other.mav.manual_control_send(1, 1000, 0, 500, 0, 0)          # not from 255
        gcs.mav.manual_control_send(2, 1000, 0, 500, 0, 0)            # not aimed at system 1
        assert wait_for(lambda: veh.counters["pilot_wrong_sysid"] == 1
                        and veh.counters["pilot_wrong_target"] == 1, 5.0)
        assert veh.counters["pilot_accepted"] == 0 and not np.any(veh.tau)
        gcs.mav.manual_control_send(1, 500, -250, 900, 100, 0, 0, 3, -200, 300)
        assert wait_for(lambda: veh.counters["pilot_accepted"] == 1 and np.any(veh.tau), 5.0)
        # z = 900 is up (0..1000, 500 neutral): a negative (upward) Z in NED
        expected = MAX * np.array([0.5, -0.25, -0.8, 0.3, -0.2, 0.1])
        assert np.allclose(veh.tau, expected)
    finally:
        other.close()


def test_rc_override_channels_and_expiry(vehicle):
    veh, gcs = vehicle(rc_override_timeout=0.3)
    gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.mav.rc_channels_override_send(1, 1, 65535, 65535, 1300, 65535, 1900, 65535, 65535, 65535)
    assert wait_for(lambda: veh.tau[0] > 0, 5.0)
    assert veh.tau[0] == pytest.approx(MAX[0]) and veh.tau[2] == pytest.approx(0.5 * MAX[2])  # ch3 low: down
    # an override older than RC_OVERRIDE_TIME no longer counts (heartbeats keep the GCS alive)
    for _ in range(5):
        gcs.heartbeat()
        time.sleep(0.1)
    assert wait_for(lambda: not np.any(veh.tau), 5.0)


def test_gcs_heartbeat_failsafe_disarms(vehicle):
    veh, gcs = vehicle(fs_gcs_timeout=0.5)
    gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    for _ in range(8):                              # 0.8 s of heartbeats: stays armed
        gcs.heartbeat()
        time.sleep(0.1)
    assert veh.armed
    assert wait_for(lambda: not veh.armed, 5.0)     # then silence: failsafe
    assert veh.counters["gcs_failsafes"] == 1
    assert "failsafe-gcs" in veh.log.kinds()
    st = gcs.recv("STATUSTEXT", cond=lambda m: "failsafe" in str(m.text))
    assert st is not None and st.severity == mavlink2.MAV_SEVERITY_CRITICAL


def test_pilot_input_failsafe_neutralizes(vehicle):
    veh, gcs = vehicle(fs_pilot_timeout=0.3)
    gcs.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.mav.manual_control_send(1, 800, 0, 500, 0, 0)
    assert wait_for(lambda: veh.tau[0] > 0, 5.0)
    for _ in range(6):                              # GCS alive, but no pilot input
        gcs.heartbeat()
        time.sleep(0.1)
    assert wait_for(lambda: not np.any(veh.tau), 5.0)
    assert veh.armed and "failsafe-pilot" in veh.log.kinds()


def test_lockstep_one_step_per_accepted_pilot_input(vehicle):
    veh, gcs = vehicle(lockstep=True, step=0.02)
    t0 = veh.t_us
    for _ in range(5):
        gcs.mav.manual_control_send(1, 0, 0, 500, 0, 0)
    assert wait_for(lambda: veh.counters["steps"] == 5, 5.0)
    gcs.mav.manual_control_send(3, 0, 0, 500, 0, 0)          # not for us: no step
    wait_for(lambda: veh.counters["pilot_wrong_target"] == 1, 5.0)
    assert veh.counters["steps"] == 5 and veh.t_us - t0 == 5 * 20000
    att = gcs.recv("ATTITUDE", cond=lambda m: m.time_boot_ms == 100)   # the frame after step 5
    assert att is not None
