"""The bridge: the controller FMU drives a MAVLink vehicle at a fixed rate (DESIGN §10).

``Bridge(config).run()`` (``ptnsmc bridge --connect URI ...``):

1. instantiates the controller FMU with FMPy (before touching the vehicle, so that a bad
   parameter fails fast);
2. opens the link, sends GCS heartbeats (1 Hz) and waits for a vehicle HEARTBEAT:
   system/component id and MAV_TYPE pick the profile (:mod:`.profiles`);
3. optionally hands the vehicle a signing key (SETUP_SIGNING, only while disarmed) and
   then signs everything and accepts only signed frames;
4. optionally reads ArduSub's joystick gain (PARAM_REQUEST_READ ``JS_GAIN_DEFAULT``,
   ``JS_THR_GAIN``) and sends an EKF origin (SET_GPS_GLOBAL_ORIGIN, ``--origin``);
5. negotiates its telemetry with ``MAV_CMD_SET_MESSAGE_INTERVAL``: on MAV_RESULT_DENIED
   (ArduPilot caps intervals at 1.25 loop periods) it falls back along 40, 25, 20, 10 ...
   Hz, and HEARTBEAT is requested at the control rate too, so that a mode change shows
   within a period;
6. sets the mode (``MAV_CMD_DO_SET_MODE``; ArduSub MANUAL by default, so that ArduSub's
   own attitude and depth loops do not fight the controller) and, with ``arm=True``,
   waits for the vehicle to be ready (SYS_STATUS pre-arm bit 28, LOCAL_POSITION_NED) and
   retries arming until ``arm_timeout``; a refusal names the vehicle's last ``PreArm:``
   STATUSTEXT;
7. measures the telemetry rate it obtained (falls back further if it is much slower than
   accepted) and sizes the stale timeout to it;
8. every period: state from telemetry -> watchdog, envelope, supervision -> controller
   FMU ``doStep(t, h)`` -> wrench -> normalized pilot input -> MAVLink; a stale state, a
   lost link or a takeover (mode changed, disarmed by someone else, a failsafe) gives a
   neutral command in that same period and the controller is not stepped;
9. on every exit (end of run, error, takeover with ``on_takeover="exit"``, Ctrl-C):
   neutral commands, the overridden RC channels released (0), disarm (not after a
   takeover: the vehicle is someone else's then), logs closed.

Timing modes:

* real time (default): ticks on the vehicle's clock (``clock="vehicle"``): tick k when the
  vehicle's ``time_boot_ms``, estimated between samples from its rate and offset against
  the local clock (:class:`.clock.VehicleClock`), reaches v_0 + k h, so the controller's
  time is the vehicle's whatever speed the vehicle runs at (SITL's JSON physics runs slower
  than wall time under load; a ``--speedup`` faster); ``clock="wall"``: every
  ``h / time_scale`` wall seconds, with ``time_scale`` > 1 the vehicle must run its plant
  equally faster;
* lock step (``lockstep=True``): each control step waits for a complete telemetry set
  with a newer ``time_boot_ms`` and the controller time is the vehicle's time. Every
  period ends with a time-sync tick, ``TIMESYNC`` (tc1 = 0, a request; ts1 = the frame's
  time + h, ns) in the same datagram as the period's command, if any: the project's
  vehicle in lock step (``ptnsmc vehicle --lockstep``) steps its physics once per tick,
  holding the last command, so the loop is exactly the co-simulation master's
  Gauss-Seidel order whether or not the period sent a command, and 60 simulated seconds
  take a few wall seconds (tests, demos). A lost datagram is re-sent when the vehicle
  repeats its frame (the tick's ts1 makes a duplicate harmless). The run ends after the
  period at ``duration``; a vehicle that stops answering for ``heartbeat_timeout`` ends
  it with :class:`LinkLost`.

Event-triggered commands (a controller FMU with ``trigger`` other than ``none``): a
command message goes out only in a period whose command differs on the wire from the
last one transmitted -- a controller event (the FMU's ``event`` output), unless it does
not move any MANUAL_CONTROL count (RC microsecond) and is counted as suppressed by
quantization -- and as a keep-alive repeat of the last command ``keepalive`` controller
seconds after the last message, well inside ArduPilot's RC override expiry (3 s).
Neutral commands (stale state, takeover, envelope, shutdown) are sent as without a
trigger. The summary's ``commands`` block counts it all (docs/bridge.md, "Event-triggered
commands over MAVLink").
"""
from __future__ import annotations

import gc
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from .clock import CpuMeter, Scheduler, VehicleClock, VehicleScheduler, set_timer_slack
from .defaults import AXES, DEFAULT_JS_GAIN, DEFAULT_MAX_WRENCH
from .fmu_host import ControllerHost, default_fmu
from .identify import MODELS, SKID_STEER_FUNCTIONS, exceeding, full_stick, model_for
from .link import Link, parse_uri
from .mission_link import MissionLink, MissionLinkError
from .profiles import (ProfileError, check_gain, check_max_wrench, check_radio, make_profile,
                       normalize, profile_for)
from .runlog import RunLog
from .safety import CommandLimiter, Envelope, Watchdog
from .signing import Signing, setup_signing_message
from .supervision import TAKEOVER_ACTIONS, Readiness, StatusTextAssembler, Supervisor
from .telemetry import KalmanObserver, Telemetry

MSG_IDS = {"HEARTBEAT": mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
           "ATTITUDE": mavlink2.MAVLINK_MSG_ID_ATTITUDE,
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
#: telemetry rates tried after a refusal, Hz (ArduPilot caps at 1.25 loop periods: 40 Hz
#: for a 50 Hz loop; intervals are whole milliseconds)
RATE_LADDER = (400.0, 250.0, 200.0, 100.0, 50.0, 40.0, 25.0, 20.0, 10.0, 5.0, 2.0, 1.0)
#: a measured rate below this fraction of the accepted one falls back a rung
RATE_SHORTFALL = 0.7
#: the stale timeout is at least this many telemetry periods
STALE_PERIODS = 4.0
#: while waiting to arm: one attempt every ARM_RETRY s once ready (ARM_PROBE s while the
#: pre-arm bit is still clear), a progress line every PROGRESS s
ARM_RETRY, ARM_PROBE, PROGRESS = 2.0, 5.0, 5.0
#: event-triggered commands: the default keep-alive, controller s. A third of ArduPilot's
#: RC_OVERRIDE_TIME (3 s; ArduSub's FS_PILOT_TIMEOUT is 3 s too): two lost repeats in a
#: row still do not let the override expire.
KEEPALIVE = 1.0
#: the ``tx`` column of the step log: what the period put on the wire
TX_NONE, TX_EVENT, TX_UPDATE, TX_KEEPALIVE, TX_SAFETY, TX_SUPPRESSED, TX_RELEASE = range(7)
#: after a takeover: the neutral goes out at once, the release of the overrides this many
#: periods later (ArduPilot reads its RC channels in its own loop: a release in the same
#: instant as the neutral would, on a vehicle without an RC receiver, leave the channels at
#: the command before the neutral, RC_Channel::update), then nothing until the hand-back
RELEASE_PERIODS = 2
#: the counter of each kind of command message
TX_COUNTERS = {TX_EVENT: "events_sent", TX_UPDATE: "updates_sent", TX_KEEPALIVE: "keepalives",
               TX_SAFETY: "safety_sent"}


class BridgeError(RuntimeError):
    """The bridge cannot (continue to) control the vehicle; the message says why."""


class LinkLost(BridgeError):
    """Lock step: the vehicle stopped answering (exit status 3 of ``ptnsmc bridge``)."""


class TakenOver(BridgeError):
    """The vehicle was taken over and ``on_takeover="exit"`` (exit status 4)."""


@dataclass
class BridgeConfig:
    """Everything the bridge needs, with the defaults a user would expect.

    Units: rates Hz, times s (``duration`` in controller time), wrench N / N m,
    depths and distances m, pressure hPa, density kg/m^3, angles deg (``origin``).
    ``max_wrench`` is the wrench at full stick (|u| = 1) of the command sent: over
    ArduSub's MANUAL_CONTROL that is ``js_gain`` of the thrusters' capacity, over
    RC_CHANNELS_OVERRIDE all of it (see :mod:`.profiles`).
    """

    connect: str = "udpin:0.0.0.0:14550"
    controller_fmu: str | Path | None = None
    controller_params: dict = field(default_factory=dict)
    rate_hz: float = 50.0
    duration: float | None = None
    time_scale: float = 1.0
    clock: str = "vehicle"                # real time: ticks on the vehicle's clock | the wall clock
    lockstep: bool = False
    profile: str = "auto"                 # auto, ardusub, ardusub-rc, rover
    command: str = "manual"               # ArduSub message with profile auto: manual | rc
    max_wrench: tuple | None = None       # None: the frame's full stick (FRAME_CONFIG, thrusters) or the profile's
    thrusters: tuple | None = None        # (N per thruster at full output, moment arm m); None: BlueROV2's
    vehicle_model: str = "auto"           # controller's nominal model: auto (fits the vehicle), scenario, or a name
    console: bool = False                 # print the start-up choices and warnings to stderr (the CLI)
    limit_controller: bool = True         # give the controller tau_limit = max_wrench
    js_gain: float | str = DEFAULT_JS_GAIN    # ArduSub joystick gain, or "read" (JS_GAIN_DEFAULT)
    mode: str | None = None               # default: the profile's (ArduSub MANUAL, Rover MANUAL)
    arm: bool = False
    arm_timeout: float = 90.0             # readiness: pre-arm checks, EKF origin, arming retries
    origin: tuple | None = None           # (lat, lon[, alt m]) for SET_GPS_GLOBAL_ORIGIN
    on_takeover: str = "neutral"          # neutral (wait to be handed back) | exit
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
    keepalive: float | None = KEEPALIVE   # event-triggered: repeat the last command after s (0/None: off)
    mission: str | None = None            # "vehicle": fly the mission the vehicle holds (.mission_link)

    def validate(self) -> None:
        parse_uri(self.connect)          # a bad URI fails before anything is created
        for name in ("rate_hz", "time_scale", "stale_timeout", "heartbeat_timeout", "connect_timeout",
                     "arm_timeout"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name.replace('_', ' ')} must be > 0, got {v!r}")
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be > 0 s, got {self.duration!r}")
        if self.keepalive is not None and not (isinstance(self.keepalive, (int, float))
                                               and math.isfinite(self.keepalive) and self.keepalive >= 0):
            raise ValueError(f"keepalive must be >= 0 s (0: off), got {self.keepalive!r}")
        if self.observer not in ("none", "kf"):
            raise ValueError(f"observer must be 'none' or 'kf', got {self.observer!r}")
        if self.clock not in ("vehicle", "wall"):
            raise ValueError(f"clock must be 'vehicle' or 'wall', got {self.clock!r}")
        if self.envelope_action not in ENVELOPE_ACTIONS:
            raise ValueError(f"envelope action must be one of {', '.join(ENVELOPE_ACTIONS)}, "
                             f"got {self.envelope_action!r}")
        if self.on_takeover not in TAKEOVER_ACTIONS:
            raise ValueError(f"on takeover must be one of {', '.join(TAKEOVER_ACTIONS)}, got {self.on_takeover!r}")
        if self.js_gain != "read":
            check_gain("js gain (or 'read')", self.js_gain)
        if self.origin is not None:
            o = tuple(float(v) for v in self.origin)
            if len(o) not in (2, 3) or not all(math.isfinite(v) for v in o) \
                    or not (-90 <= o[0] <= 90 and -180 <= o[1] <= 180) or (o[0] == 0 and o[1] == 0):
                raise ValueError(f"origin must be LAT LON [ALT] in degrees (|lat| <= 90, |lon| <= 180, "
                                 f"not 0 0, which ArduPilot ignores), got {self.origin!r}")
        if self.rt_priority is not None and not (isinstance(self.rt_priority, int) and 1 <= self.rt_priority <= 99):
            raise ValueError(f"rt priority must be an integer in 1..99, got {self.rt_priority!r}")
        if self.setup_signing and self.signing_key is None:
            raise ValueError("setup_signing needs a signing key (--signing-key FILE)")
        if self.max_wrench is not None:
            check_max_wrench(self.max_wrench)
        if self.thrusters is not None:
            t = tuple(float(v) for v in self.thrusters)
            if len(t) != 2 or not all(math.isfinite(v) and v > 0 for v in t):
                raise ValueError(f"thrusters must be THRUST RADIUS (N per thruster, m), both > 0, got {self.thrusters!r}")
        if self.mission not in (None, "vehicle"):
            raise ValueError(f"mission must be 'vehicle' (fly the vehicle's mission) or None, got {self.mission!r}")
        if self.vehicle_model not in ("auto", "scenario") + MODELS:
            raise ValueError(f"vehicle model must be auto, scenario or one of {', '.join(MODELS)}, "
                             f"got {self.vehicle_model!r}")


def rate_ladder(rate: float) -> list[float]:
    """The rates to try for a stream: ``rate``, then the ladder's rungs below it."""
    return [rate] + [r for r in RATE_LADDER if r < rate - 1e-9]


class Bridge:
    """Controller FMU <-> MAVLink vehicle at a fixed rate (see the module docstring)."""

    def __init__(self, config: BridgeConfig, clock=time.perf_counter):
        config.validate()
        self.cfg = config
        self.clock = clock
        self.h = 1.0 / config.rate_hz
        self._h_ns = int(round(self.h * 1e9))
        self.max_wrench = check_max_wrench(DEFAULT_MAX_WRENCH if config.max_wrench is None else config.max_wrench)
        self.max_wrench_source = "--max-wrench" if config.max_wrench is not None else "default"
        self.model = str(config.controller_params.get("vehicle", "npsauv"))
        if config.vehicle_model not in ("auto", "scenario"):
            self.model = config.vehicle_model
        self.model_fits: str | None = None
        self._controller_key = None
        self._envelope_said = False
        self.telemetry = Telemetry(config.depth_source, config.surface_pressure, config.density)
        self.vclock = VehicleClock()       # the vehicle's time_boot_ms against the local clock
        self.watchdog = Watchdog(config.stale_timeout, config.heartbeat_timeout)
        self.envelope = Envelope(config.max_depth, config.geofence_radius, tuple(config.geofence_center))
        rate_cap = config.max_command_rate_hz or 2.0 * config.rate_hz * config.time_scale
        self.limiter = CommandLimiter(rate_cap if not config.lockstep else None, config.slew_limit)
        self.observer = KalmanObserver() if config.observer == "kf" else None
        self.log = RunLog(config.log_dir, "bridge", clock)
        self.supervisor = Supervisor()
        self.readiness = Readiness()
        self.texts = StatusTextAssembler()
        self.link: Link | None = None
        self.controller: ControllerHost | None = None
        self.profile = None
        self.target_system = self.target_component = None
        self.vehicle_type = None
        self.last_heartbeat = -math.inf
        self.vehicle_armed = False
        self.vehicle_mode = None
        self.acks: dict = {}
        self.params: dict = {}             # PARAM_VALUE answers, by name
        self.gain = DEFAULT_JS_GAIN if config.js_gain == "read" else float(config.js_gain)
        self.throttle_gain = 1.0
        self.radio = None                  # RC calibration: the profile's default until read
        self.armed_by_us = False
        self.breach: str | None = None
        self.scheduler: Scheduler | None = None
        self.cpu = CpuMeter()
        self.stream_rates: dict = {}       # accepted rate per stream, Hz (vehicle time)
        self.measured_rate: float | None = None
        self.stale_timeout = config.stale_timeout
        self.counters = {"steps": 0, "control_steps": 0, "neutral_steps": 0, "commands_sent": 0,
                         "saturated_steps": 0, "lockstep_resends": 0, "other_systems": 0,
                         "vehicle_heartbeats": 0, "takeover_steps": 0, "arm_attempts": 0,
                         # command messages by kind (commands_sent is their sum), controller
                         # events, events not sent (no count changed), lock-step ticks
                         "events_sent": 0, "updates_sent": 0, "keepalives": 0, "safety_sent": 0,
                         "controller_events": 0, "events_suppressed": 0, "ticks_sent": 0,
                         # RC override releases after a takeover (not command messages)
                         "releases_sent": 0}
        self.saturated_axes = np.zeros(6, dtype=int)
        self.exit_reason = "end of run"
        self._stop = False
        self._last_msg = None
        self._last_send = -math.inf
        self._last_key = None              # the last command at the wire's resolution
        self._last_tx_t = -math.inf        # controller time of the last command message
        self._t = -math.inf                # controller time of the current period
        self._period_msgs: list = []       # what this period sent (lock step: re-sent if lost)
        self._last_period_msgs: list = []
        self._period_sent = -math.inf
        self._tick_ns = None               # lock step: ts1 of the last tick
        self._last_hb_t = -math.inf
        self.override_time = None          # the vehicle's RC_OVERRIDE_TIME, s, if read
        self._obs_version = -1
        self._last_hb_sent = -math.inf
        self._last_rerequest = -math.inf
        self._last_mode_request = -math.inf
        self._disarmed_warned = False
        self._takeover_pending = False
        self._prepared = False
        self._release_in: int | None = None  # periods until the takeover's release (None: none due)
        self._released = False             # the overrides are released (taken over): send nothing
        self._origin_done = False
        self._origin_sent = -math.inf
        self.summary: dict = {}
        self._loop_wall = 0.0
        # --mission vehicle: the vehicle's mission, read and reported by .mission_link; its
        # parameters go to every controller instance (_open_controller)
        self.mission_link = MissionLink(self) if config.mission == "vehicle" else None
        self._mission_params: dict = {}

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
            if self.cfg.arm:
                # everything that takes time (telemetry measured, parameters read, the
                # collector frozen) happens once the vehicle is ready, before it is armed:
                # the first command follows the arming acknowledgement at once (issue 21
                # item 7; it once came 1.55-2.3 s later, after the telemetry measurement)
                self._arm_when_ready(self._prepare_loop)
            self._prepare_loop()          # (done already unless the vehicle was armed before)
            self._takeover(self.supervisor.start(self.vehicle_mode, self.vehicle_armed))
            if self.cfg.lockstep:
                self._loop_lockstep()
            else:
                self._loop_realtime()
        except KeyboardInterrupt:
            interrupted = True
            self.exit_reason = "interrupted"
            self.log.event(None, "interrupted", "Ctrl-C / SIGTERM: neutralizing and disarming")
        except Exception as exc:
            self.exit_reason = f"{type(exc).__name__}: {exc}"
            self.log.event(None, "error", f"{type(exc).__name__}: {exc}")
            raise
        finally:
            self._shutdown()
        if interrupted:
            raise KeyboardInterrupt
        return self.summary

    # ================================================================== set-up
    def _open_controller(self, start_time: float = 0.0) -> None:
        if self.controller is not None:
            self.controller.close()
        params = dict(self.cfg.controller_params)
        params.update(self._mission_params)
        params["vehicle"] = self.model
        if self.model_fits is not None and self.model != self.model_fits and "restoring" not in params:
            # Another vehicle's restoring moment, compensated at the vehicle's attitude, pushes
            # with the roll past asin(law's cap / z_G W) (docs/bridge.md, limits): at the
            # reference attitude it cannot, and a mismatch costs tracking, not stability.
            params["restoring"] = "reference"
            self._say("warning", "mismatched nominal model: its restoring forces compensated at the "
                      "reference attitude (restoring = reference; no bound is certified)")
        if "envelope_check" not in params:
            # The envelope's attitude prediction runs at the first step (40-180 ms measured on
            # the SITL scenarios): the first command would go out periods after arming.
            params["envelope_check"] = "off"
            if not self._envelope_said:
                self._envelope_said = True
                self._say("envelope-check", "off: the bound assumes |roll|, |pitch| <= att_envelope "
                          "over the run (the first step's attitude prediction, 40-180 ms, would hold "
                          "the first command; --param envelope_check=on to run it)")
        self._controller_key = self._controller_choice()
        if self.cfg.limit_controller:
            # The vehicle clips at the normalization limit anyway: telling the controller
            # keeps its saturation flag and the network's anti-windup truthful.
            for i, lim in enumerate(self.max_wrench):
                params.setdefault(f"tau_limit[{i + 1}]", float(lim))
        path = self.cfg.controller_fmu or default_fmu("PtnsmcController")
        self.controller = ControllerHost(path, params, start_time)
        if self.mission_link is not None and self._mission_params:
            self.mission_link.attach(self.controller)
        self.log.event(None, "controller", f"{Path(path).name} instantiated "
                       f"({len(params)} parameters), h = {self.h:g} s"
                       + ("" if self.controller.has_demand else
                          "; no tau_demand outputs: per-axis saturation from the clipped wrench")
                       + (f"; trigger {params['trigger']}: command messages on events, keep-alive "
                          + (f"every {self.cfg.keepalive:g} s" if self.cfg.keepalive else "off")
                          if self.controller.triggered else ""))
        if self.controller.triggered and not self.controller.has_events:
            raise BridgeError(f"{Path(path).name} has no 'event' output: it cannot drive an "
                              "event-triggered bridge (rebuild it with 'ptnsmc build-fmus')")

    def reopen_controller(self, mission_params: dict, t: float = 0.0) -> None:
        """A new controller instance flying this mission from controller time ``t``."""
        self._mission_params = dict(mission_params)
        self._open_controller(t)

    def _load_mission(self) -> None:
        """--mission vehicle: read the vehicle's mission before the loop (and arming)."""
        try:
            self.mission_link.load()
        except MissionLinkError as exc:
            raise BridgeError(f"the vehicle's mission cannot be flown: {exc}") from None
        self.reopen_controller(self.mission_link.controller_params())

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
        # (called from every wait and every period: the logs' flush timers run here too,
        # so that a quiet stretch does not leave rows or frames in a buffer)
        self.log.flush_due()
        if self.link.tlog is not None:
            self.link.tlog.flush_due()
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
            self._origin_tick(now)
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
        self._make_profile()
        self.log.event(None, "vehicle", f"system {self.target_system} component {self.target_component} "
                       f"MAV_TYPE {self.vehicle_type}: profile {self.profile.name}")
        self._write_header()

    def _make_profile(self) -> None:
        cfg = self.cfg
        if cfg.profile == "auto":
            self.profile = profile_for(self.vehicle_type, cfg.command, self.gain, self.throttle_gain, self.radio)
        else:
            self.profile = make_profile(cfg.profile, self.gain, self.throttle_gain, self.radio)
            if self.vehicle_type not in self.profile.mav_types:
                self.log.event(None, "warning", f"profile {self.profile.name} forced on MAV_TYPE {self.vehicle_type}")
        self.supervisor.mode_name = self.profile.mode_name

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

    def _negotiate(self, name: str, rate: float) -> tuple[float | None, list]:
        """Request ``name`` at ``rate``, falling back down the ladder on a refusal.

        Returns (accepted rate or None, [(rate, result name) of each refusal]).
        """
        refused = []
        for r in rate_ladder(rate):
            result = self.set_message_interval(name, r)
            if result == mavlink2.MAV_RESULT_ACCEPTED:
                return r, refused
            refused.append((r, "no COMMAND_ACK" if result is None else RESULT_NAMES.get(result, str(result))))
            if result != mavlink2.MAV_RESULT_DENIED:
                break          # not a rate refusal: a slower rate will not be accepted either
        return None, refused

    def _request_streams(self, rate: float | None = None) -> None:
        """Telemetry (and HEARTBEAT) at ``rate`` (default: the telemetry/control rate),
        with fallback; intervals are in the vehicle's time base (SITL scales them)."""
        rate = rate or self.cfg.telemetry_rate_hz or self.cfg.rate_hz
        notes = []
        for name in self.telemetry.required + ("HEARTBEAT",):
            got, refused = self._negotiate(name, rate)
            self.stream_rates[name] = got
            if refused:
                notes.append(f"{name} " + ", ".join(f"{r:g} Hz {why}" for r, why in refused)
                             + (f" -> {got:g} Hz" if got else " -> vehicle default"))
        self.set_message_interval("SYS_STATUS", 2.0)
        if notes:
            self.log.event(None, "telemetry-rate", "; ".join(notes))

    def request_mode(self, name: str, wait: bool = True) -> bool:
        number = self.profile.mode_number(name)
        self.supervisor.request_mode(number)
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

    def read_params(self, names, tries: int = 3) -> dict:
        """Parameters by PARAM_REQUEST_READ; {name: value} of those the vehicle answered."""
        for name in names:
            for _ in range(tries):
                self.link.send(self.link.mav.param_request_read_encode(
                    self.target_system, self.target_component, name.encode(), -1))
                if self._pump(1.0, lambda n=name: n in self.params):
                    break
        return {n: self.params[n] for n in names if n in self.params}

    def _read_radio(self) -> None:
        """The RC calibration of the channels the profile drives through the autopilot's RC
        processing (ArduRover: RC1 steering, RC3 throttle: _MIN, _TRIM, _MAX, _DZ), read once
        the vehicle has booted (it answers 0 before its RC setup has run); the profile's
        defaults (ArduRover's) where it does not answer."""
        prefixes = self.profile.RADIO_PARAMS
        if not prefixes:
            return
        names = [f"{p}_{k}" for p in prefixes.values() for k in ("MIN", "TRIM", "MAX", "DZ")]
        got = self.read_params(names, tries=2)
        radio = list(self.profile.radio)
        notes = []
        for axis, p in prefixes.items():
            vals = [got.get(f"{p}_{k}") for k in ("MIN", "TRIM", "MAX", "DZ")]
            if all(v is not None for v in vals):
                try:
                    radio[axis] = check_radio(vals)
                except ProfileError as exc:
                    self.log.event(None, "warning", f"{p} calibration from the vehicle unusable ({exc}); "
                                   "using the default")
            lo, trim, hi, dz = radio[axis]
            notes.append(f"{p} {lo}/{trim}/{hi} us, dead zone {dz} us"
                         + ("" if all(v is not None for v in vals) else " (default)"))
        self.radio = tuple(radio)
        self._make_profile()
        self.log.event(None, "radio", "; ".join(notes))

    def _check_keepalive(self) -> None:
        """Event-triggered commands: read the vehicle's RC_OVERRIDE_TIME and say whether the
        keep-alive repeats the last command well inside it (a quiet stretch longer than it
        hands the vehicle back to its RC receiver: neutral on ArduSub)."""
        if not self.controller.triggered:
            return
        ka = self.cfg.keepalive or 0.0
        got = self.read_params(("RC_OVERRIDE_TIME",), tries=1).get("RC_OVERRIDE_TIME")
        self.override_time = got
        if got is None:
            self.log.event(None, "keepalive", (f"every {ka:g} s" if ka else "off")
                           + "; the vehicle did not report RC_OVERRIDE_TIME (ArduPilot's default: 3 s)")
        elif got <= 0:
            self.log.event(None, "keepalive", (f"every {ka:g} s" if ka else "off")
                           + f"; RC_OVERRIDE_TIME {got:g}: "
                           + ("overrides never expire" if got < 0 else "RC overrides are disabled"))
        elif not ka:
            self.log.event(None, "warning", f"no keep-alive: the vehicle's overrides expire {got:g} s after the "
                           "last command message (RC_OVERRIDE_TIME); a longer quiet stretch between events "
                           "hands the vehicle to its RC receiver")
        elif ka > got / 2:
            self.log.event(None, "warning", f"keep-alive {ka:g} s is more than half the vehicle's "
                           f"RC_OVERRIDE_TIME {got:g} s: one lost repeat lets the override expire "
                           f"(use <= {got / 3:g} s)")
        else:
            self.log.event(None, "keepalive", f"every {ka:g} s, inside RC_OVERRIDE_TIME {got:g} s")

    def _read_gain(self) -> None:
        """ArduSub's JS_GAIN_DEFAULT and JS_THR_GAIN (PARAM_REQUEST_READ), if asked for."""
        if self.cfg.js_gain != "read" or self.profile.autopilot != "ArduSub":
            return
        self.read_params(("JS_GAIN_DEFAULT", "JS_THR_GAIN"))
        if "JS_GAIN_DEFAULT" not in self.params:
            raise BridgeError("the vehicle did not answer PARAM_REQUEST_READ JS_GAIN_DEFAULT: "
                              "give the joystick gain with --js-gain (ArduSub's default is 0.5)")
        self.gain = check_gain("JS_GAIN_DEFAULT", self.params["JS_GAIN_DEFAULT"])
        self.throttle_gain = float(self.params.get("JS_THR_GAIN", 1.0))
        self._make_profile()

    def _origin_tick(self, now: float) -> None:
        """--origin: SET_GPS_GLOBAL_ORIGIN once a second (and ask for GPS_GLOBAL_ORIGIN)
        until the vehicle reports an origin. ArduPilot takes it only once its EKF runs (SITL:
        ~4 s after boot) and only while the EKF has no origin yet (the GPS gives one ~10-19 s
        after boot): a bridge started with the vehicle gets it in between."""
        if self.cfg.origin is None or self._origin_done or self.target_system is None \
                or now - self._origin_sent < 1.0:
            return
        lat, lon, *alt = (float(v) for v in self.cfg.origin)
        self._origin_sent = now
        mav = self.link.mav
        self.link.send(mav.set_gps_global_origin_encode(self.target_system, int(round(lat * 1e7)),
                                                        int(round(lon * 1e7)), int(round((alt[0] if alt else 0.0) * 1000)),
                                                        int(time.time() * 1e6)))
        self.link.send(mav.command_long_encode(self.target_system, self.target_component,
                                               mavlink2.MAV_CMD_REQUEST_MESSAGE, 0,
                                               mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0))

    def _origin_reported(self) -> None:
        """The vehicle reported its EKF origin (GPS_GLOBAL_ORIGIN): ours, or its own?"""
        got = self.readiness.origin
        if self.cfg.origin is None or self._origin_done or got is None:
            return
        self._origin_done = True
        lat, lon = float(self.cfg.origin[0]), float(self.cfg.origin[1])
        if abs(got[0] - lat) > 1e-6 or abs(got[1] - lon) > 1e-6:
            self.log.event(None, "warning", f"the EKF has an origin of its own ({got[0]:.7f} {got[1]:.7f}): "
                           "LOCAL_POSITION_NED is relative to it, not to --origin")
        else:
            self.log.event(None, "origin", f"EKF origin set to {lat:.7f} {lon:.7f}")

    def _say(self, kind: str, text: str) -> None:
        """A start-up choice or a warning: in the events, and on the console (the CLI)."""
        self.log.event(None, kind, text)
        if self.cfg.console:
            print(f"ptnsmc bridge: {'WARNING: ' if kind == 'warning' else ''}{text}", file=sys.stderr, flush=True)

    def _identify_vehicle(self) -> None:
        """The full-stick wrench and the nominal model from the vehicle found (issue 21 items
        2, 3; :mod:`.identify`): said at start-up, warned about when they do not fit; the
        controller is instantiated again if either changed."""
        cfg = self.cfg
        frame_config = None
        if self.profile.autopilot == "ArduSub":
            frame_config = self.read_params(("FRAME_CONFIG",), tries=2).get("FRAME_CONFIG")
        frame_w, how = full_stick(self.profile, frame_config, cfg.thrusters)
        fmt = lambda w: " ".join(f"{v:.4g}" for v in w)  # noqa: E731
        if cfg.max_wrench is None:
            if frame_w is not None:
                self.max_wrench, self.max_wrench_source = frame_w, how
            else:
                self.max_wrench_source = f"the bridge's default ({how})"
        else:
            self.max_wrench_source = "--max-wrench"
        self._say("limits", f"full-stick wrench {fmt(self.max_wrench)} (N, N m) from {self.max_wrench_source}")
        if cfg.max_wrench is not None and frame_w is not None:
            over = exceeding(self.max_wrench, frame_w, self.profile.actuated)
            if over:
                self._say("warning", "the limits exceed what the vehicle's frame gives at full stick ("
                          + ", ".join(f"{AXES[i]} {lim:.4g} > {cap:.4g}" for i, lim, cap in over)
                          + f"; {how}): the controller will ask for more than the vehicle can do and "
                          "believe it got it. Use the frame's values (leave --max-wrench out) or give "
                          "--thrusters T R if the thrusters are not the ones assumed")
        skid = False
        if self.profile.autopilot == "ArduRover":
            outputs = self.read_params(("SERVO1_FUNCTION", "SERVO3_FUNCTION"), tries=1)
            skid = any(int(v) in SKID_STEER_FUNCTIONS for v in outputs.values())
        self.model_fits = model_for(self.profile, frame_w if frame_w is not None else self.max_wrench, skid)
        scenario_model = str(cfg.controller_params.get("vehicle", "npsauv"))
        if cfg.vehicle_model == "auto":
            self.model = self.model_fits
            src = "chosen for the vehicle" + (f"; the scenario's is {scenario_model}"
                                              if scenario_model != self.model else "")
        else:
            src = "the scenario's" if cfg.vehicle_model == "scenario" else "--vehicle-model"
        self._say("vehicle-model", f"controller's nominal model {self.model} ({src}; "
                  f"{self.profile.autopilot}, full-stick surge {self.max_wrench[0]:.4g} N)")
        if self.model != self.model_fits:
            self._say("warning", f"the controller's nominal model {self.model} does not fit the vehicle, "
                      f"which looks like {self.model_fits} ({self.profile.autopilot}, full-stick surge "
                      f"{(frame_w if frame_w is not None else self.max_wrench)[0]:.4g} N): its restoring and "
                      "inertia terms are another vehicle's (a mismatched model rolled ArduSub's BlueROV2 "
                      "to 103 deg); use --vehicle-model auto")
        if self._controller_key != self._controller_choice():
            self._open_controller()

    def _controller_choice(self) -> tuple:
        """What the controller FMU's parameters depend on: limits, model, and whether the
        model fits the vehicle (the restoring choice)."""
        return (tuple(self.max_wrench.tolist()), self.model,
                self.model_fits is not None and self.model != self.model_fits)

    def _configure_vehicle(self) -> None:
        self._read_gain()
        self._identify_vehicle()
        self._origin_tick(self.clock())
        self._request_streams()
        mode = self.cfg.mode or self.profile.default_mode
        if not self.request_mode(mode):
            raise BridgeError(f"the vehicle did not switch to {mode} "
                              f"(it reports {self.profile.mode_name(self.vehicle_mode)})")

    def _prepare_loop(self) -> None:
        """What the control loop needs before its first period (once): fresh telemetry, the
        RC calibration, the keep-alive check, the telemetry rate measured, and in real time
        the scheduling tuning (a full collection takes tens of ms)."""
        if self._prepared:
            return
        self._prepared = True
        self._wait_first_telemetry()
        self._read_radio()
        self._check_keepalive()
        self._measure_telemetry()
        if self.mission_link is not None:
            self._load_mission()
        if not self.cfg.lockstep:
            self._realtime_tuning()

    def _have_position(self) -> bool:
        return "LOCAL_POSITION_NED" in self.telemetry.latest

    def _arm_when_ready(self, prepare=None) -> None:
        """Wait for pre-arm OK and a local position, then arm, retrying until arm_timeout.

        ``prepare()`` runs once, before the first arming attempt (there is a position then).
        A COMMAND_ACK ACCEPTED is the vehicle armed: ArduPilot acknowledges only an arming
        that succeeded, and on an ordered link every HEARTBEAT after the ACK shows it, so
        the loop starts without waiting for one."""
        cfg = self.cfg
        t0 = self.clock()
        end = t0 + cfg.arm_timeout
        next_try = next_note = t0
        next_probe = t0 + 1.0              # the first probe early: its refusal names the problem
        last_result = None
        while True:
            now = self.clock()
            if self.vehicle_armed:
                break
            if now >= end:
                waiting = []
                if not self._have_position():
                    waiting.append("no LOCAL_POSITION_NED (the EKF has no origin: no GPS, DVL or USBL "
                                   "fix? --origin LAT LON sets one)")
                raise BridgeError(f"the vehicle did not arm within {cfg.arm_timeout:g} s "
                                  f"({self.counters['arm_attempts']} attempts, last answer "
                                  + (RESULT_NAMES.get(last_result, str(last_result)) if last_result is not None
                                     else "none") + f"): {self.readiness.why_not()}"
                                  + ("; " + "; ".join(waiting) if waiting else ""))
            ready = self.readiness.may_arm and self._have_position()
            # With a position but pre-arm checks failing, try now and then anyway: the
            # refusal's "Arm: ..." STATUSTEXT names what fails.
            probe = self._have_position() and not ready and now >= next_probe
            if now >= next_note and not ready:
                next_note = now + PROGRESS
                self.log.event(None, "waiting", f"{now - t0:.0f} s: "
                               + ("pre-arm checks pass" if self.readiness.prearm_ok else
                                  f"pre-arm: {self.readiness.why_not()}")
                               + ("" if self._have_position() else "; no LOCAL_POSITION_NED yet (EKF origin)"))
            if (ready and now >= next_try) or probe:
                if prepare is not None:
                    prepare()
                    prepare = None
                    continue              # the state may have changed meanwhile: look again
                next_try = now + ARM_RETRY
                next_probe = now + ARM_PROBE
                self.counters["arm_attempts"] += 1
                last_result = self.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.0, retries=0)
                if last_result == mavlink2.MAV_RESULT_ACCEPTED:
                    self.vehicle_armed = True
                    break
                continue
            self._pump(min(0.2, max(0.0, end - now)))
        self.armed_by_us = True
        self.log.event(None, "armed", f"armed on request (--arm) after {self.clock() - t0:.1f} s, "
                       f"{self.counters['arm_attempts']} attempt(s)")

    def _wait_first_telemetry(self) -> None:
        cfg = self.cfg
        if cfg.lockstep:
            ready = lambda: self.telemetry.complete_time() is not None  # noqa: E731
        else:
            ready = lambda: self.telemetry.age(self.clock()) < self.stale_timeout  # noqa: E731
        if not self._pump(cfg.arm_timeout, ready):
            missing = [k for k in self.telemetry.required if k not in self.telemetry.latest]
            hint = (" (LOCAL_POSITION_NED exists only once the EKF has an origin: without GPS, DVL or "
                    "USBL there is no closed loop; --origin LAT LON sets one)"
                    if "LOCAL_POSITION_NED" in missing else "")
            raise BridgeError(f"no fresh {', '.join(missing) or 'telemetry'} from the vehicle within "
                              f"{cfg.arm_timeout:g} s (requested with SET_MESSAGE_INTERVAL){hint}")

    def _measure_telemetry(self, window: float = 1.5) -> None:
        """Measure the telemetry rate obtained; fall back once more if it falls short, and
        size the stale timeout to it (real time only: in lock step frames follow commands)."""
        cfg = self.cfg
        if cfg.lockstep:
            return
        accepted = [r for k, r in self.stream_rates.items() if k in self.telemetry.required and r]
        asked = min(accepted) if accepted else None
        for _ in range(3):
            since = self.clock()
            self._pump(window)
            rates = [self.telemetry.rate(k, since)[0] for k in self.telemetry.required]
            measured = min(rates) / cfg.time_scale if rates else 0.0
            if asked is None or measured >= RATE_SHORTFALL * asked:
                break
            lower = [r for r in RATE_LADDER if r < asked - 1e-9 and r <= measured / RATE_SHORTFALL]
            if not lower:
                break
            self.log.event(None, "telemetry-rate", f"accepted {asked:g} Hz but measured {measured:.1f} Hz: "
                           f"asking for {lower[0]:g} Hz")
            self._request_streams(lower[0])
            asked = lower[0]
        self.measured_rate = measured
        if measured > 0:
            self.stale_timeout = max(cfg.stale_timeout, STALE_PERIODS / (measured * cfg.time_scale))
        else:
            self.stale_timeout = cfg.stale_timeout
        self.watchdog.stale_timeout = self.stale_timeout
        self.log.event(None, "telemetry", f"requested {cfg.telemetry_rate_hz or cfg.rate_hz:g} Hz, "
                       f"accepted {asked:g} Hz, measured {measured:.1f} Hz; stale timeout "
                       f"{self.stale_timeout:.3g} s" if asked else
                       f"measured {measured:.1f} Hz (no rate accepted: the vehicle's defaults); "
                       f"stale timeout {self.stale_timeout:.3g} s")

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
        if self.mission_link is not None and kind.startswith("MISSION_"):
            self.mission_link.handle(msg, t_rx)
        if kind == "HEARTBEAT":
            if msg.get_srcComponent() == self.target_component:
                self._vehicle_heartbeat(msg, t_rx)
        elif kind == "COMMAND_ACK":
            self.acks[msg.command] = (msg.result, t_rx)
        elif kind == "STATUSTEXT":
            for text in self.texts.add(msg):
                self.log.event(None, "statustext", text)
                self.readiness.statustext(text)
                if self.mission_link is not None:
                    self.mission_link.statustext_seen(text)
                self._takeover(self.supervisor.statustext(text))
        elif kind == "SYS_STATUS":
            self.readiness.sys_status(msg)
        elif kind == "PARAM_VALUE":
            name = msg.param_id.decode(errors="replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
            self.params[name.rstrip("\x00")] = float(msg.param_value)
        elif kind == "GPS_GLOBAL_ORIGIN":
            self.readiness.gps_origin(msg)
            self._origin_reported()
        elif kind == "NAMED_VALUE_FLOAT":
            self._pilot_gain(msg)
        else:
            verdict = self.telemetry.handle(msg, t_rx)
            if verdict == "reboot":
                self.log.event(None, "vehicle-reboot", "time_boot_ms jumped back: vehicle rebooted")
            if kind == "ATTITUDE" and verdict in ("new", "reboot"):
                self.vclock.observe(msg.time_boot_ms / 1000.0, t_rx)

    def _pilot_gain(self, msg) -> None:
        """ArduSub reports its current joystick gain as NAMED_VALUE_FLOAT 'PilotGain'."""
        name = msg.name.decode(errors="replace") if isinstance(msg.name, bytes) else str(msg.name)
        if name.rstrip("\x00") != "PilotGain" or self.profile is None or self.profile.autopilot != "ArduSub":
            return
        g = float(msg.value)
        if 0.1 <= g <= 1.0 and abs(g - self.profile.gain) > 1e-3:
            # s and t must carry the gain ArduSub applies to x, y, z, r: follow it.
            self.log.event(None, "warning", f"ArduSub PilotGain {g:g} (was {self.profile.gain:g}): full stick "
                           f"is now {g:g} of full thrust; pitch/roll encoding follows")
            self.gain = g
            self._make_profile()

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
        self._takeover(self.supervisor.heartbeat(msg.custom_mode, armed))

    def _takeover(self, reason: str | None) -> None:
        """A new takeover: neutral on the wire at once (not at the next tick), log it; the
        release of the overrides follows RELEASE_PERIODS periods later, and then the bridge
        sends no pilot input until the vehicle is handed back (issue 21 item 4): another
        station's MANUAL_CONTROL or the pilot's RC then moves the vehicle."""
        if reason is None:
            return
        self.log.event(None, "takeover", reason + ("; ending the run" if self.cfg.on_takeover == "exit"
                                                   else "; neutral, then the RC overrides released, "
                                                   "controller paused"))
        if self.profile is not None and self.target_system is not None:
            self._send(self.profile.neutral(self.target_system, self.target_component), self.clock(), force=True)
            self._release_in, self._released = RELEASE_PERIODS, False
        self._takeover_pending = True
        if self.cfg.on_takeover == "exit":
            self._stop = True

    # ================================================================== control
    def _write_header(self) -> None:
        cols = ["k", "t_s", "wall_s", "late_ms", "age_s", "neutral"]
        cols += [f"eta{i}" for i in range(1, 7)] + [f"nu{i}" for i in range(1, 7)]
        cols += [f"tau{i}" for i in range(1, 7)] + [f"u{i}" for i in range(1, 7)]
        cols += list(self.profile.wire_names) + ["e_norm", "s_norm", "sat_ctrl", "sat_axes"]
        cols += [f"ref{i}" for i in range(1, 7)] + ["event", "tx"]
        self._nan_wire = (float("nan"),) * len(self.profile.wire_names)
        self.log.header(cols)

    def _state(self, now: float):
        """(eta, nu) for the controller: the latest telemetry or the observer's estimate.

        The observer runs on controller time: in lock step the vehicle's time_boot_ms (the
        frame is current, no prediction); in real time on the vehicle's clock, the newest
        sample's time_boot_ms, predicted to the vehicle's time at the control instant
        ``now``; on the wall clock the arrival time of the newest sample, predicted to
        ``now`` (both compensate the telemetry age).
        """
        eta, nu = self.telemetry.state()
        if self.observer is None:
            return eta, nu
        if self.cfg.lockstep:
            t_meas = t_est = self.telemetry.latest["ATTITUDE"][0] / 1000.0
        elif self.cfg.clock == "vehicle" and self.vclock.ready:
            t_meas = max(s[0] for s in self.telemetry.latest.values()) / 1000.0
            t_est = max(t_meas, self.vclock.now(now))
        else:
            t_meas = max(s[1] for s in self.telemetry.latest.values()) * self.cfg.time_scale
            t_est = now * self.cfg.time_scale
        if self.telemetry.version != self._obs_version:
            self._obs_version = self.telemetry.version
            self.observer.update(t_meas, eta, nu)
        return self.observer.estimate(t_est)

    def _release(self) -> None:
        """One RC_CHANNELS_OVERRIDE that hands the overridden channels back (0; ArduPilot's
        GCS_MAVLINK::handle_rc_channels_override): the RC receiver's input or another
        station's pilot input is what the vehicle uses from then on. Not a command message:
        it does not count as one and is no reference for the wire-resolution comparison."""
        msg = self.profile.release(self.target_system, self.target_component)
        self.link.send(msg)
        self._period_msgs.append(msg)
        self.counters["releases_sent"] += 1
        self._release_in, self._released = None, True
        self._last_key = None              # the next command (after the hand-back) goes out
        self.log.event(self._t if math.isfinite(self._t) else None, "released",
                       "RC overrides released; no pilot input until the vehicle is handed back")

    def _send(self, msg, now: float, force: bool = False, kind: int = TX_SAFETY) -> bool:
        """One command message (``kind``: a TX_* code, for its counter), through the rate cap."""
        if not self.limiter.allow(now, force):
            return False
        self.link.send(msg)
        self._last_msg, self._last_send = msg, now
        self._last_key = self.profile.resolution(msg)
        self._last_tx_t = self._t
        self._period_msgs.append(msg)
        self.counters["commands_sent"] += 1
        self.counters[TX_COUNTERS[kind]] += 1
        return True

    def _command(self, msg, now: float, t: float, event: bool) -> int:
        """This period's command message, if any; returns its TX_* code for the log.

        Without a trigger: every period. With one: when the command differs on the wire
        from the last transmitted (a controller event; without one, a held command that
        the bridge itself changed: resuming after neutral, the slew limit, a new joystick
        gain); an event that moves no count is suppressed (no event on the wire); a
        keep-alive repeat once ``keepalive`` s of controller time passed without a message.
        """
        c = self.counters
        if event:
            c["controller_events"] += 1
        if not self.controller.triggered:
            return TX_EVENT if self._send(msg, now, kind=TX_EVENT) else TX_NONE
        if self.profile.resolution(msg) != self._last_key:
            kind = TX_EVENT if event else TX_UPDATE
            return kind if self._send(msg, now, kind=kind) else TX_NONE
        tx = TX_NONE
        if event:
            c["events_suppressed"] += 1
            tx = TX_SUPPRESSED
        ka = self.cfg.keepalive
        if ka and t - self._last_tx_t >= ka - 1e-9 and self._send(self._last_msg, now, kind=TX_KEEPALIVE):
            tx = TX_KEEPALIVE
        return tx

    def saturation(self, out, tau) -> np.ndarray:
        """Axes whose demand exceeded the full-stick wrench (before any clip), as a mask.

        From the controller's ``tau_demand`` when the FMU has it; otherwise an axis the
        controller clipped sits exactly at its ``tau_limit`` (= the full-stick wrench), so
        |tau| >= limit marks it (a demand of exactly the limit is counted too).
        """
        demand = self.controller.demand(out)
        if demand is not None:
            sat = np.abs(demand) > self.max_wrench
        elif self.cfg.limit_controller:
            sat = np.abs(tau) >= self.max_wrench * (1.0 - 1e-9)
        else:
            sat = np.abs(tau) > self.max_wrench
        return sat & np.array(self.profile.actuated)

    def control_step(self, k: int, t: float, now: float, late: float = 0.0, fresh: bool = True) -> None:
        """One control period at controller time ``t``: safety, controller, command, log row."""
        cfg = self.cfg
        tel = self.telemetry
        self._t = t
        self._period_msgs = []
        if not cfg.lockstep:
            age = tel.age(now)
        elif fresh:
            # Lock step: the vehicle waits for this command, so a new frame is current
            # however long ago (in wall time) it arrived.
            age = 0.0
        else:       # lock step: no new telemetry frame within the stale timeout
            age = math.nextafter(self.stale_timeout, math.inf)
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
        sup = self.supervisor
        taken = False
        if sup.takeover is not None:
            if cfg.on_takeover == "neutral" and sup.may_resume(self.vehicle_mode, self.vehicle_armed):
                self.log.event(t, "handed-back", f"vehicle in {self.profile.mode_name(self.vehicle_mode)} and "
                               "armed again: control resumes")
                self._release_in, self._released = None, False
            else:
                reason = reason or f"takeover: {sup.takeover}"
                taken = True
                self.counters["takeover_steps"] += 1
        if reason is None and self.mission_link is not None:
            reason = self.mission_link.hold_reason
        if reason is None and not self.vehicle_armed and not self._disarmed_warned:
            self._disarmed_warned = True
            self.log.event(t, "warning", "vehicle is disarmed: commands are ignored until it is armed")
        nan6 = (float("nan"),) * 6
        if reason is not None:
            self.limiter.reset()
            if taken:
                # The vehicle is someone else's: the neutral went out at the takeover; the
                # release follows, then nothing (pinned overrides would lock the pilot out).
                msg, tx = None, TX_NONE
                if self._release_in is not None:
                    self._release_in -= 1
                    if self._release_in <= 0:
                        self._release()
                        tx = TX_RELEASE
            else:
                msg = self.profile.neutral(self.target_system, self.target_component)
                tx = TX_SAFETY if self._send(msg, now, force=True) else TX_NONE
            self.counters["neutral_steps"] += 1
            row_tau, row_u, row_ref = nan6, (0.0,) * 6, nan6
            e_norm = s_norm = sat_ctrl = event = float("nan")
            sat_mask = 0
        else:
            out = self.controller.step(t, self.h, eta, nu)
            if self.mission_link is not None:
                self.mission_link.after_step(t)
            tau = out[0:6]
            u, _ = normalize(tau, self.max_wrench)
            sat = self.saturation(out, tau)
            u = self.limiter.slew(u, self.h)
            msg = self.profile.encode(u, self.target_system, self.target_component)
            event = self.controller.event(out)
            tx = self._command(msg, now, t, event)
            event = 1 if event else 0
            self.counters["control_steps"] += 1
            sat_mask = int(sum(1 << i for i in range(6) if sat[i]))
            e_norm, s_norm, sat_ctrl = float(out[12]), float(out[13]), float(out[14])
            if sat_mask:
                self.counters["saturated_steps"] += 1
                self.saturated_axes += sat
            row_tau, row_u = tuple(tau.tolist()), tuple(u.tolist())
            row_ref = tuple(ControllerHost.eta_ref(out).tolist())
        self.counters["steps"] += 1
        if self.log.dir is not None:
            wire = self.profile.wire(msg) if msg is not None else self._nan_wire
            self.log.step((k, float(t), float(now - self.log.t0), float(late * 1e3),
                           float(age) if math.isfinite(age) else float("nan"),
                           1 if reason else 0,
                           *(tuple(eta.tolist()) if eta is not None else nan6),
                           *(tuple(nu.tolist()) if nu is not None else nan6),
                           *row_tau, *row_u, *wire, e_norm, s_norm, sat_ctrl, sat_mask, *row_ref, event, tx))

    def _envelope_action(self, now: float) -> None:
        action = self.cfg.envelope_action
        if action == "neutral":
            return
        name = self.profile.surface_mode if action == "surface" and self.profile.surface_mode \
            else self.profile.hold_mode
        number = self.profile.mode_number(name)
        if self.vehicle_mode != number and now - self._last_mode_request > 1.0:
            self._last_mode_request = now
            self.request_mode(name, wait=False)      # also tells the supervisor: not a takeover
            self.log.event(None, "mode-request", f"{name} ({number}) after envelope breach")

    def _housekeeping(self, now: float) -> None:
        self._heartbeat(now)
        if self.mission_link is not None:
            self.mission_link.tick(now, self._t)
        # ArduPilot forgets message intervals on reboot, and a GCS may change them:
        # re-request when the state has been stale for a while.
        if self.telemetry.age(now) > max(2.0, 4 * self.stale_timeout) and now - self._last_rerequest > 2.0:
            self._last_rerequest = now
            for name in self.telemetry.required:
                rate = self.stream_rates.get(name) or self.cfg.telemetry_rate_hz or self.cfg.rate_hz
                self.link.send(self.link.mav.command_long_encode(
                    self.target_system, self.target_component, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
                    0, MSG_IDS[name], int(round(1e6 / rate)), 0, 0, 0, 0, 0))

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

    def _check_takeover_exit(self) -> None:
        if self._takeover_pending and self.cfg.on_takeover == "exit":
            raise TakenOver(f"vehicle taken over: {self.supervisor.takeover}")

    def _loop_realtime(self) -> None:
        cfg = self.cfg
        if cfg.clock == "vehicle":
            self.scheduler = sched = VehicleScheduler(self.h, self.vclock, self.clock,
                                                      max_gap=max(self.stale_timeout, 2.0 * self.h))
        else:
            self.scheduler = sched = Scheduler(self.h / cfg.time_scale, self.clock)
        if not self._prepared:
            self._realtime_tuning()
        n_max = math.inf if cfg.duration is None else int(round(cfg.duration / self.h))
        self.cpu.start()
        wall0 = self.clock()
        poll = self.link.poll
        sched.start()
        try:
            while not self._stop:
                k, now = sched.wait(poll)
                if k > n_max or self._stop:
                    break
                self.control_step(k, k * self.h, now, sched.lateness[-1])
                sched.done()
                self._housekeeping(now)
            self._check_takeover_exit()
        finally:
            self._loop_wall = self.clock() - wall0
            self.cpu_share = self.cpu.share()

    def _loop_lockstep(self) -> None:
        cfg = self.cfg
        tel = self.telemetry
        last_ms = None
        ms0 = None
        k = 0
        last_fresh = self.clock()
        # Announce the ticks with one for the time the vehicle is at (it does not step): from
        # then on the vehicle steps per tick, not per command, from the first period on.
        ms = tel.complete_time()
        if ms is not None:
            self.link.send(self.link.mav.timesync_encode(0, ms * 1_000_000))
        self.cpu.start()
        wall0 = self.clock()
        try:
            while not self._stop:
                ms = self._await_frame(last_ms, self.stale_timeout)
                fresh = ms is not None
                if self._stop:
                    break
                now = self.clock()
                if fresh:
                    last_fresh = now
                    if ms0 is None:
                        ms0 = ms
                    if tel.reboots and last_ms is not None and ms < last_ms:
                        raise BridgeError("the vehicle rebooted during a lock-step run")
                    t = (ms - ms0) / 1000.0
                    if cfg.duration is not None and t > cfg.duration + 1e-9:
                        break
                    last_ms = ms
                    self._tick_ns = ms * 1_000_000 + self._h_ns
                    self._lockstep_period(k, t, now)
                    k += 1
                    if cfg.duration is not None and t >= cfg.duration - 1e-9:
                        # The last period is done. Its datagram may have been lost: wait (a
                        # bounded time, the frame may never come) for the frame that shows the
                        # vehicle stepped, re-sending it if the vehicle repeats its frame.
                        self._await_frame(last_ms, min(self.stale_timeout, 2.0))
                        break
                    continue
                t = (last_ms - ms0) / 1000.0 if last_ms is not None else 0.0
                if now - last_fresh > cfg.heartbeat_timeout:
                    # In lock step nothing moves without the vehicle: end with a clear status.
                    raise LinkLost(f"lock step: no new telemetry frame for {now - last_fresh:.1f} s "
                                   f"(> heartbeat timeout {cfg.heartbeat_timeout:g} s) after t = {t:.3f} s; "
                                   "the vehicle stopped or the link is down"
                                   + ("" if now - self.last_heartbeat <= cfg.heartbeat_timeout
                                      else " (no vehicle heartbeat either)"))
                self._lockstep_period(k, t, now, fresh=False)
                k += 1
            self._check_takeover_exit()
        finally:
            self._loop_wall = self.clock() - wall0
            self.cpu_share = self.cpu.share()

    def _await_frame(self, last_ms, timeout: float):
        """Lock step: the time (ms) of the first complete telemetry frame newer than
        ``last_ms``, or None after ``timeout`` s (or on stop). Meanwhile the heartbeats go on
        and, when the vehicle re-sends the frame already answered (our datagram of command
        and tick was lost), that datagram is sent again: the vehicle steps once per tick and
        ignores a tick it has already stepped for."""
        tel = self.telemetry
        deadline = self.clock() + timeout
        while True:
            ms = tel.complete_time()
            if ms is not None and (last_ms is None or ms > last_ms):
                return ms
            now = self.clock()
            if tel.repeat_pending:
                tel.repeat_pending = False
                if self._last_period_msgs and now - self._period_sent > 0.1:
                    self._period_sent = now
                    with self.link.batch():
                        for m in self._last_period_msgs:
                            self.link.send(m)
                    self.counters["lockstep_resends"] += 1
            if now >= deadline or self._stop:
                return None
            self._heartbeat(now)
            self.link.poll(min(0.05, deadline - now))

    def _lockstep_period(self, k: int, t: float, now: float, fresh: bool = True) -> None:
        """One lock-step period: the command (if any) and the tick in one datagram.

        The tick (TIMESYNC request, ts1 = the frame's time + h in ns) steps the vehicle
        once, whether or not the period sent a command; without a new frame the tick is
        the last one again, so the vehicle does not step blind. GCS heartbeats follow
        controller time too (at least 1 per simulated second): ArduPilot's GCS failsafe
        runs on its own clock, which in lock step is the simulated one.
        """
        with self.link.batch():
            self.control_step(k, t, now, fresh=fresh)
            if self._tick_ns is not None:
                tick = self.link.mav.timesync_encode(0, self._tick_ns)
                self.link.send(tick)
                self._period_msgs.append(tick)
                self.counters["ticks_sent"] += 1
        self._last_period_msgs, self._period_sent = self._period_msgs, now
        if t - self._last_hb_t >= 1.0:
            self._last_hb_t = t
            self._heartbeat(now, force=True)
        self._housekeeping(now)

    # ================================================================== shutdown
    def _shutdown(self) -> None:
        link = self.link
        self.supervisor.active = False        # our own disarm below is not a takeover
        try:
            if link is not None and self.target_system is not None and self.profile is not None:
                taken = self.supervisor.takeover is not None
                if not (taken and self._released):
                    if not taken:
                        neutral = self.profile.neutral(self.target_system, self.target_component)
                        for _ in range(3):
                            link.send(neutral)
                    # The release a period after the neutral (the takeover's neutral, or the
                    # one above): the vehicle has read the neutral first (RELEASE_PERIODS).
                    self._pump(self.h / self.cfg.time_scale)
                    link.send(self.profile.release(self.target_system, self.target_component))
                    self.counters["releases_sent"] += 1
                if self.cfg.disarm_on_exit and (self.armed_by_us or self.vehicle_armed) and not taken:
                    result = self.command_long(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                               timeout=0.5, retries=2)
                    self.log.event(None, "disarm", RESULT_NAMES.get(result, "no COMMAND_ACK")
                                   if result is not None else "no COMMAND_ACK")
                elif taken and self.vehicle_armed:
                    self.log.event(None, "not-disarming", "the vehicle was taken over: it is not the bridge's to disarm")
                self.log.event(None, "exit", "RC overrides released at the takeover; nothing sent since"
                               if taken and self._released else
                               ("RC overrides released" if taken else "neutral sent, RC overrides released"))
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

    def _command_summary(self) -> dict:
        """Command messages against one per period (what periodic transmission sends)."""
        c = self.counters
        periods, sent = c["steps"], c["commands_sent"]
        return {"trigger": str(self.cfg.controller_params.get("trigger", "none")),
                "keepalive_s": self.cfg.keepalive if self.controller is not None and self.controller.triggered
                else None,
                "rc_override_time_s": self.override_time,
                "periods": periods, "messages": sent,
                "controller_events": c["controller_events"], "events_sent": c["events_sent"],
                "events_suppressed": c["events_suppressed"], "keepalives": c["keepalives"],
                "updates_sent": c["updates_sent"], "safety_sent": c["safety_sent"],
                "saved": periods - sent, "saved_pct": 100.0 * (periods - sent) / periods if periods else 0.0,
                "reduction": periods / sent if sent else None}

    def _make_summary(self) -> dict:
        out = {"connect": self.cfg.connect, "mode": "lockstep" if self.cfg.lockstep else "realtime",
               "clock": None if self.cfg.lockstep else self.cfg.clock,
               "vehicle_clock_rate": self.vclock.rate if self.vclock.ready else None,
               "rate_hz": self.cfg.rate_hz, "time_scale": self.cfg.time_scale,
               "profile": self.profile.name if self.profile else None,
               "max_wrench": self.max_wrench.tolist(), "max_wrench_source": self.max_wrench_source,
               "vehicle_model": self.model, "vehicle_model_fits": self.model_fits,
               "js_gain": self.profile.gain if self.profile else self.gain,
               "vehicle": {"system": self.target_system, "component": self.target_component,
                           "mav_type": self.vehicle_type},
               "counters": dict(self.counters),
               "saturated_axes": {a: int(n) for a, n in zip(AXES, self.saturated_axes)},
               "telemetry_rates": {"accepted_hz": dict(self.stream_rates), "measured_hz": self.measured_rate,
                                   "stale_timeout_s": self.stale_timeout},
               "takeovers": self.supervisor.takeovers,
               "exit_reason": self.exit_reason,
               "loop_wall_s": self._loop_wall,
               "cpu_share": getattr(self, "cpu_share", None),
               "watchdog_trips": self.watchdog.trips,
               "commands_suppressed": self.limiter.suppressed,
               "commands": self._command_summary(),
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
        if self.mission_link is not None:
            out["mission"] = self.mission_link.summary()
        return out
