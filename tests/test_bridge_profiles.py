"""Wrench <-> pilot-input mapping of the vehicle profiles (DESIGN §10 ArduPilot facts)."""
import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from hil_bridge.profiles import (DEFAULT_MAX_WRENCH, ArduSubManualControl, ArduSubRcOverride,
                                 ProfileError, RoverManualControl, check_max_wrench, make_profile,
                                 normalize, profile_for)

MAX = np.array(DEFAULT_MAX_WRENCH)


def wire_roundtrip(msg):
    """Pack with a real MAVLink 2 packer and decode again: what the vehicle receives."""
    tx = mavlink2.MAVLink(None, 255, 190)
    rx = mavlink2.MAVLink(None, 1, 1)
    return rx.decode(bytearray(msg.pack(tx)))


def test_ardusub_manual_control_axes_and_extensions():
    prof = ArduSubManualControl()
    tau = MAX * np.array([0.5, -0.25, 0.4, -0.1, 0.3, -0.7])   # Z = +0.4: down
    u, sat = normalize(tau, MAX)
    assert not sat.any()
    m = wire_roundtrip(prof.encode(u, 1, 1))
    assert m.get_type() == "MANUAL_CONTROL" and m.target == 1
    assert (m.x, m.y, m.r) == (500, -250, -700)          # forward, lateral, yaw: +-1000
    assert m.z == 300                                     # 0..1000, 500 neutral, down lowers it
    assert (m.s, m.t) == (300, -100)                      # pitch, roll extensions
    assert m.enabled_extensions & 0b11 == 0b11            # s and t flagged valid
    assert np.allclose(ArduSubManualControl.decode(m), u, atol=1e-3)


def test_ardusub_neutral_and_throttle_range():
    prof = ArduSubManualControl()
    n = wire_roundtrip(prof.neutral(1, 1))
    assert (n.x, n.y, n.z, n.r, n.s, n.t) == (0, 0, 500, 0, 0, 0)
    full_up = wire_roundtrip(prof.encode([0, 0, -1, 0, 0, 0], 1, 1))
    full_down = wire_roundtrip(prof.encode([0, 0, 1, 0, 0, 0], 1, 1))
    assert (full_up.z, full_down.z) == (1000, 0)


def test_saturation_is_reported_and_clipped():
    tau = MAX * np.array([2.0, 0.0, -3.0, 0.0, 0.0, 1.0])
    u, sat = normalize(tau, MAX)
    assert list(sat) == [True, False, True, False, False, False]   # exactly 1.0 is not saturated
    assert np.array_equal(u, [1.0, 0.0, -1.0, 0.0, 0.0, 1.0])
    m = wire_roundtrip(ArduSubManualControl().encode(u, 1, 1))
    assert (m.x, m.z, m.r) == (1000, 1000, 1000)


def test_ardusub_rc_override_channel_map():
    prof = ArduSubRcOverride()
    u = np.array([0.5, -0.5, 0.25, 0.1, -0.2, 1.0])
    m = wire_roundtrip(prof.encode(u, 1, 1))
    assert m.get_type() == "RC_CHANNELS_OVERRIDE" and (m.target_system, m.target_component) == (1, 1)
    # ch1 pitch, ch2 roll, ch3 throttle (up > 1500), ch4 yaw, ch5 forward, ch6 lateral
    assert (m.chan1_raw, m.chan2_raw, m.chan3_raw, m.chan4_raw, m.chan5_raw, m.chan6_raw) == \
        (1420, 1540, 1400, 1900, 1700, 1300)
    assert (m.chan7_raw, m.chan8_raw) == (65535, 65535)      # left alone
    rel = wire_roundtrip(prof.release(1, 1))
    assert [rel.chan1_raw, rel.chan2_raw, rel.chan3_raw, rel.chan4_raw, rel.chan5_raw, rel.chan6_raw] == [0] * 6
    back, touched = ArduSubRcOverride.decode_channels(m, np.zeros(6))
    assert touched and np.allclose(back, u, atol=1 / 400)


def test_rc_override_ignore_and_release_semantics():
    tx = mavlink2.MAVLink(None, 255, 190)
    prev = np.array([0.3, 0.3, 0.3, 0.3, 0.3, 0.3])
    ignore_all = tx.rc_channels_override_encode(1, 1, *([65535] * 8))
    u, touched = ArduSubRcOverride.decode_channels(ignore_all, prev)
    assert not touched and np.array_equal(u, prev)
    # ch5 (forward) released, ch4 (yaw) set, the rest ignored
    mixed = tx.rc_channels_override_encode(1, 1, 65535, 65535, 65535, 1100, 0, 65535, 65535, 65535)
    u, touched = ArduSubRcOverride.decode_channels(mixed, prev)
    assert touched
    assert u[0] == 0.0 and u[5] == pytest.approx(-1.0) and np.array_equal(u[[1, 2, 3, 4]], prev[[1, 2, 3, 4]])


def test_rover_steering_and_throttle_only():
    prof = RoverManualControl()
    m = wire_roundtrip(prof.encode([0.6, 0.9, 0.9, 0.9, 0.9, -0.4], 1, 1))
    assert (m.y, m.z) == (-400, 600)                     # steering, throttle (-1000..1000)
    assert (m.x, m.r) == (0, 0)
    n = wire_roundtrip(prof.neutral(1, 1))
    assert (n.y, n.z) == (0, 0)
    assert prof.actuated == (True, False, False, False, False, True)
    assert np.allclose(RoverManualControl.decode(m), [0.6, 0, 0, 0, 0, -0.4])


def test_profile_from_mav_type():
    assert isinstance(profile_for(mavlink2.MAV_TYPE_SUBMARINE), ArduSubManualControl)
    assert isinstance(profile_for(mavlink2.MAV_TYPE_SUBMARINE, "rc"), ArduSubRcOverride)
    assert isinstance(profile_for(mavlink2.MAV_TYPE_SURFACE_BOAT), RoverManualControl)
    with pytest.raises(ProfileError, match="MAV_TYPE_QUADROTOR is not supported"):
        profile_for(mavlink2.MAV_TYPE_QUADROTOR)
    with pytest.raises(ProfileError, match="unknown vehicle profile 'plane'"):
        make_profile("plane")


def test_mode_numbers_are_ardupilots():
    sub, rover = ArduSubManualControl(), RoverManualControl()
    assert [sub.mode_number(m) for m in ("MANUAL", "STABILIZE", "ALT_HOLD", "GUIDED", "SURFACE")] == [19, 0, 2, 4, 9]
    assert [rover.mode_number(m) for m in ("MANUAL", "HOLD", "GUIDED")] == [0, 4, 15]
    with pytest.raises(ProfileError, match="ArduSub has no mode 'LOITER'"):
        sub.mode_number("LOITER")


@pytest.mark.parametrize("bad, msg", [([1, 2, 3], "6 entries"), ([1, 2, 3, 4, 5, 0], "N=0"),
                                      ([1, 2, 3, 4, float("nan"), 6], "M=nan"), ("abc", "6 numbers")])
def test_max_wrench_validation(bad, msg):
    with pytest.raises(ProfileError, match=msg):
        check_max_wrench(bad)


def test_manual_control_invalid_axis_and_gain_on_decode():
    tx = mavlink2.MAVLink(None, 255, 190)
    m = tx.manual_control_encode(1, 32767, 1000, 32767, -1000, 0, 0, 0, 1000, 1000)
    u = ArduSubManualControl.decode(m, gain=0.5)
    # INT16_MAX = axis invalid -> 0; s/t ignored without their extension bits; gain scales
    assert np.allclose(u, [0.0, 0.5, 0.0, 0.0, 0.0, -0.5])
