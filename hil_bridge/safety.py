"""Safety: watchdog on telemetry and link, command limiter, operating envelope (DESIGN §10).

Every control period the bridge asks :class:`Watchdog` whether it may control. If the
state is stale (oldest required sample older than ``stale_timeout``, default 0.5 s) or
the vehicle's heartbeat is gone (``heartbeat_timeout``), the command of *that same
period* is neutral, and the transition is logged once, with its reason. ArduSub itself
disarms after 5 s without GCS heartbeats and neutralizes after 3 s without pilot input,
so the bridge keeps sending heartbeats and (neutral) commands throughout.

:class:`Envelope` forces neutral and a surfacing/hold mode when the vehicle leaves the
configured depth or horizontal radius; the breach is latched (the bridge does not take
control back by itself). :class:`CommandLimiter` caps the message rate and, optionally,
the rate of change of the normalized command.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


class SafetyError(ValueError):
    """A bad safety setting; the message names it and what is allowed."""


def _positive(name: str, value, allow_none: bool = True):
    if value is None and allow_none:
        return None
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise SafetyError(f"{name} must be a number > 0, got {value!r}") from None
    if not (math.isfinite(x) and x > 0.0):
        raise SafetyError(f"{name} must be > 0, got {value!r}")
    return x


class Watchdog:
    """Decides, each period, whether the bridge may command the vehicle.

    Parameters
    ----------
    stale_timeout : float
        Largest acceptable age of the state, s.
    heartbeat_timeout : float
        Largest acceptable age of the vehicle's last HEARTBEAT, s (link loss).
    """

    def __init__(self, stale_timeout: float = 0.5, heartbeat_timeout: float = 3.0):
        self.stale_timeout = _positive("stale timeout", stale_timeout, False)
        self.heartbeat_timeout = _positive("heartbeat timeout", heartbeat_timeout, False)
        self.reason: str | None = "no telemetry yet"
        self.trips = 0

    def check(self, telemetry_age: float, heartbeat_age: float) -> tuple[str | None, bool]:
        """(reason for neutral or None, changed since the last call)."""
        if heartbeat_age > self.heartbeat_timeout:
            reason = f"link lost: no vehicle heartbeat for {_fmt_age(heartbeat_age)}"
        elif telemetry_age > self.stale_timeout:
            reason = f"telemetry stale: state {_fmt_age(telemetry_age)} old > {self.stale_timeout:g} s"
        else:
            reason = None
        changed = (reason is None) != (self.reason is None) or (
            reason is not None and self.reason is not None and reason.split(":")[0] != self.reason.split(":")[0])
        if changed and reason is not None:
            self.trips += 1
        self.reason = reason
        return reason, changed


def _fmt_age(age: float) -> str:
    return "ever" if math.isinf(age) else f"{age:.3f} s"


@dataclass
class Envelope:
    """Where the controller may drive the vehicle.

    Attributes
    ----------
    max_depth : float or None
        Deepest allowed depth, m (positive down).
    geofence_radius : float or None
        Largest horizontal distance from ``center``, m.
    center : tuple
        Geofence centre (north, east), m, in the vehicle's local NED frame.
    """

    max_depth: float | None = None
    geofence_radius: float | None = None
    center: tuple = (0.0, 0.0)

    def __post_init__(self):
        if self.max_depth is not None:
            d = float(self.max_depth)
            if not math.isfinite(d):
                raise SafetyError(f"max depth must be finite (m, positive down), got {self.max_depth!r}")
            self.max_depth = d
        self.geofence_radius = _positive("geofence radius", self.geofence_radius)
        if len(self.center) != 2:
            raise SafetyError(f"geofence centre is (north, east) in m, got {self.center!r}")
        self.center = (float(self.center[0]), float(self.center[1]))

    @property
    def active(self) -> bool:
        return self.max_depth is not None or self.geofence_radius is not None

    def check(self, eta) -> str | None:
        """Why ``eta`` is outside the envelope, or None."""
        if self.max_depth is not None and eta[2] > self.max_depth:
            return f"envelope: depth {eta[2]:.2f} m > max depth {self.max_depth:g} m"
        if self.geofence_radius is not None:
            r = math.hypot(eta[0] - self.center[0], eta[1] - self.center[1])
            if r > self.geofence_radius:
                return f"envelope: {r:.1f} m from the geofence centre > radius {self.geofence_radius:g} m"
        return None


class CommandLimiter:
    """Caps the command message rate and (optionally) the slew of the normalized command.

    Parameters
    ----------
    max_rate_hz : float or None
        Largest rate of command messages, Hz (None: no cap). Neutral commands on a
        safety event are always sent.
    slew_per_s : float or None
        Largest change of each normalized axis per second (None: no slew limit).
    """

    def __init__(self, max_rate_hz: float | None = None, slew_per_s: float | None = None):
        self.max_rate_hz = _positive("max command rate", max_rate_hz)
        self.slew_per_s = _positive("slew limit", slew_per_s)
        self.min_interval = 1.0 / self.max_rate_hz if self.max_rate_hz else 0.0
        self.last_sent = -math.inf
        self.last_u = np.zeros(6)
        self.suppressed = 0

    def allow(self, now: float, force: bool = False) -> bool:
        # 0.5 ms of grace: a scheduler tick that fires a hair early is not a burst.
        if force or now - self.last_sent >= self.min_interval - 5e-4:
            self.last_sent = now
            return True
        self.suppressed += 1
        return False

    def slew(self, u: np.ndarray, dt: float) -> np.ndarray:
        if self.slew_per_s is not None:
            step = self.slew_per_s * dt
            u = np.clip(u, self.last_u - step, self.last_u + step)
        self.last_u = np.array(u, dtype=float)
        return u

    def reset(self) -> None:
        self.last_u = np.zeros(6)
