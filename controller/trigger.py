"""Event-triggered transmission of the command (the paper's first item of future work).

The law, the network and the observer run at every controller step; only the command that
reaches the actuators is event-based: it is transmitted when it has drifted far enough from
the last transmitted one, and held in between. The three rules are those of Xing, Wen, Liu,
Su & Cai, "Event-triggered adaptive control for a class of uncertain nonlinear systems",
IEEE Trans. Automatic Control 62(4):2071-2076, 2017, on a normalized command
u_i = tau_i / sigma_i (no mixing of N and N m; sigma_i is ``et_scale[i]``, by default the
nominal M_ii times 1 m/s2 or 1 rad/s2; with fin actuation the actuator commands over their
limits, 20 deg and 1500 rpm), and |x| = max_i |x_i|:

* ``fixed``:     transmit when |u - u_k| >= m;
* ``relative``:  transmit when |u - u_k| >= delta |u| + m;
* ``switching``: relative while |u| < D (``et_threshold``), fixed above it, with the fixed
  threshold delta D + m that meets the relative one at |u| = D (Xing et al.'s m_2): the
  error a large command can carry is capped;
* ``periodic``:  transmit every ``et_period`` seconds (the comparison at the same rate);
* ``none``:      transmit at every step (the periodic law).

Between events u_applied = u_k, so u_applied = u + e with |e| < m (fixed) or
|e| < delta |u| + m (relative): the residual the trigger adds to the sliding dynamics
(docs/controller.md derives the bound and the minimum time between events).
"""
from __future__ import annotations

import math

import numpy as np

from .params import Param, vector_params

TRIGGERS = ("none", "fixed", "relative", "switching", "periodic")

TRIGGER_PARAMETERS = [
    Param("trigger", "none", "", "Event-triggered command: none (every step), fixed, relative, "
          "switching (Xing et al. 2017), periodic (every et_period s)", kind="string",
          choices=TRIGGERS),
    Param("et_delta", 0.2, "1", "Relative threshold delta of the relative/switching rules", lo=0.0,
          hi=0.99),
    Param("et_m", 0.05, "1", "Absolute threshold m (normalized command units)", lo=0.0),
    Param("et_threshold", 1.0, "1", "Switching rule: |u| above which the fixed rule applies", lo=0.0),
    Param("et_period", 0.1, "s", "Period of the periodic rule", lo=0.0, lo_open=True),
    *vector_params("et_scale", 6, [0.0] * 6, ["N"] * 3 + ["N.m"] * 3, "Normalization sigma of the "
                   "wrench for the trigger (0: nominal M_ii x 1 m/s2 or 1 rad/s2)", lo=0.0),
]


class EventTrigger:
    """The triggering rule and its memory (the last transmitted command, the event count)."""

    def __init__(self, rule: str, delta: float, m: float, threshold: float, period: float, scale):
        if rule not in TRIGGERS:
            raise ValueError(f"trigger must be one of {', '.join(TRIGGERS)}, got {rule!r}")
        self.rule, self.delta, self.m = rule, float(delta), float(m)
        self.threshold, self.period = float(threshold), float(period)
        self.inv_scale = (1.0 / np.asarray(scale, dtype=float)).tolist()
        self.reset()

    def reset(self) -> None:
        self.held = None          # normalized command last transmitted
        self.events = 0
        self.last_event_t = -math.inf
        self._decided = None      # (u, its normalized values) of the last decide, for transmit

    def decide(self, t: float, u: np.ndarray) -> bool:
        """True if the command ``u`` (physical units) must be transmitted at time ``t``."""
        if self.rule == "none" or self.held is None:
            return True
        if self.rule == "periodic":
            return t - self.last_event_t >= self.period - 1e-9
        # Six axes in Python floats, written out: cheaper than numpy's per-call overhead and
        # than generators (trigger <= 5 %). max(d, -d) is |d| but for the sign of a zero, and
        # one max over the pairs decides as the max over the |d| (NaN included), so the
        # decision is the same as with abs.
        u0, u1, u2, u3, u4, u5 = u.tolist() if isinstance(u, np.ndarray) else u
        i0, i1, i2, i3, i4, i5 = self.inv_scale
        x0, x1, x2, x3, x4, x5 = xs = [u0 * i0, u1 * i1, u2 * i2, u3 * i3, u4 * i4, u5 * i5]
        if type(u) is list:              # transmit(t, u) of the same list takes these values
            self._decided = (u, xs)
        h0, h1, h2, h3, h4, h5 = self.held
        gap = max(x0 - h0, h0 - x0, x1 - h1, h1 - x1, x2 - h2, h2 - x2, x3 - h3, h3 - x3,
                  x4 - h4, h4 - x4, x5 - h5, h5 - x5)
        if self.rule == "fixed":
            return gap >= self.m
        size = max(x0, -x0, x1, -x1, x2, -x2, x3, -x3, x4, -x4, x5, -x5)
        if self.rule == "switching" and size >= self.threshold:
            return gap >= self.delta * self.threshold + self.m
        return gap >= self.delta * size + self.m

    def transmit(self, t: float, u: np.ndarray) -> None:
        decided = self._decided
        if decided is not None and decided[0] is u:
            # decide's normalization of this very list (the tracking controller's lists are
            # replaced, never edited): the same products, not made twice.
            self.held = decided[1]
        else:
            u0, u1, u2, u3, u4, u5 = u.tolist() if isinstance(u, np.ndarray) else u
            i0, i1, i2, i3, i4, i5 = self.inv_scale
            self.held = [u0 * i0, u1 * i1, u2 * i2, u3 * i3, u4 * i4, u5 * i5]
        self._decided = None
        self.events += 1
        self.last_event_t = t

    def get_state(self) -> dict:
        return {"held": None if self.held is None else list(self.held), "events": self.events,
                "last_event_t": self.last_event_t if math.isfinite(self.last_event_t) else None}

    def set_state(self, state: dict) -> None:
        held = state.get("held")
        self.held = None if held is None else [float(v) for v in held]
        self.events = int(state.get("events", 0))
        last = state.get("last_event_t")
        self.last_event_t = -math.inf if last is None else float(last)
        self._decided = None
