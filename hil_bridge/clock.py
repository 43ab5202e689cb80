"""Fixed-rate scheduling on the wall clock, and its timing statistics (bench figures).

Ticks are placed on an absolute grid t_k = t_0 + k P (no drift from accumulated sleep
errors). Between ticks the caller's ``poll(timeout)`` waits on the link socket, so
telemetry is handled as it arrives and the wait ends at the deadline. Recorded per tick:

* period error: (start_k - start_(k-1)) - P, the jitter of the control period;
* lateness: start_k - t_k;
* a *missed deadline*: the tick's command went out after the next tick was due
  (start_k + compute > t_(k+1)), or whole periods were skipped because the loop was late.

Linux adds up to 50 us of timer slack to every sleep of an ordinary process; the
scheduler asks for 1 us (``prctl(PR_SET_TIMERSLACK)``) where it can.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import math
import time
from array import array

import numpy as np

PR_SET_TIMERSLACK = 29


def set_timer_slack(ns: int = 1000) -> bool:
    """Ask the kernel for ``ns`` of timer slack for this thread (Linux); True on success."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


class Scheduler:
    """Absolute-deadline periodic ticks with jitter and deadline bookkeeping.

    Parameters
    ----------
    period : float
        Wall-clock period P, s (> 0).
    clock : callable
        Monotonic clock, s.
    """

    def __init__(self, period: float, clock=time.perf_counter):
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f"scheduler period must be > 0 s, got {period!r}")
        self.period = float(period)
        self.clock = clock
        self.k = 0
        self.t0 = None
        self.starts = array("d")
        self.lateness = array("d")
        self.compute = array("d")
        self.missed = 0
        self.skipped = 0
        self._tick_start = None
        self._scheduled = None

    def start(self, now: float | None = None) -> None:
        self.t0 = self.clock() if now is None else now
        self.k = 0

    def deadline(self, k: int | None = None) -> float:
        return self.t0 + (self.k if k is None else k) * self.period

    def wait(self, poll) -> tuple[int, float]:
        """Run ``poll(timeout)`` until tick k is due; returns (k, start time)."""
        if self.t0 is None:
            self.start()
        due = self.deadline()
        clock = self.clock
        while True:
            remaining = due - clock()
            if remaining <= 0.0:
                break
            poll(remaining)
        now = clock()
        late = now - due
        if late >= self.period:
            # Whole periods went by while we were busy: skip them (keeping the grid) and
            # count each one as a missed deadline.
            skip = int(late // self.period)
            self.skipped += skip
            self.missed += skip
            self.k += skip
            due = self.deadline()
            late = now - due
        self.starts.append(now)
        self.lateness.append(late)
        self._tick_start, self._scheduled = now, due
        return self.k, now

    def done(self, now: float | None = None) -> None:
        """Mark the tick's command as sent; advances to the next tick."""
        now = self.clock() if now is None else now
        if self._tick_start is not None:
            self.compute.append(now - self._tick_start)
            if now > self._scheduled + self.period:
                self.missed += 1
        self.k += 1

    def summary(self) -> dict:
        """Timing statistics in milliseconds (period error, lateness, compute) and counts."""
        starts = np.frombuffer(self.starts, dtype=float)
        out = {"period_ms": self.period * 1e3, "ticks": int(len(starts)),
               "missed_deadlines": int(self.missed), "skipped_ticks": int(self.skipped)}
        if len(starts) >= 2:
            err = np.abs(np.diff(starts) - self.period) * 1e3
            out["period_error_ms"] = _percentiles(err)
        late = np.frombuffer(self.lateness, dtype=float) * 1e3
        if len(late):
            out["lateness_ms"] = _percentiles(late)
        comp = np.frombuffer(self.compute, dtype=float) * 1e3
        if len(comp):
            out["compute_ms"] = _percentiles(comp)
        return out


def _percentiles(x: np.ndarray) -> dict:
    return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
            "max": float(np.max(x)), "mean": float(np.mean(x))}


class CpuMeter:
    """CPU share of this process over an interval: (user + system CPU) / wall."""

    def __init__(self):
        self.start()

    def start(self) -> None:
        self._cpu0, self._wall0 = time.process_time(), time.perf_counter()

    def share(self) -> float:
        wall = time.perf_counter() - self._wall0
        return (time.process_time() - self._cpu0) / wall if wall > 0 else 0.0
