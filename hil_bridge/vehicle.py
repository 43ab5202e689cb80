"""A MAVLink vehicle built on the plant FMU, speaking the ArduSub subset the bridge uses.

For tests, demos and users without an autopilot (``ptnsmc vehicle --listen URI ...``).
It is a simulated vehicle, not a mock of the bridge: the plant FMU (NPS AUV II truth
model) runs in (scaled) real time or in lock step, and the pilot input it accepts drives
the plant's ``tau_ext`` (normalized wrench x ``max_wrench``, DESIGN §10 mapping shared
with the bridge through :mod:`.profiles`).

What it implements, following ArduSub (or ArduRover with ``autopilot="rover"``):

* sends HEARTBEAT (MAV_TYPE_SUBMARINE / SURFACE_BOAT, MAV_AUTOPILOT_ARDUPILOTMEGA, armed
  flag, custom mode; 1 Hz wall clock), SYS_STATUS, ATTITUDE, LOCAL_POSITION_NED,
  GLOBAL_POSITION_INT, SCALED_PRESSURE, COMMAND_ACK, STATUSTEXT;
* streams at the intervals set by ``MAV_CMD_SET_MESSAGE_INTERVAL`` (or the legacy
  REQUEST_DATA_STREAM, which does not override an interval set explicitly);
* accepts MANUAL_CONTROL (and, ArduSub, RC_CHANNELS_OVERRIDE with 65535 = ignore,
  0 = release, 3 s expiry) only from the GCS system id (default 255) and only when
  addressed to its own system id, like ArduSub's GCS_MAVLink handler;
* COMMAND_LONG: ARM_DISARM (400), DO_SET_MODE (176), SET_MESSAGE_INTERVAL (511),
  REQUEST_MESSAGE (512); SET_MODE; SETUP_SIGNING only while disarmed (all-zero key = off);
* failsafes: no GCS heartbeat for ``fs_gcs_timeout`` (default 5 s, ArduSub FS_GCS_ENABLE
  disarm) -> disarm; no pilot input for ``fs_pilot_timeout`` (3 s, FS_PILOT_INPUT) ->
  neutral. Both on the wall clock (a link is a wall-clock thing), whatever the speed-up;
* modes: pilot input drives the wrench directly in every mode (the vehicle has no
  inner attitude loops), except ALT_HOLD/POSHOLD (depth held by a PD loop while the
  vertical stick is neutral), SURFACE (rise at half the vertical wrench until depth 0)
  and, for the rover, HOLD (zero wrench).

Timing: ``lockstep=False`` steps the plant every ``step / speedup`` wall seconds;
``lockstep=True`` steps it once per accepted pilot-input message and then sends one
telemetry frame (all streams, one datagram) -- the SITL-style lock step the bridge's
lock-step mode pairs with. While idle in lock step the latest frame is re-sent every
``lockstep_resend`` s, so that a lost command cannot stall the loop.
"""
from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from controller.vehicle.kinematics import rotation_zyx, wrap_angle

from .clock import Scheduler
from .fmu_host import PlantHost, default_fmu
from .link import Link
from .profiles import (DEFAULT_MAX_WRENCH, ArduSubManualControl, ArduSubRcOverride,
                       RoverManualControl, check_max_wrench)
from .runlog import RunLog
from .signing import Signing
from .telemetry import pressure_for_depth

EARTH_RADIUS = 6378137.0
STREAMS = ("ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SCALED_PRESSURE", "SYS_STATUS")
STREAM_IDS = {mavlink2.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
              mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
              mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
              mavlink2.MAVLINK_MSG_ID_SCALED_PRESSURE: "SCALED_PRESSURE",
              mavlink2.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS"}
#: REQUEST_DATA_STREAM stream ids -> our messages (ArduPilot's grouping)
DATA_STREAMS = {mavlink2.MAV_DATA_STREAM_ALL: STREAMS,
                mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS",),
                mavlink2.MAV_DATA_STREAM_POSITION: ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"),
                mavlink2.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE",),
                mavlink2.MAV_DATA_STREAM_EXTRA2: (),
                mavlink2.MAV_DATA_STREAM_EXTRA3: ("SCALED_PRESSURE",)}
AUTOPILOTS = ("ardusub", "rover")
ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
DENIED = mavlink2.MAV_RESULT_DENIED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
FAILED = mavlink2.MAV_RESULT_FAILED


@dataclass
class VehicleConfig:
    """Settings of the simulated vehicle (units: s, Hz, N / N m, m, deg, hPa, kg/m^3)."""

    listen: str = "udpin:127.0.0.1:14555"
    plant_fmu: str | Path | None = None
    plant_params: dict = field(default_factory=dict)
    autopilot: str = "ardusub"
    system_id: int = 1
    component_id: int = 1
    gcs_system_id: int = 255
    step: float = 0.01
    speedup: float = 1.0
    lockstep: bool = False
    lockstep_resend: float = 0.2
    max_wrench: tuple = DEFAULT_MAX_WRENCH
    gain: float = 1.0
    default_rate_hz: float = 10.0
    fs_gcs_timeout: float = 5.0
    fs_pilot_timeout: float = 3.0
    rc_override_timeout: float = 3.0
    signing_key: bytes | None = None
    home: tuple = (36.6, -121.9)
    surface_pressure: float = 1013.25
    density: float = 1000.0
    duration: float | None = None
    log_dir: str | Path | None = None
    status_json: str | Path | None = None

    def validate(self) -> None:
        if self.autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {self.autopilot!r}")
        for name in ("step", "speedup", "lockstep_resend", "default_rate_hz", "fs_gcs_timeout",
                     "fs_pilot_timeout", "rc_override_timeout", "gain", "density"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name.replace('_', ' ')} must be > 0, got {v!r}")
        if self.step * 1e6 != int(round(self.step * 1e6)):
            raise ValueError(f"step must be a whole number of microseconds, got {self.step!r} s")
        for name in ("system_id", "component_id", "gcs_system_id"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 1 <= v <= 255):
                raise ValueError(f"{name.replace('_', ' ')} must be in 1..255, got {v!r}")
        if self.duration is not None and not self.duration > 0:
            raise ValueError(f"duration must be > 0 s, got {self.duration!r}")
        check_max_wrench(self.max_wrench)


class Vehicle:
    """The plant FMU behind a MAVLink endpoint (see the module docstring)."""

    def __init__(self, config: VehicleConfig, clock=time.perf_counter):
        config.validate()
        self.cfg = config
        self.clock = clock
        self.rover = config.autopilot == "rover"
        self.profile = RoverManualControl() if self.rover else ArduSubManualControl()
        self.mav_type = mavlink2.MAV_TYPE_SURFACE_BOAT if self.rover else mavlink2.MAV_TYPE_SUBMARINE
        self.max_wrench = check_max_wrench(config.max_wrench)
        self.step_us = int(round(config.step * 1e6))
        self.log = RunLog(config.log_dir, "vehicle", clock)
        self.link: Link | None = None
        self.plant: PlantHost | None = None
        self.armed = False
        self.mode = self.profile.mode_number("MANUAL")
        self.t_us = 0
        self.u = np.zeros(6)            # pilot input, normalized
        self.tau = np.zeros(6)          # wrench applied over the last step, N / N m
        self.rc_u = np.zeros(6)
        self.rc_active = False
        self.last_pilot = None          # wall time of the last accepted pilot input
        self.last_rc = None
        self.last_gcs = None            # wall time of the last GCS heartbeat (or pilot input)
        self.depth_hold = None
        self.pilot_log = deque(maxlen=200_000)   # (t_s, kind, u) of accepted pilot inputs
        self.counters = {"pilot_accepted": 0, "pilot_wrong_sysid": 0, "pilot_wrong_target": 0,
                         "commands": 0, "steps": 0, "telemetry_frames": 0, "gcs_failsafes": 0,
                         "pilot_failsafes": 0, "signing_setups": 0, "signing_refused": 0}
        now = 0.0
        self.intervals = {name: int(1e6 / config.default_rate_hz) for name in STREAMS}
        self.intervals["SYS_STATUS"] = 1_000_000
        self.explicit: set = set()
        self.next_due = {name: 0 for name in STREAMS}
        self._last_hb = -math.inf
        self._last_frame = now
        self._pilot_failsafe = False
        self._mute_until = -math.inf
        self._mute_heartbeats = False
        self._stop = threading.Event()
        self._thread = None
        self.ready = threading.Event()
        self.error: BaseException | None = None

    # ================================================================== lifecycle
    def open(self) -> None:
        cfg = self.cfg
        path = cfg.plant_fmu or default_fmu("NpsAuvPlant")
        self.plant = PlantHost(path, cfg.plant_params)
        signing = Signing(cfg.signing_key) if cfg.signing_key else None
        self.link = Link(cfg.listen, cfg.system_id, cfg.component_id, self._on_message,
                         signing=signing, clock=self.clock)
        self.log.event(0.0, "start", f"{cfg.autopilot} vehicle on {cfg.listen}, plant {Path(path).name}, "
                       + ("lock step" if cfg.lockstep else f"real time x{cfg.speedup:g}")
                       + (", signed" if signing else ""))

    def run(self) -> None:
        """Open (if needed), serve until stop()/duration, close. Blocking."""
        try:
            if self.plant is None:
                self.open()
            self.ready.set()
            if self.cfg.lockstep:
                self._run_lockstep()
            else:
                self._run_realtime()
        except BaseException as exc:
            self.error = exc
            self.log.event(self.t, "error", f"{type(exc).__name__}: {exc}")
            raise
        finally:
            self.ready.set()
            self.close()

    def start(self) -> "Vehicle":
        """Run in a background thread (tests, demos); returns once the link is open."""
        self.open()
        self._thread = threading.Thread(target=self._thread_main, name="vehicle", daemon=True)
        self._thread.start()
        self.ready.wait(10.0)
        return self

    def _thread_main(self):
        try:
            self.run()
        except BaseException:
            pass   # kept in self.error

    def stop(self, join: bool = True) -> None:
        self._stop.set()
        if join and self._thread is not None:
            self._thread.join(10.0)

    def close(self) -> None:
        if self.plant is not None:
            self.plant.close()
        status = self.status()
        self.log.summary(status)
        if self.cfg.status_json:
            Path(self.cfg.status_json).write_text(json.dumps(status, indent=2, default=str))
        self.log.close()
        if self.link is not None:
            self.link.close()

    def pause_telemetry(self, seconds: float, heartbeats: bool = False) -> None:
        """Stop sending telemetry (and heartbeats if asked) for ``seconds`` of wall time:
        a simulated telemetry drop-out, for tests and demos of the bridge's watchdog."""
        self._mute_until = self.clock() + seconds
        self._mute_heartbeats = heartbeats
        self.log.event(self.t, "dropout", f"telemetry paused for {seconds:g} s")

    @property
    def t(self) -> float:
        return self.t_us / 1e6

    def status(self) -> dict:
        out = {"t_s": self.t, "armed": self.armed, "mode": self.profile.mode_name(self.mode),
               "mode_number": self.mode, "counters": dict(self.counters),
               "events": [list(e) for e in self.log.events]}
        if self.link is not None:
            out["link"] = self.link.stats.as_dict()
        if self.plant is not None and getattr(self.plant, "y", None) is not None:
            out["eta"] = self.plant.eta.tolist()
            out["nu"] = self.plant.nu.tolist()
        return out

    # ================================================================== loops
    def _run_realtime(self) -> None:
        sched = Scheduler(self.cfg.step / self.cfg.speedup, self.clock)
        sched.start()
        self._send_frame(force=True)
        while not self._stop.is_set():
            _, now = sched.wait(self.link.poll)
            self.physics_step(now)
            sched.done()
            self._periodic(now)
            if self.cfg.duration is not None and self.t >= self.cfg.duration:
                break

    def _run_lockstep(self) -> None:
        self._send_frame(force=True)
        while not self._stop.is_set():
            self.link.poll(0.02)     # pilot inputs step the plant from inside the handler
            now = self.clock()
            if now - self._last_frame > self.cfg.lockstep_resend:
                self._send_frame(force=True)
            self._periodic(now)
            if self.cfg.duration is not None and self.t >= self.cfg.duration:
                break

    def _periodic(self, now: float) -> None:
        cfg = self.cfg
        if now - self._last_hb >= 1.0 and (now >= self._mute_until or not self._mute_heartbeats):
            self._last_hb = now
            self._send_heartbeat()
        if self.link.signing is not None:
            self.link.signing.refresh(self.link.mav)
        if self.armed and self.last_gcs is not None and now - self.last_gcs > cfg.fs_gcs_timeout:
            self.counters["gcs_failsafes"] += 1
            self._disarm(f"failsafe: no GCS heartbeat for {now - self.last_gcs:.1f} s "
                         f"(> {cfg.fs_gcs_timeout:g} s)", "failsafe-gcs")

    # ================================================================== physics
    def wrench(self, now: float) -> np.ndarray:
        """The wrench (N, N m) the vehicle applies now, from mode, arming and pilot input."""
        cfg = self.cfg
        if not self.armed:
            return np.zeros(6)
        pilot_age = math.inf if self.last_pilot is None else now - self.last_pilot
        if pilot_age > cfg.fs_pilot_timeout:
            if not self._pilot_failsafe and self.last_pilot is not None:
                self._pilot_failsafe = True
                self.counters["pilot_failsafes"] += 1
                self.log.event(self.t, "failsafe-pilot", f"no pilot input for {pilot_age:.1f} s: neutral")
            return np.zeros(6)
        u = self.u
        if self.rc_active and self.last_rc is not None and now - self.last_rc <= cfg.rc_override_timeout:
            u = self.rc_u
        tau = u * self.max_wrench
        name = self.profile.mode_name(self.mode)
        eta, nu = self.plant.eta, self.plant.nu
        if name == "SURFACE":
            tau = np.zeros(6)
            if eta[2] > 0.0:
                tau[2] = -0.5 * self.max_wrench[2]      # up (NED z down)
        elif name == "HOLD":
            tau = np.zeros(6)
        elif name in ("ALT_HOLD", "POSHOLD"):
            if abs(u[2]) < 0.05:
                if self.depth_hold is None:
                    self.depth_hold = float(eta[2])
                zmax = self.max_wrench[2]
                w = rotation_zyx(eta[3], eta[4], eta[5])[2] @ nu[:3]   # depth rate
                tau[2] = float(np.clip(-(zmax / 5.0) * (eta[2] - self.depth_hold) - zmax * w, -zmax, zmax))
            else:
                self.depth_hold = None
        return tau

    def physics_step(self, now: float | None = None) -> None:
        """Apply the wrench, step the plant by ``step``, send the telemetry that is due."""
        now = self.clock() if now is None else now
        self.tau = self.wrench(now)
        self.plant.set_wrench(self.tau)
        self.plant.step(self.cfg.step, self.t)
        self.t_us += self.step_us
        self.counters["steps"] += 1
        self._send_frame(force=self.cfg.lockstep)

    # ================================================================== telemetry
    def _send_heartbeat(self) -> None:
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.armed:
            base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink2.MAV_STATE_ACTIVE if self.armed else mavlink2.MAV_STATE_STANDBY
        self.link.send(self.link.mav.heartbeat_encode(self.mav_type, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                      base, self.mode, status))

    def _statustext(self, text: str, severity: int = mavlink2.MAV_SEVERITY_INFO) -> None:
        self.link.send(self.link.mav.statustext_encode(severity, text.encode()[:50]))

    def _message(self, name: str, ms: int):
        mav = self.link.mav
        eta, nu = self.plant.eta, self.plant.nu
        if name == "ATTITUDE":
            return mav.attitude_encode(ms, float(eta[3]), float(eta[4]), float(wrap_angle(eta[5])),
                                       float(nu[3]), float(nu[4]), float(nu[5]))
        R = rotation_zyx(eta[3], eta[4], eta[5])
        v = R @ nu[:3]
        if name == "LOCAL_POSITION_NED":
            return mav.local_position_ned_encode(ms, float(eta[0]), float(eta[1]), float(eta[2]),
                                                 float(v[0]), float(v[1]), float(v[2]))
        if name == "GLOBAL_POSITION_INT":
            lat0, lon0 = self.cfg.home
            lat = lat0 + math.degrees(eta[0] / EARTH_RADIUS)
            lon = lon0 + math.degrees(eta[1] / (EARTH_RADIUS * math.cos(math.radians(lat0))))
            hdg = int(round(math.degrees(eta[5]) * 100.0)) % 36000
            return mav.global_position_int_encode(
                ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(-eta[2] * 1000.0)),
                int(round(-eta[2] * 1000.0)), *(int(round(c * 100.0)) for c in v), hdg)
        if name == "SCALED_PRESSURE":
            p = pressure_for_depth(float(eta[2]), self.cfg.surface_pressure, self.cfg.density)
            return mav.scaled_pressure_encode(ms, p, 0.0, 1500)
        if name == "SYS_STATUS":
            st = self.link.stats
            present = (mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
            drop = int(min(10000, 10000 * st.malformed / max(1, st.datagrams)))
            return mav.sys_status_encode(present, present, present, 0, 16000, -1, -1, drop,
                                         min(st.malformed, 65535), 0, 0, 0, 0)
        raise KeyError(name)

    def _send_frame(self, force: bool = False) -> None:
        """One telemetry frame: every stream that is due (all of them if ``force``), one datagram."""
        now = self.clock()
        if now < self._mute_until:
            return
        ms = self.t_us // 1000
        t_us = self.t_us
        sent = 0
        with self.link.batch():
            for name in STREAMS:
                interval = self.intervals[name]
                if interval <= 0:
                    continue
                if force and name != "SYS_STATUS":
                    due = True
                else:
                    due = t_us >= self.next_due[name]
                if due:
                    self.link.send(self._message(name, ms))
                    sent += 1
                    nxt = self.next_due[name] + interval
                    self.next_due[name] = nxt if nxt > t_us else t_us + interval
        if sent:
            self.counters["telemetry_frames"] += 1
            self._last_frame = now

    # ================================================================== messages
    def _on_message(self, msg, t_rx: float) -> None:
        kind = msg.get_type()
        src = msg.get_srcSystem()
        from_gcs = src == self.cfg.gcs_system_id
        if kind == "HEARTBEAT":
            if from_gcs:
                self.last_gcs = t_rx
        elif kind == "MANUAL_CONTROL":
            self._pilot(msg, t_rx, from_gcs, msg.target)
        elif kind == "RC_CHANNELS_OVERRIDE":
            if self.rover:
                return
            self._pilot(msg, t_rx, from_gcs, msg.target_system)
        elif kind == "COMMAND_LONG":
            self._command_long(msg)
        elif kind == "SET_MODE":
            if msg.target_system == self.cfg.system_id:
                self._set_mode(int(msg.custom_mode), "SET_MODE")
        elif kind == "SETUP_SIGNING":
            self._setup_signing(msg)
        elif kind == "REQUEST_DATA_STREAM":
            if msg.target_system in (0, self.cfg.system_id):
                self._data_stream(msg)

    def _pilot(self, msg, t_rx: float, from_gcs: bool, target: int) -> None:
        if not from_gcs:
            self.counters["pilot_wrong_sysid"] += 1    # ArduSub: only from our GCS
            return
        if target != self.cfg.system_id:
            self.counters["pilot_wrong_target"] += 1   # ... and only aimed at us
            return
        if msg.get_type() == "MANUAL_CONTROL":
            u = self.profile.decode(msg, self.cfg.gain)
            if u is None:
                return
            self.u = u
            kind = "manual"
        else:
            self.rc_u, self.rc_active = ArduSubRcOverride.decode_channels(msg, self.rc_u)
            self.last_rc = t_rx
            u = self.rc_u
            kind = "rc"
        self.counters["pilot_accepted"] += 1
        self.last_pilot = self.last_gcs = t_rx    # pilot input also counts as a GCS heartbeat
        if self._pilot_failsafe:
            self._pilot_failsafe = False
            self.log.event(self.t, "pilot-resumed", "pilot input again")
        self.pilot_log.append((self.t, kind, tuple(float(x) for x in u)))
        if self.cfg.lockstep:
            self.physics_step(t_rx)

    def _ack(self, msg, result: int) -> None:
        self.link.send(self.link.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                        msg.get_srcComponent()))

    def _command_long(self, msg) -> None:
        if msg.target_system not in (0, self.cfg.system_id):
            return
        self.counters["commands"] += 1
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        cmd = msg.command
        if not all(math.isfinite(p) for p in params[:2]):
            self._ack(msg, DENIED)
            return
        if cmd == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            if params[0] == 1.0:
                if not self.armed:
                    self.armed = True
                    self._pilot_failsafe = False
                    self.log.event(self.t, "armed", f"by system {msg.get_srcSystem()}")
                    self._statustext("Arming motors")
                self._ack(msg, ACCEPTED)
                self._send_heartbeat()   # let the GCS see the new state without a 1 s wait
            elif params[0] == 0.0:
                self._disarm(f"by system {msg.get_srcSystem()}", "disarmed")
                self._ack(msg, ACCEPTED)
            else:
                self._ack(msg, DENIED)
        elif cmd == mavlink2.MAV_CMD_DO_SET_MODE:
            if not int(params[0]) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self._ack(msg, DENIED)
            else:
                self._ack(msg, ACCEPTED if self._set_mode(int(params[1]), "DO_SET_MODE") else DENIED)
        elif cmd == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = STREAM_IDS.get(int(params[0]))
            if name is None:
                self._ack(msg, DENIED)
                return
            interval = params[1]
            if interval == 0:
                self.intervals[name] = int(1e6 / self.cfg.default_rate_hz)
                self.explicit.discard(name)
            elif interval < 0:
                self.intervals[name] = 0
                self.explicit.add(name)
            else:
                self.intervals[name] = int(interval)
                self.explicit.add(name)
            self.next_due[name] = self.t_us
            self._ack(msg, ACCEPTED)
        elif cmd == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            name = STREAM_IDS.get(int(params[0]))
            if name is None and int(params[0]) != mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
                self._ack(msg, DENIED)
                return
            self._ack(msg, ACCEPTED)
            if name is None:
                self._send_heartbeat()
            else:
                self.link.send(self._message(name, self.t_us // 1000))
        else:
            self._ack(msg, UNSUPPORTED)

    def _set_mode(self, number: int, how: str) -> bool:
        if number not in self.profile.mode_table or self.profile.mode_table[number] == "INITIALISING":
            self.log.event(self.t, "mode-refused", f"{how}: unknown mode {number}")
            return False
        if number != self.mode:
            self.mode = number
            self.depth_hold = None
            self.log.event(self.t, "mode", f"{self.profile.mode_name(number)} ({number}) by {how}")
            self._send_heartbeat()
        return True

    def _disarm(self, why: str, kind: str) -> None:
        if self.armed:
            self.armed = False
            self.log.event(self.t, kind, why)
            self._statustext("Disarming motors" if kind == "disarmed" else why[:50],
                             mavlink2.MAV_SEVERITY_INFO if kind == "disarmed" else mavlink2.MAV_SEVERITY_CRITICAL)
            self._send_heartbeat()

    def _setup_signing(self, msg) -> None:
        if msg.target_system not in (0, self.cfg.system_id):
            return
        if self.armed:
            # ArduPilot refuses to change keys while armed.
            self.counters["signing_refused"] += 1
            self.log.event(self.t, "signing-refused", "SETUP_SIGNING while armed")
            return
        key = bytes(msg.secret_key)
        self.counters["signing_setups"] += 1
        if not any(key):
            self.link.set_signing(None)
            self.log.event(self.t, "signing", "disabled by SETUP_SIGNING (zero key)")
            return
        signing = Signing(key)
        signing.timestamp = max(signing.timestamp, int(msg.initial_timestamp))
        if self.link.signing is not None and self.link.signing.key == key:
            return   # the repeated copies of one SETUP_SIGNING
        self.link.set_signing(signing)
        self.log.event(self.t, "signing", "enabled by SETUP_SIGNING")

    def _data_stream(self, msg) -> None:
        names = DATA_STREAMS.get(msg.req_stream_id, ())
        rate = msg.req_message_rate
        for name in names:
            if name in self.explicit:
                continue     # an interval set with SET_MESSAGE_INTERVAL wins
            self.intervals[name] = int(1e6 / rate) if (msg.start_stop and rate > 0) else 0
            self.next_due[name] = self.t_us
