"""Telemetry -> state (eta, nu), timestamps, staleness, observer (DESIGN §3, §10)."""
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from controller.vehicle.kinematics import rotation_zyx
from hil_bridge.telemetry import KalmanObserver, Telemetry, TelemetryError, pressure_for_depth

TX = mavlink2.MAVLink(None, 1, 1)
RX = mavlink2.MAVLink(None, 255, 190)


def wire(msg):
    return RX.decode(bytearray(msg.pack(TX)))


def attitude(ms, roll, pitch, yaw, p=0.0, q=0.0, r=0.0):
    return wire(TX.attitude_encode(ms, roll, pitch, yaw, p, q, r))


def lpn(ms, x, y, z, vx, vy, vz):
    return wire(TX.local_position_ned_encode(ms, x, y, z, vx, vy, vz))


def test_state_from_attitude_and_local_position():
    tel = Telemetry()
    roll, pitch, yaw = 0.1, -0.2, 2.5
    nu_true = np.array([1.5, -0.3, 0.2, 0.01, -0.02, 0.05])
    v_ned = rotation_zyx(roll, pitch, yaw) @ nu_true[:3]
    assert tel.handle(attitude(100, roll, pitch, yaw, *nu_true[3:]), 1.0) == "new"
    assert tel.handle(lpn(100, 12.0, -4.0, 7.5, *v_ned), 1.0) == "new"
    eta, nu = tel.state()
    assert np.allclose(eta, [12.0, -4.0, 7.5, roll, pitch, yaw], atol=1e-6)   # float32 on the wire
    assert np.allclose(nu, nu_true, atol=1e-6)                               # R^T v_ned, body rates
    assert tel.complete_time() == 100


def test_depth_from_pressure():
    tel = Telemetry(depth_source="pressure", surface_pressure=1013.25, density=1025.0)
    assert tel.required[-1] == "SCALED_PRESSURE"
    tel.handle(attitude(0, 0, 0, 0), 0.0)
    tel.handle(lpn(0, 0, 0, 99.0, 0, 0, 0), 0.0)       # the EKF's z is not used for depth here
    p = pressure_for_depth(12.5, 1013.25, 1025.0)
    tel.handle(wire(TX.scaled_pressure_encode(0, p, 0.0, 1500)), 0.0)
    eta, _ = tel.state()
    assert eta[2] == pytest.approx(12.5, abs=2e-3)          # float32 hPa: ~1 mm
    tel2 = Telemetry(depth_source="pressure2")
    assert tel2.required[-1] == "SCALED_PRESSURE2"


def test_age_is_that_of_the_oldest_required_sample():
    tel = Telemetry()
    assert tel.age(5.0) == math.inf
    tel.handle(attitude(0, 0, 0, 0), 1.0)
    assert tel.age(5.0) == math.inf                         # LOCAL_POSITION_NED still missing
    tel.handle(lpn(0, 0, 0, 0, 0, 0, 0), 2.0)
    tel.handle(attitude(20, 0, 0, 0), 3.0)
    assert tel.age(3.5) == pytest.approx(1.5)               # position stream is the old one
    assert tel.complete_time() is None                      # 20 ms vs 0 ms: not one frame


def test_out_of_order_repeat_and_reboot():
    tel = Telemetry()
    assert tel.handle(attitude(3000, 0.1, 0, 0), 0.0) == "new"
    assert tel.handle(attitude(2980, 0.2, 0, 0), 0.1) == "old"      # late packet: ignored
    assert tel.latest["ATTITUDE"][2][0] == pytest.approx(0.1)
    assert tel.handle(attitude(3000, 0.1, 0, 0), 0.2) == "repeat"
    assert tel.repeat_pending and tel.duplicates == 1
    assert tel.latest["ATTITUDE"][1] == 0.0                 # a repeat does not refresh the age
    assert tel.handle(attitude(5, 0.3, 0, 0), 0.3) == "reboot"
    assert tel.reboots == 1 and set(tel.latest) == {"ATTITUDE"}


def test_non_finite_samples_are_rejected():
    tel = Telemetry()
    assert tel.handle(attitude(10, float("nan"), 0, 0), 0.0) == "old"
    assert "ATTITUDE" not in tel.latest and tel.non_finite == 1


@pytest.mark.parametrize("kw, msg", [({"depth_source": "sonar"}, "depth source must be one of"),
                                     ({"density": 0.0}, "density must be > 0"),
                                     ({"surface_pressure": -1.0}, "surface pressure must be > 0")])
def test_bad_settings(kw, msg):
    with pytest.raises(TelemetryError, match=msg):
        Telemetry(**kw)


def test_kalman_observer_predicts_constant_velocity_and_wraps_yaw():
    obs = KalmanObserver()
    rng = np.random.default_rng(3)
    v = np.array([1.0, 0.5, 0.1])
    yaw_rate = 0.4
    for k in range(200):                    # 10 s at 20 Hz, yaw passes through +-pi
        t = 0.05 * k
        yaw = (2.0 + yaw_rate * t + math.pi) % (2 * math.pi) - math.pi
        eta = np.array([*(v * t), 0.0, 0.0, yaw]) + rng.normal(0, 0.005, 6)
        R = rotation_zyx(0.0, 0.0, yaw)
        nu = np.concatenate([R.T @ v, [0.0, 0.0, yaw_rate]])
        obs.update(t, eta, nu)
    eta_p, nu_p = obs.estimate(10.0 + 0.05)       # predict one step ahead
    assert np.allclose(eta_p[:3], v * 10.0, atol=0.05)
    assert np.allclose(nu_p[5], yaw_rate, atol=0.02)
    # the filtered yaw follows the wrapped measurement without a 2 pi jump
    yaw_true = 2.0 + yaw_rate * 10.0
    assert abs(((eta_p[5] - yaw_true + math.pi) % (2 * math.pi)) - math.pi) < 0.05
