"""The bridge: the controller FMU drives a MAVLink vehicle at a fixed rate (DESIGN §10).

``Bridge(config).run()`` (``ptnsmc bridge --connect URI ...``):

1. instantiates the controller FMU with FMPy (before touching the vehicle, so that a bad
   parameter fails fast);
2. opens the link, sends GCS heartbeats (1 Hz) and waits for a vehicle HEARTBEAT:
   system/component id and MAV_TYPE pick the profile (:mod:`.profiles`);
3. optionally hands the vehicle a signing key (SETUP_SIGNING, only while disarmed) and
   then signs everything and accepts only signed frames;
4. requests its telemetry with ``MAV_CMD_SET_MESSAGE_INTERVAL``, sets the mode
   (``MAV_CMD_DO_SET_MODE``; ArduSub MANUAL by default, so that ArduSub's own attitude
   and depth loops do not fight the controller), and arms only with ``arm=True``;
5. every period: state from telemetry -> watchdog and envelope -> controller FMU
   ``doStep(t, h)`` -> wrench -> normalized pilot input -> MAVLink; a stale state or a
   lost link gives a neutral command in that same period;
6. on every exit (end of run, error, Ctrl-C): neutral commands, RC release, disarm,
   logs closed.

Timing modes:

* real time (default): ticks on the wall clock every ``h / time_scale`` s; with
  ``time_scale`` > 1 the vehicle must run its plant equally faster;
* lock step (``lockstep=True``): each control step waits for a complete telemetry set
  with a newer ``time_boot_ms`` and the controller time is the vehicle's time. With the
  project's vehicle in lock step (``ptnsmc vehicle --lockstep``) one command = one
  physics step, the loop is exactly the co-simulation master's Gauss-Seidel order, and
  60 simulated seconds take a few wall seconds (tests, demos).
"""
from __future__ import annotations

import gc
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .clock import CpuMeter, Scheduler, set_timer_slack
from .fmu_host import ControllerHost, default_fmu
from .link import Link, parse_uri
from .profiles import DEFAULT_MAX_WRENCH, check_max_wrench, make_profile, normalize, profile_for
from .runlog import RunLog
from .safety import CommandLimiter, Envelope, Watchdog
from .signing import Signing, setup_signing_message
from .telemetry import KalmanObserver, Telemetry

MSG_IDS = {"ATTITUDE": mavlink2.MAVLINK_MSG_ID_ATTITUDE,
           "LOCAL_POSITION_NED": mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
           "GLOBAL_POSITION_INT": mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
           "SCALED_PRESSURE": mavlink2.MAVLINK_MSG_ID_SCALED_PRESSURE,
           "SCALED_PRESSURE2": mavlink2.MAVLINK_MSG_ID_SCALED_PRESSURE2,
           "SCALED_PRESSURE3": mavlink2.MAVLINK_MSG_ID_SCALED_PRESSURE3,
           "SYS_STATUS": mavlink2.MAVLINK_MSG_ID_SYS_STATUS}
NOT_VEHICLES = {mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink2.MAV_TYPE_ANTENNA_TRACKER, mavlink2.MAV_TYPE_GIMBAL,
                mavlink2.MAV_TYPE_CAMERA, mavlink2.MAV_TYPE_ADSB}
ENVELOPE_ACTIONS = ("surface", "hold", "neutral")
RESULT_NAMES = {k: v.name for k, v in mavlink2.enums["MAV_RESULT"].items()}


class BridgeError(RuntimeError):
    """The bridge cannot (continue to) control the vehicle; the message says why."""


@dataclass
class BridgeConfig:
    """Everything the bridge needs, with the defaults a user would expect.

    Units: rates Hz, times s (``duration`` in controller time), wrench N / N m,
    depths and distances m, pressure hPa, density kg/m^3.
    """

    connect: str = "udpin:0.0.0.0:14550"
    controller_fmu: str | Path | None = None
    controller_params: dict = field(default_factory=dict)
    rate_hz: float = 50.0
    duration: float | None = None
    time_scale: float = 1.0
    lockstep: bool = False
    profile: str = "auto"                 # auto, ardusub, ardusub-rc, rover
    command: str = "manual"               # ArduSub message with profile auto: manual | rc
    max_wrench: tuple = DEFAULT_MAX_WRENCH
    limit_controller: bool = True         # give the controller tau_limit = max_wrench
    mode: str | None = None               # default: the profile's (ArduSub MANUAL, Rover MANUAL)
    arm: bool = False
    disarm_on_exit: bool = True
    source_system: int = 255
    source_component: int = 190           # MAV_COMP_ID_MISSIONPLANNER
    target_system: int | None = None
    stale_timeout: float = 0.5
    heartbeat_timeout: float = 3.0
    connect_timeout: float = 30.0
    telemetry_rate_hz: float | None = None  # default: the control rate
    depth_source: str = "position"
    surface_pressure: float = 1013.25
    density: float = 1000.0
    observer: str = "none"                # none | kf
    max_depth: float | None = None
    geofence_radius: float | None = None
    geofence_center: tuple = (0.0, 0.0)
    envelope_action: str = "surface"
    max_command_rate_hz: float | None = None   # default: 2 x control rate
    slew_limit: float | None = None
    signing_key: bytes | None = None
    setup_signing: bool = False
    signing_link_id: int = 0
    log_dir: str | Path | None = None
    tlog: bool = False
    realtime_tuning: bool = True          # timer slack, gc.freeze (real-time mode)
    rt_priority: int | None = None        # SCHED_FIFO priority 1..99 (needs CAP_SYS_NICE)

    def validate(self) -> None:
        parse_uri(self.connect)          # a bad URI fails before anything is created
        for name in ("rate_hz", "time_scale", "stale_timeout", "heartbeat_timeout", "connect_timeout"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name.replace('_', ' ')} must be > 0, got {v!r}")
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be > 0 s, got {self.duration!r}")
        if self.observer not in ("none", "kf"):
            raise ValueError(f"observer must be 'none' or 'kf', got {self.observer!r}")
        if self.envelope_action not in ENVELOPE_ACTIONS:
            raise ValueError(f"envelope action must be one of {', '.join(ENVELOPE_ACTIONS)}, "
                             f"got {self.envelope_action!r}")
        if self.rt_priority is not None and not (isinstance(self.rt_priority, int) and 1 <= self.rt_priority <= 99):
            raise ValueError(f"rt priority must be an integer in 1..99, got {self.rt_priority!r}")
        if self.setup_signing and self.signing_key is None:
            raise ValueError("setup_signing needs a signing key (--signing-key FILE)")
        check_max_wrench(self.max_wrench)


class Bridge:
    """Controller FMU <-> MAVLink vehicle at a fixed rate (see the module docstring)."""

    def __init__(self, config: BridgeConfig, clock=time.perf_counter):
        config.validate()
        self.cfg = config
        self.clock = clock
        self.h = 1.0 / config.rate_hz
        self.max_wrench = check_max_wrench(config.max_wrench)
        self.telemetry = Telemetry(config.depth_source, config.surface_pressure, config.density)
        self.watchdog = Watchdog(config.stale_timeout, config.heartbeat_timeout)
        self.envelope = Envelope(config.max_depth, config.geofence_radius, tuple(config.geofence_center))
        rate_cap = config.max_command_rate_hz or 2.0 * config.rate_hz * config.time_scale
        self.limiter = CommandLimiter(rate_cap if not config.lockstep else None, config.slew_limit)
        self.observer = KalmanObserver() if config.observer == "kf" else None
        self.log = RunLog(config.log_dir, "bridge", clock)
        self.link: Link | None = None
        self.controller: ControllerHost | None = None
        self.profile = None
        self.target_system = self.target_component = None
        self.vehicle_type = None
        self.last_heartbeat = -math.inf
        self.vehicle_armed = False
        self.vehicle_mode = None
        self.acks: dict = {}
        self.armed_by_us = False
        self.breach: str | None = None
        self.scheduler: Scheduler | None = None
        self.cpu = CpuMeter()
        self.counters = {"steps": 0, "control_steps": 0, "neutral_steps": 0, "commands_sent": 0,
                         "saturated_steps": 0, "lockstep_resends": 0, "other_systems": 0,
                         "vehicle_heartbeats": 0}
        self._stop = False
        self._last_msg = None
        self._last_send = -math.inf
        self._obs_version = -1
        self._last_hb_sent = -math.inf
        self._last_rerequest = -math.inf
        self._last_mode_request = -math.inf
        self._disarmed_warned = False
        self.summary: dict = {}
        self._loop_wall = 0.0

    # ================================================================== public
    def stop(self) -> None:
        """Ask the loop to end after the current period (thread-safe)."""
        self._stop = True

    def run(self) -> dict:
        """Connect, set up, control until ``duration``/``stop()``/Ctrl-C, shut down; returns the summary."""
        interrupted = False
        try:
            self._open_controller()
            self._open_link()
            self._discover()
            if self.cfg.setup_signing:
                self._hand_over_signing_key()
            self._configure_vehicle()
            self._wait_first_telemetry()
            if self.cfg.lockstep:
                self._loop_lockstep()
            else:
                self._loop_realtime()
        except KeyboardInterrupt:
            interrupted = True
            self.log.event(None, "interrupted", "Ctrl-C / SIGTERM: neutralizing and disarming")
        except Exception as exc:
            self.log.event(None, "error", f"{type(exc).__name__}: {exc}")
            raise
        finally:
            self._shutdown()
        if interrupted:
            raise KeyboardInterrupt
        return self.summary

    # ================================================================== set-up
    def _open_controller(self) -> None:
        params = dict(self.cfg.controller_params)
        if self.cfg.limit_controller:
            # The vehicle clips at the normalization limit anyway: telling the controller
            # keeps its saturation flag and the network's anti-windup truthful.
            for i, lim in enumerate(self.max_wrench):
                params.setdefault(f"tau_limit[{i + 1}]", float(lim))
        path = self.cfg.controller_fmu or default_fmu("PtnsmcController")
        self.controller = ControllerHost(path, params)
        self.log.event(None, "controller", f"{Path(path).name} instantiated "
                       f"({len(params)} parameters), h = {self.h:g} s")

    def _open_link(self) -> None:
        cfg = self.cfg
        signing = None
        if cfg.signing_key is not None and not cfg.setup_signing:
            signing = Signing(cfg.signing_key, cfg.signing_link_id)
        tlog = (Path(cfg.log_dir) / "bridge.tlog") if (cfg.tlog and cfg.log_dir) else None
        self.link = Link(cfg.connect, cfg.source_system, cfg.source_component, self._on_message,
                         signing=signing, tlog=tlog, clock=self.clock)
        self.log.event(None, "link", f"opened {cfg.connect}" + (" (signed)" if signing else ""))

    def _heartbeat(self, now: float, force: bool = False) -> None:
        if force or now - self._last_hb_sent >= 1.0:
            self._last_hb_sent = now
            self.link.send(self.link.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE))
            if self.link.signing is not None:
                self.link.signing.refresh(self.link.mav)

    def _pump(self, seconds: float, until=None) -> bool:
        """Handle the link for up to ``seconds`` (heartbeats continue); True if ``until()``."""
        end = self.clock() + seconds
        while True:
            if until is not None and until():
                return True
            now = self.clock()
            if now >= end:
                return False
            self._heartbeat(now)
            self.link.poll(min(0.02, end - now))

    def _discover(self) -> None:
        cfg = self.cfg
        self._heartbeat(self.clock(), force=True)
        # Ask for a HEARTBEAT at once (MAV_CMD_REQUEST_MESSAGE, broadcast) rather than wait
        # up to a second for the next one; a vehicle that ignores it still sends its own.
        ask = self.link.mav.command_long_encode(0, 0, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0,
                                                mavlink2.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0)
        found = lambda: self.target_system is not None  # noqa: E731
        end = self.clock() + cfg.connect_timeout
        while not found() and self.clock() < end:
            self.link.send(ask)
            self._pump(min(0.25, max(0.0, end - self.clock())), found)
        if not found():
            hint = ""
            st = self.link.stats
            if st.unsigned_rejected:
                hint = (f"; {st.unsigned_rejected} unsigned frames were rejected: does the vehicle "
                        "have the key (or use setup_signing)?")
            elif st.bad_signature:
                hint = f"; {st.bad_signature} frames had a bad signature: is the key the same?"
            elif st.packets == 0:
                hint = "; nothing valid arrived (is the vehicle running and sending to this address?)"
            raise BridgeError(f"no vehicle HEARTBEAT on {cfg.connect} within {cfg.connect_timeout:g} s{hint}")
        if cfg.profile == "auto":
            self.profile = profile_for(self.vehicle_type, cfg.command)
        else:
            self.profile = make_profile(cfg.profile)
            if self.vehicle_type not in self.profile.mav_types:
                self.log.event(None, "warning", f"profile {self.profile.name} forced on MAV_TYPE {self.vehicle_type}")
        self.log.event(None, "vehicle", f"system {self.target_system} component {self.target_component} "
                       f"MAV_TYPE {self.vehicle_type}: profile {self.profile.name}")
        self._write_header()

    def _hand_over_signing_key(self) -> None:
        """SETUP_SIGNING while disarmed, then sign; confirmed by a validly signed heartbeat."""
        if self.vehicle_armed:
            raise BridgeError("the vehicle is armed: ArduPilot accepts SETUP_SIGNING only while disarmed")
        signing = Signing(self.cfg.signing_key, self.cfg.signing_link_id)
        msg = setup_signing_message(self.link.mav, self.target_system, self.target_component,
                                    signing.key, signing.timestamp)
        for _ in range(3):   # no ACK exists for SETUP_SIGNING: send it a few times
            self.link.send(msg)
        self.link.set_signing(signing)
        ok0 = self.link.stats.signed_ok
        if not self._pump(3.0, lambda: self.link.stats.signed_ok > ok0 and self.clock() - self.last_heartbeat < 1.5):
            raise BridgeError("the vehicle did not answer with signed frames after SETUP_SIGNING "
                              "(armed, or signing not supported on that link?)")
        self.log.event(None, "signing", "key handed over with SETUP_SIGNING; link signed")

    def command_long(self, command: int, *params, timeout: float = 1.5, retries: int = 2) -> int | None:
        """COMMAND_LONG to the vehicle, waiting for its COMMAND_ACK; returns MAV_RESULT or None."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries + 1):
            self.acks.pop(command, None)
            self.link.send(self.link.mav.command_long_encode(
                self.target_system, self.target_component, command, attempt, *p))
            if self._pump(timeout, lambda: command in self.acks):
                return self.acks[command][0]
        return None

    def set_message_interval(self, name: str, rate_hz: float) -> int | None:
        interval_us = int(round(1e6 / rate_hz)) if rate_hz > 0 else -1
        return self.command_long(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, MSG_IDS[name], interval_us,
                                 timeout=0.5, retries=2)

    def _request_streams(self) -> None:
        # Intervals are in the vehicle's time base (SITL scales them with its speed-up).
        rate = self.cfg.telemetry_rate_hz or self.cfg.rate_hz
        for name in self.telemetry.required:
            result = self.set_message_interval(name, rate)
            if result != mavlink2.MAV_RESULT_ACCEPTED:
                self.log.event(None, "warning", f"SET_MESSAGE_INTERVAL({name}, {rate:g} Hz): "
                               + ("no COMMAND_ACK" if result is None else RESULT_NAMES.get(result, result)))
        self.set_message_interval("SYS_STATUS", 1.0)

    def request_mode(self, name: str, wait: bool = True) -> bool:
        number = self.profile.mode_number(name)
        if not wait:
            self.link.send(self.link.mav.command_long_encode(
                self.target_system, self.target_component, mavlink2.MAV_CMD_DO_SET_MODE, 0,
                mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number, 0, 0, 0, 0, 0))
            return True
        result = self.command_long(mavlink2.MAV_CMD_DO_SET_MODE,
                                   mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
        ok = self._pump(2.0, lambda: self.vehicle_mode == number)
        self.log.event(None, "mode", f"{name} ({number}): "
                       + (RESULT_NAMES.get(result, "no ack") if result is not None else "no ack")
                       + ("" if ok else ", heartbeat does not show it"))
        return ok

    def _configure_vehicle(self) -> None:
        self._request_streams()
        mode = self.cfg.mode or self.profile.default_mode
        if not self.request_mode(mode):
            raise BridgeError(f"the vehicle did not switch to {mode} "
                              f"(it reports {self.profile.mode_name(self.vehicle_mode)})")
        if self.cfg.arm:
            result = self.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if result != mavlink2.MAV_RESULT_ACCEPTED or not self._pump(3.0, lambda: self.vehicle_armed):
                raise BridgeError("the vehicle refused to arm ("
                                  + (RESULT_NAMES.get(result, result) if result is not None else "no COMMAND_ACK")
                                  + ")")
            self.armed_by_us = True
            self.log.event(None, "armed", "armed on request (--arm)")

    def _wait_first_telemetry(self) -> None:
        cfg = self.cfg
        if cfg.lockstep:
            ready = lambda: self.telemetry.complete_time() is not None  # noqa: E731
        else:
            ready = lambda: self.telemetry.age(self.clock()) < cfg.stale_timeout  # noqa: E731
        if not self._pump(cfg.connect_timeout, ready):
            missing = [k for k in self.telemetry.required if k not in self.telemetry.latest]
            raise BridgeError(f"no fresh {', '.join(missing) or 'telemetry'} from the vehicle within "
                              f"{cfg.connect_timeout:g} s (requested with SET_MESSAGE_INTERVAL)")

    # ================================================================== messages
    def _on_message(self, msg, t_rx: float) -> None:
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if self.target_system is None:
            if kind == "HEARTBEAT" and msg.type not in NOT_VEHICLES \
                    and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID \
                    and (self.cfg.target_system is None or src == self.cfg.target_system):
                self.target_system, self.target_component = src, msg.get_srcComponent()
                self.vehicle_type = msg.type
                self._vehicle_heartbeat(msg, t_rx)
            return
        if src != self.target_system:
            self.counters["other_systems"] += 1
            return
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() == self.target_component:
                self._vehicle_heartbeat(msg, t_rx)
        elif kind == "COMMAND_ACK":
            self.acks[msg.command] = (msg.result, t_rx)
        elif kind == "STATUSTEXT":
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
            self.log.event(None, "statustext", text)
        else:
            if self.telemetry.handle(msg, t_rx) == "reboot":
                self.log.event(None, "vehicle-reboot", "time_boot_ms jumped back: vehicle rebooted")

    def _vehicle_heartbeat(self, msg, t_rx: float) -> None:
        self.last_heartbeat = t_rx
        self.counters["vehicle_heartbeats"] += 1
        armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        if armed != self.vehicle_armed and self.profile is not None:
            self.log.event(None, "vehicle-armed" if armed else "vehicle-disarmed", "from HEARTBEAT")
        self.vehicle_armed = armed
        if self.vehicle_mode is not None and msg.custom_mode != self.vehicle_mode and self.profile is not None:
            self.log.event(None, "vehicle-mode", self.profile.mode_name(msg.custom_mode))
        self.vehicle_mode = msg.custom_mode

    # ================================================================== control
    def _write_header(self) -> None:
        cols = ["k", "t_s", "wall_s", "late_ms", "age_s", "neutral"]
        cols += [f"eta{i}" for i in range(1, 7)] + [f"nu{i}" for i in range(1, 7)]
        cols += [f"tau{i}" for i in range(1, 7)] + [f"u{i}" for i in range(1, 7)]
        cols += list(self.profile.wire_names) + ["e_norm", "s_norm", "sat_ctrl", "sat_axes"]
        self._nan_wire = (float("nan"),) * len(self.profile.wire_names)
        self.log.header(cols)

    def _state(self, now: float):
        """(eta, nu) for the controller: the latest telemetry or the observer's estimate.

        The observer runs on controller time: in lock step the vehicle's time_boot_ms (the
        frame is current, no prediction), in real time the arrival time of the newest
        sample, predicted to the control instant ``now`` (compensating the telemetry age).
        """
        eta, nu = self.telemetry.state()
        if self.observer is None:
            return eta, nu
        if self.cfg.lockstep:
            t_meas = t_est = self.telemetry.latest["ATTITUDE"][0] / 1000.0
        else:
            t_meas = max(s[1] for s in self.telemetry.latest.values()) * self.cfg.time_scale
            t_est = now * self.cfg.time_scale
        if self.telemetry.version != self._obs_version:
            self._obs_version = self.telemetry.version
            self.observer.update(t_meas, eta, nu)
        return self.observer.estimate(t_est)

    def _send(self, msg, now: float, force: bool = False) -> bool:
        if not self.limiter.allow(now, force):
            return False
        self.link.send(msg)
        self._last_msg, self._last_send = msg, now
        self.counters["commands_sent"] += 1
        return True

    def control_step(self, k: int, t: float, now: float, late: float = 0.0, fresh: bool = True) -> None:
        """One control period at controller time ``t``: safety, controller, command, log row."""
        cfg = self.cfg
        tel = self.telemetry
        if not cfg.lockstep:
            age = tel.age(now)
        elif fresh:
            # Lock step: the vehicle waits for this command, so a new frame is current
            # however long ago (in wall time) it arrived.
            age = 0.0
        else:       # lock step: no new telemetry frame within the stale timeout
            age = math.nextafter(cfg.stale_timeout, math.inf)
        reason, changed = self.watchdog.check(age, now - self.last_heartbeat)
        if changed:
            self.log.event(t, "neutral" if reason else "resume", reason or "telemetry fresh again")
        have_state = all(kk in tel.latest for kk in tel.required)
        eta = nu = None
        if have_state:
            eta, nu = self._state(now)
        if reason is None and self.breach is None and self.envelope.active:
            breach = self.envelope.check(eta)
            if breach:
                self.breach = breach
                self.log.event(t, "envelope", breach)
        if self.breach is not None:
            reason = reason or self.breach
            self._envelope_action(now)
        if reason is None and not self.vehicle_armed and not self._disarmed_warned:
            self._disarmed_warned = True
            self.log.event(t, "warning", "vehicle is disarmed: commands are ignored until it is armed")
        nan6 = (float("nan"),) * 6
        if reason is not None:
            msg = self.profile.neutral(self.target_system, self.target_component)
            self.limiter.reset()
            self._send(msg, now, force=True)
            self.counters["neutral_steps"] += 1
            row_tau, row_u = nan6, (0.0,) * 6
            e_norm = s_norm = sat_ctrl = float("nan")
            sat_mask = 0
        else:
            out = self.controller.step(t, self.h, eta, nu)
            tau = out[0:6]
            u, sat = normalize(tau, self.max_wrench)
            sat &= np.array(self.profile.actuated)
            u = self.limiter.slew(u, self.h)
            msg = self.profile.encode(u, self.target_system, self.target_component)
            self._send(msg, now)
            self.counters["control_steps"] += 1
            sat_mask = int(sum(1 << i for i in range(6) if sat[i]))
            e_norm, s_norm, sat_ctrl = float(out[12]), float(out[13]), float(out[14])
            # Saturation: the normalization clipped an axis, or the controller clipped its
            # wrench at tau_limit (which the bridge sets to the same maximum wrench).
            if sat_mask or sat_ctrl > 0.5:
                self.counters["saturated_steps"] += 1
            row_tau, row_u = tuple(tau.tolist()), tuple(u.tolist())
        self.counters["steps"] += 1
        if self.log.dir is not None:
            wire = self.profile.wire(msg) if msg is not None else self._nan_wire
            self.log.step((k, float(t), float(now - self.log.t0), float(late * 1e3),
                           float(age) if math.isfinite(age) else float("nan"),
                           1 if reason else 0,
                           *(tuple(eta.tolist()) if eta is not None else nan6),
                           *(tuple(nu.tolist()) if nu is not None else nan6),
                           *row_tau, *row_u, *wire, e_norm, s_norm, sat_ctrl, sat_mask))

    def _envelope_action(self, now: float) -> None:
        action = self.cfg.envelope_action
        if action == "neutral":
            return
        name = self.profile.surface_mode if action == "surface" and self.profile.surface_mode \
            else self.profile.hold_mode
        number = self.profile.mode_number(name)
        if self.vehicle_mode != number and now - self._last_mode_request > 1.0:
            self._last_mode_request = now
            self.request_mode(name, wait=False)
            self.log.event(None, "mode-request", f"{name} ({number}) after envelope breach")

    def _housekeeping(self, now: float) -> None:
        self._heartbeat(now)
        # ArduPilot forgets message intervals on reboot, and a GCS may change them:
        # re-request when the state has been stale for a while.
        if self.telemetry.age(now) > max(2.0, 4 * self.cfg.stale_timeout) and now - self._last_rerequest > 2.0:
            self._last_rerequest = now
            rate = self.cfg.telemetry_rate_hz or self.cfg.rate_hz
            for name in self.telemetry.required:
                interval_us = int(round(1e6 / rate))
                self.link.send(self.link.mav.command_long_encode(
                    self.target_system, self.target_component, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                    0, MSG_IDS[name], interval_us, 0, 0, 0, 0, 0))

    def _realtime_tuning(self) -> None:
        if self.cfg.rt_priority is not None:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.cfg.rt_priority))
                self.log.event(None, "realtime", f"SCHED_FIFO priority {self.cfg.rt_priority}")
            except (PermissionError, OSError, AttributeError) as exc:
                self.log.event(None, "warning", f"cannot use SCHED_FIFO ({exc}); running at normal priority")
        if self.cfg.realtime_tuning:
            set_timer_slack(1000)
            # Everything allocated so far is long-lived: keep the collector off it, so that
            # a full collection cannot stall a control period.
            gc.collect()
            gc.freeze()

    def _loop_realtime(self) -> None:
        cfg = self.cfg
        period = self.h / cfg.time_scale
        self.scheduler = sched = Scheduler(period, self.clock)
        self._realtime_tuning()
        n_max = math.inf if cfg.duration is None else int(round(cfg.duration / self.h))
        self.cpu.start()
        wall0 = self.clock()
        poll = self.link.poll
        sched.start()
        try:
            while not self._stop:
                k, now = sched.wait(poll)
                if k > n_max:
                    break
                self.control_step(k, k * self.h, now, now - sched.deadline(k))
                sched.done()
                self._housekeeping(now)
        finally:
            self._loop_wall = self.clock() - wall0
            self.cpu_share = self.cpu.share()

    def _loop_lockstep(self) -> None:
        cfg = self.cfg
        tel = self.telemetry
        last_ms = None
        ms0 = None
        k = 0
        self.cpu.start()
        wall0 = self.clock()
        try:
            while not self._stop:
                deadline = self.clock() + cfg.stale_timeout
                fresh = False
                while True:
                    ms = tel.complete_time()
                    if ms is not None and (last_ms is None or ms > last_ms):
                        fresh = True
                        break
                    now = self.clock()
                    if tel.repeat_pending:
                        tel.repeat_pending = False
                        # The vehicle re-sent the state we already answered: our command was
                        # lost. Send it again (the vehicle steps once per command).
                        if self._last_msg is not None and now - self._last_send > 0.1:
                            self.link.send(self._last_msg)
                            self._last_send = now
                            self.counters["lockstep_resends"] += 1
                    if now >= deadline:
                        break
                    self._heartbeat(now)
                    self.link.poll(min(0.05, deadline - now))
                now = self.clock()
                if fresh:
                    if ms0 is None:
                        ms0 = ms
                    if tel.reboots and last_ms is not None and ms < last_ms:
                        raise BridgeError("the vehicle rebooted during a lock-step run")
                    t = (ms - ms0) / 1000.0
                    if cfg.duration is not None and t > cfg.duration + 1e-9:
                        break
                    last_ms = ms
                    self.control_step(k, t, now)
                else:
                    t = (last_ms - ms0) / 1000.0 if last_ms is not None else 0.0
                    self.control_step(k, t, now, fresh=False)
                k += 1
                self._housekeeping(now)
        finally:
            self._loop_wall = self.clock() - wall0
            self.cpu_share = self.cpu.share()

    # ================================================================== shutdown
    def _shutdown(self) -> None:
        link = self.link
        try:
            if link is not None and self.target_system is not None and self.profile is not None:
                neutral = self.profile.neutral(self.target_system, self.target_component)
                for _ in range(3):
                    link.send(neutral)
                release = self.profile.release(self.target_system, self.target_component)
                if release is not None:
                    link.send(release)
                if self.cfg.disarm_on_exit and (self.armed_by_us or self.vehicle_armed):
                    result = self.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                               timeout=0.5, retries=2)
                    self.log.event(None, "disarm", RESULT_NAMES.get(result, "no COMMAND_ACK")
                                   if result is not None else "no COMMAND_ACK")
                self.log.event(None, "exit", "neutral sent" + (", RC released" if release else ""))
        except Exception as exc:  # the link may be gone; shutting down must still finish
            self.log.event(None, "error", f"during shutdown: {type(exc).__name__}: {exc}")
        finally:
            if gc.get_freeze_count():
                gc.unfreeze()
            if self.cfg.rt_priority is not None:
                try:   # back to normal scheduling for whatever runs after us in this process
                    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
                except (PermissionError, OSError, AttributeError):
                    pass
            if self.controller is not None:
                self.controller.close()
            self.summary = self._make_summary()
            self.log.summary(self.summary)
            self.log.close()
            if link is not None:
                link.close()

    def _make_summary(self) -> dict:
        out = {"connect": self.cfg.connect, "mode": "lockstep" if self.cfg.lockstep else "realtime",
               "rate_hz": self.cfg.rate_hz, "time_scale": self.cfg.time_scale,
               "profile": self.profile.name if self.profile else None,
               "vehicle": {"system": self.target_system, "component": self.target_component,
                           "mav_type": self.vehicle_type},
               "counters": dict(self.counters),
               "loop_wall_s": self._loop_wall,
               "cpu_share": getattr(self, "cpu_share", None),
               "watchdog_trips": self.watchdog.trips,
               "commands_suppressed": self.limiter.suppressed,
               "envelope_breach": self.breach,
               "telemetry": {"duplicates": self.telemetry.duplicates,
                             "out_of_order": self.telemetry.out_of_order,
                             "reboots": self.telemetry.reboots,
                             "non_finite": self.telemetry.non_finite},
               "events": len(self.log.events)}
        if self.link is not None:
            out["link"] = self.link.stats.as_dict()
        if self.scheduler is not None:
            out["timing"] = self.scheduler.summary()
        if self.log.dir is not None:
            out["steps_csv"] = str(self.log.steps_path)
        return out
