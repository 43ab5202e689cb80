"""Vehicle profiles: the controller's body wrench <-> ArduPilot pilot-input messages (DESIGN §10).

The controller FMU outputs a body wrench tau = [X Y Z K M N] (N, N m; NED body axes,
Z down, positive moments by the right-hand rule). A profile normalizes it by a
configurable maximum wrench, u_i = tau_i / tau_max_i, clips u to [-1, 1] (reporting the
axes that saturated) and encodes it as the pilot input the autopilot expects:

ArduSub, ``MANUAL_CONTROL`` (ArduSub/joystick.cpp; DESIGN §10)
    x = 1000 u_X (forward, ch5), y = 1000 u_Y (lateral, ch6),
    z = 500 - 500 u_Z (throttle/vertical, ch3: 0..1000, 500 neutral, up above 500,
    so positive Z = down lowers it), r = 1000 u_N (yaw, ch4), and the extensions
    s = 1000 u_M (pitch, ch1), t = 1000 u_K (roll, ch2), valid only with their
    ``enabled_extensions`` bits (bit 0 pitch, bit 1 roll). ArduSub turns +-1000 into
    +-400 * gain us about 1500.
ArduSub, ``RC_CHANNELS_OVERRIDE``
    ch1 pitch, ch2 roll, ch3 throttle, ch4 yaw, ch5 forward, ch6 lateral, each
    1500 + 400 u (ch3: 1500 - 400 u_Z); 65535 = leave the channel alone, 0 = release it
    to the RC receiver. ArduPilot drops an override after 3 s (RC_OVERRIDE_TIME).
ArduRover (boat), ``MANUAL_CONTROL``
    y = 1000 u_N (steering), z = 1000 u_X (throttle, -1000..1000); the other axes are
    not actuated by a boat.

ArduPilot accepts pilot input only from the GCS system id (``MAV_GCS_SYSID``, older
``SYSID_MYGCS``, default 255) addressed to its own system id. The same tables decode
the messages on the vehicle side (:mod:`hil_bridge.vehicle`), so the two ends cannot
disagree about a sign.
"""
from __future__ import annotations

import math

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .defaults import AXES, DEFAULT_MAX_WRENCH, WRENCH_UNITS

__all__ = ["AXES", "WRENCH_UNITS", "DEFAULT_MAX_WRENCH", "ProfileError", "check_max_wrench", "normalize",
           "Profile", "ArduSubManualControl", "ArduSubRcOverride", "RoverManualControl", "PROFILES",
           "make_profile", "profile_for"]

INT16_MAX = 32767
RC_IGNORE = 65535
RC_RELEASE = 0
PWM_CENTER, PWM_HALF_RANGE = 1500, 400
MANUAL_CONTROL_EXT_PITCH = 1 << 0
MANUAL_CONTROL_EXT_ROLL = 1 << 1


class ProfileError(ValueError):
    """An unknown profile, an unsupported vehicle type or a bad wrench limit."""


def check_max_wrench(max_wrench) -> np.ndarray:
    """The maximum wrench as 6 positive floats (N, N m), or a clear error."""
    try:
        arr = np.array([float(v) for v in max_wrench], dtype=float)
    except (TypeError, ValueError):
        raise ProfileError(f"max wrench must be 6 numbers (N, N, N, N m, N m, N m), got {max_wrench!r}") from None
    if arr.shape != (6,):
        raise ProfileError(f"max wrench must have 6 entries [X Y Z K M N], got {len(arr)}")
    bad = [f"{a}={v:g}" for a, v in zip(AXES, arr) if not (math.isfinite(v) and v > 0.0)]
    if bad:
        raise ProfileError(f"max wrench entries must be finite and > 0, got {', '.join(bad)}")
    return arr


def normalize(tau, max_wrench) -> tuple[np.ndarray, np.ndarray]:
    """u = clip(tau / tau_max, -1, 1) and the mask of saturated axes (|tau| > tau_max).

    Parameters
    ----------
    tau : array (6,)
        Body wrench [X Y Z K M N] in N and N m.
    max_wrench : array (6,)
        Full-scale wrench per axis, N and N m (> 0).
    """
    u = np.asarray(tau, dtype=float) / max_wrench
    saturated = np.abs(u) > 1.0
    np.clip(u, -1.0, 1.0, out=u)
    return u, saturated


def _axis(v: int, scale: float = 1000.0) -> float:
    """One MANUAL_CONTROL axis in [-1, 1]; INT16_MAX marks an invalid axis (-> 0)."""
    if v == INT16_MAX:
        return 0.0
    return max(-1.0, min(1.0, v / scale))


def _pwm(v: float) -> int:
    return int(round(PWM_CENTER + PWM_HALF_RANGE * v))


def _from_pwm(pwm: int) -> float:
    return max(-1.0, min(1.0, (pwm - PWM_CENTER) / PWM_HALF_RANGE))


class Profile:
    """How one autopilot takes a normalized wrench; subclasses fill in the message."""

    name = ""
    autopilot = ""
    #: MAV_TYPEs the profile drives
    mav_types: tuple = ()
    #: axes [X Y Z K M N] the vehicle actually actuates through this message
    actuated = (True,) * 6
    default_mode = ""
    hold_mode = ""
    surface_mode: str | None = None
    mode_table: dict = {}

    def __init__(self):
        self._mav = mavlink2.MAVLink(None)   # only its *_encode methods are used

    def mode_number(self, name: str) -> int:
        """ArduPilot custom mode number for ``name`` (pymavlink's mode table)."""
        by_name = {v: k for k, v in self.mode_table.items()}
        key = str(name).upper()
        if key.isdigit() and int(key) in self.mode_table:
            return int(key)
        if key not in by_name:
            raise ProfileError(f"{self.autopilot} has no mode {name!r}; modes: "
                               + ", ".join(f"{v} ({k})" for k, v in sorted(self.mode_table.items())))
        return by_name[key]

    def mode_name(self, number: int) -> str:
        return self.mode_table.get(int(number), f"mode {number}")

    def encode(self, u, target_system: int, target_component: int):
        raise NotImplementedError

    def neutral(self, target_system: int, target_component: int):
        """The command that asks for zero wrench."""
        return self.encode(np.zeros(6), target_system, target_component)

    def release(self, target_system: int, target_component: int):
        """A message that hands control back on exit, or None if neutral is all there is."""
        return None

    @staticmethod
    def wire(msg) -> tuple:
        """The values that went on the wire (for the command log)."""
        raise NotImplementedError

    wire_names: tuple = ()

    @staticmethod
    def decode(msg, gain: float = 1.0):
        """Normalized wrench u (6) from a received pilot-input message, or None."""
        raise NotImplementedError


class ArduSubManualControl(Profile):
    """ArduSub through MANUAL_CONTROL, with the pitch/roll extensions s and t."""

    name = "ardusub"
    autopilot = "ArduSub"
    mav_types = (mavlink2.MAV_TYPE_SUBMARINE,)
    default_mode = "MANUAL"
    hold_mode = "ALT_HOLD"
    surface_mode = "SURFACE"
    mode_table = dict(mavutil.mode_mapping_sub)
    wire_names = ("x", "y", "z", "r", "s", "t")

    def encode(self, u, target_system, target_component):
        u = np.asarray(u, dtype=float)
        return self._mav.manual_control_encode(
            target_system,
            int(round(1000.0 * u[0])), int(round(1000.0 * u[1])),
            int(round(500.0 - 500.0 * u[2])), int(round(1000.0 * u[5])),
            0, 0, MANUAL_CONTROL_EXT_PITCH | MANUAL_CONTROL_EXT_ROLL,
            int(round(1000.0 * u[4])), int(round(1000.0 * u[3])))

    @staticmethod
    def wire(msg):
        return (msg.x, msg.y, msg.z, msg.r, msg.s, msg.t)

    @staticmethod
    def decode(msg, gain: float = 1.0):
        if msg.get_type() == "MANUAL_CONTROL":
            ext = getattr(msg, "enabled_extensions", 0) or 0
            z = 0.0 if msg.z == INT16_MAX else max(-1.0, min(1.0, (msg.z - 500) / 500.0))
            u = np.array([_axis(msg.x), _axis(msg.y), -z,
                          _axis(msg.t) if ext & MANUAL_CONTROL_EXT_ROLL else 0.0,
                          _axis(msg.s) if ext & MANUAL_CONTROL_EXT_PITCH else 0.0,
                          _axis(msg.r)])
            # ArduSub scales joystick input by its gain (rpyScale = 0.4 gain) and clips the
            # PWM to 1100..1900: full stick at gain g is g of full thrust.
            return np.clip(u * gain, -1.0, 1.0)
        return None


class ArduSubRcOverride(ArduSubManualControl):
    """ArduSub through RC_CHANNELS_OVERRIDE with ArduSub's channel map (ch1..ch6)."""

    name = "ardusub-rc"
    wire_names = ("ch1", "ch2", "ch3", "ch4", "ch5", "ch6")
    #: channel (0-based) of each axis X Y Z K M N and its sign (ch3 is throttle: up > 1500)
    CHANNEL = (4, 5, 2, 1, 0, 3)
    SIGN = (1.0, 1.0, -1.0, 1.0, 1.0, 1.0)

    def encode(self, u, target_system, target_component):
        u = np.asarray(u, dtype=float)
        ch = [RC_IGNORE] * 8
        for axis, (c, s) in enumerate(zip(self.CHANNEL, self.SIGN)):
            ch[c] = _pwm(s * u[axis])
        return self._mav.rc_channels_override_encode(target_system, target_component, *ch)

    def release(self, target_system, target_component):
        ch = [RC_RELEASE] * 6 + [RC_IGNORE] * 2
        return self._mav.rc_channels_override_encode(target_system, target_component, *ch)

    @staticmethod
    def wire(msg):
        return (msg.chan1_raw, msg.chan2_raw, msg.chan3_raw, msg.chan4_raw, msg.chan5_raw, msg.chan6_raw)

    @classmethod
    def decode_channels(cls, msg, previous):
        """Normalized wrench from an override; 65535 keeps ``previous``, 0 releases (-> 0).

        Returns (u, any_channel_set).
        """
        raw = (msg.chan1_raw, msg.chan2_raw, msg.chan3_raw, msg.chan4_raw, msg.chan5_raw,
               msg.chan6_raw)
        u = np.array(previous, dtype=float)
        touched = False
        for axis, (c, s) in enumerate(zip(cls.CHANNEL, cls.SIGN)):
            v = raw[c]
            if v == RC_IGNORE:
                continue
            touched = True
            u[axis] = 0.0 if v == RC_RELEASE else s * _from_pwm(v)
        return u, touched


class RoverManualControl(Profile):
    """ArduRover boat through MANUAL_CONTROL: y steering, z throttle (-1000..1000)."""

    name = "rover"
    autopilot = "ArduRover"
    mav_types = (mavlink2.MAV_TYPE_SURFACE_BOAT, mavlink2.MAV_TYPE_GROUND_ROVER)
    actuated = (True, False, False, False, False, True)
    default_mode = "MANUAL"
    hold_mode = "HOLD"
    surface_mode = None
    mode_table = dict(mavutil.mode_mapping_rover)
    wire_names = ("x", "y", "z", "r")

    def encode(self, u, target_system, target_component):
        u = np.asarray(u, dtype=float)
        return self._mav.manual_control_encode(
            target_system, 0, int(round(1000.0 * u[5])), int(round(1000.0 * u[0])), 0, 0)

    @staticmethod
    def wire(msg):
        return (msg.x, msg.y, msg.z, msg.r)

    @staticmethod
    def decode(msg, gain: float = 1.0):
        if msg.get_type() == "MANUAL_CONTROL":
            return np.array([_axis(msg.z), 0.0, 0.0, 0.0, 0.0, _axis(msg.y)])
        return None


PROFILES = {p.name: p for p in (ArduSubManualControl, ArduSubRcOverride, RoverManualControl)}


def make_profile(name: str) -> Profile:
    """Profile by name: ``ardusub`` (MANUAL_CONTROL), ``ardusub-rc`` (RC override), ``rover``."""
    if name not in PROFILES:
        raise ProfileError(f"unknown vehicle profile {name!r}; profiles: {', '.join(PROFILES)}")
    return PROFILES[name]()


def profile_for(mav_type: int, command: str = "manual") -> Profile:
    """The profile for a vehicle's MAV_TYPE (from its HEARTBEAT).

    ``command`` picks ArduSub's message: ``manual`` (MANUAL_CONTROL) or ``rc`` (override).
    """
    if command not in ("manual", "rc"):
        raise ProfileError(f"command must be 'manual' or 'rc', got {command!r}")
    if mav_type in ArduSubManualControl.mav_types:
        return ArduSubRcOverride() if command == "rc" else ArduSubManualControl()
    if mav_type in RoverManualControl.mav_types:
        if command == "rc":
            raise ProfileError("the rover profile drives MANUAL_CONTROL only (steering, throttle)")
        return RoverManualControl()
    name = mavlink2.enums["MAV_TYPE"].get(mav_type)
    label = name.name if name is not None else str(mav_type)
    raise ProfileError(f"vehicle type {label} is not supported; supported: MAV_TYPE_SUBMARINE "
                       "(ArduSub), MAV_TYPE_SURFACE_BOAT / MAV_TYPE_GROUND_ROVER (ArduRover)")
