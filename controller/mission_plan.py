"""Flying a deadline mission: the leg reference, the plan with its guarantee, the monitor (issue 19).

The controller (controller/tracking.py, ``mission_legs > 0``) hands the reference and the
choice of T to a :class:`MissionSupervisor`. Per leg (docs/missions.md has the worked rule):

**Reference.** The leg's path (straight from the leg's start to its end, or the arc) is
flown with the quintic timing sigma(t) = L S((t - t_s) / D) (S = 10 tau^3 - 15 tau^4 +
6 tau^5, C2, at rest at both ends; peak speed 15 L / (8 D), so D >= 15 L / (8 v_limit)).
The heading turns from the start heading to the path's tangent over the first 30 % of the
leg and, with a declared end heading, to it over the last 30 %. After t_s + D the reference
holds the end point (station keeping) until the leg is over: arrival, then ``hold_s``.

**Plan (at the leg's start, and at every re-plan).** From the error (e, e_dot) at the plan
time t_p the feasibility check (controller/feasibility.FastCheck, always in auto mode)
picks the smallest feasible T (and T2), with its honest settling bound B = T2 / lambda + T.
The plan assumes the error *envelope*

    ||e(t)|| <= r_p + b    for t < t_p + B,        ||e(t)|| <= b  after,

with r_p = ||e(t_p)|| and b = mission_envelope x max(settling_band, practical band of T)
(weighted); the position error is then at most delta(t) = envelope / min(Lambda_xyz) m.
With dist(tau) the reference's distance to the leg's end:

* guaranteed arrival by  a_hi = t_s + max(t_p - t_s + B, tau_hi D), tau_hi the last entry
  of dist into r_acc - delta_after (after it the reference stays that close);
* guaranteed not before the window opens if every instant t < earliest has
  dist(tau(t)) > r_acc + delta(t);
* the leg is **guaranteed** if the check is feasible, r_acc > delta_after, a_hi <= latest
  and the early condition holds. D is the one that centres the nominal arrival
  (the reference entering r_acc) in the window, within [D_early, D_late] (the smallest D
  with the early condition, the largest with a_hi <= latest); without a deadline D_early.
  Refused: the reason, and the earliest arrival it could guarantee (a_hi at D_early).
  The check runs along the reference's timing: the search uses the check of the fastest
  timing (D_v = the speed limit's), the verdict the check of the timing chosen.

**Monitor (every step).** When ||e|| leaves the envelope the plan assumed, the check runs
again from the current state (same path timing), a new T is taken and the guarantee
re-evaluated from there: kept (a re-plan), or the deadline is declared lost at once, not
when it passes. The premise monitor compares the disturbance the controller observes (the
observer's disturbance state with ``ukf_dist``, else the network's estimate) with the
declared ``mission_residual``; above it for ``mission_residual_hold`` s, the guarantee of the
leg is withdrawn (reason ``premise``), said at once in the outputs and the log.

Every decision is a log line (:meth:`MissionSupervisor.take_messages`) and an output.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .feasibility import FastCheck
from .mission import Leg, Mission, arc_sweep
from .params import Param
from .trajectory import smoothstep5

#: Reason codes of ``leg_reason`` (0: guaranteed; the rest say why not, or why lost).
REASONS = {
    0: "ok",
    1: "late",        # the earliest arrival it can guarantee is after the window closes
    2: "infeasible",  # the feasibility check refuses the start (limits, envelope, residual)
    3: "lost",        # a re-plan after the error left the envelope cannot meet the deadline
    4: "premise",     # the observed residual exceeds the declared one: guarantee withdrawn
    5: "radius",      # the acceptance radius is within the tracking band (no arrival proof)
    6: "early",       # no timing keeps the vehicle out of the acceptance radius before the window
    7: "geometry",    # the leg cannot be flown from where it starts (an arc off its circle)
}
REASON_CODES = {v: k for k, v in REASONS.items()}
#: Why a leg may regain its guarantee when the check is run again later (the check refused
#: the state, or the premise was false for a while); a late verdict only gets later.
RECHECKABLE = ("infeasible", "early", "premise")
HEADING_SHARE = 0.3               # share of the leg over which the heading turns
_GRID = np.linspace(0.0, 1.0, 241)

MISSION_MONITOR_PARAMETERS = [
    Param("mission_ramp", 10.0, "s", "Mission reference: time of the smooth speed ramp at each "
          "end of a leg (shorter legs ramp over half their duration)", lo=0.0, lo_open=True, hi=600.0),
    Param("mission_envelope", 2.0, "1", "Mission plan: the error envelope after settling, as a "
          "multiple of max(settling_band, practical band) (weighted)", lo=1.0, hi=100.0),
    Param("mission_residual", 0.0, "N", "Declared bound of the lumped disturbance force the "
          "controller may observe, ||(X, Y, Z)|| (a disturbance observer's state with ukf_dist or "
          "ptobs, else the model residual tau - (M nu_dot + C nu + D nu + g)); 0 = no premise "
          "monitor", lo=0.0),
    Param("mission_residual_tau", 2.0, "s", "Low-pass time constant of the model residual",
          lo=0.0),
    Param("mission_recheck", 1.0, "s", "A leg whose guarantee the check refused (or withdrew on "
          "the premise) is checked again this often until it arrives (0 = never)", lo=0.0),
    Param("mission_residual_hold", 1.0, "s", "The observed residual must exceed mission_residual "
          "this long before the guarantee is withdrawn", lo=0.0),
]

#: Outputs of a mission (tracking.OUTPUTS rows; present in ``out`` only with mission_legs > 0).
MISSION_OUTPUTS = (
    ("mission_leg", 1, ("1",), "Mission: the leg being flown (1-based; 0 = no mission)"),
    ("mission_done", 1, ("1",), "Mission: 1 once the last leg's arrival and hold are over"),
    ("mission_guaranteed_legs", 1, ("1",), "Mission: legs guaranteed by the check of the whole "
     "mission at its start"),
    ("leg_guaranteed", 1, ("1",), "Leg: 1 while the arrival in the window is guaranteed"),
    ("leg_predicted_s", 1, ("s",), "Leg: predicted arrival (the reference entering the "
     "acceptance radius), mission time"),
    ("leg_bound_s", 1, ("s",), "Leg: latest arrival the current plan guarantees (under its "
     "premise), mission time; 0 if none"),
    ("leg_earliest_s", 1, ("s",), "Leg: earliest arrival the controller can guarantee "
     "(= leg_bound_s when guaranteed)"),
    ("leg_window_open_s", 1, ("s",), "Leg: the window's opening, mission time"),
    ("leg_window_close_s", 1, ("s",), "Leg: the window's closing, mission time (0 = none)"),
    ("leg_arrival_s", 1, ("s",), "Leg: measured arrival (0 until arrived)"),
    ("leg_replans", 1, ("1",), "Leg: re-plans so far"),
    ("leg_reason", 1, ("1",), "Leg: reason code (0 ok, 1 late, 2 infeasible, 3 lost, 4 premise, "
     "5 radius, 6 early, 7 geometry)"),
    ("residual_obs", 1, ("N",), "Observed lumped disturbance ||force|| the premise monitor "
     "compares with mission_residual"),
    ("premise_exceeded", 1, ("1",), "1 while the observed residual exceeds the declared one"),
)


def smoothstep_inverse(y: float) -> float:
    """tau in [0, 1] with S(tau) = y (S increasing); bisection."""
    if y <= 0.0:
        return 0.0
    if y >= 1.0:
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if smoothstep5(mid)[0] < y:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _wrap(x: float) -> float:
    return (x + math.pi) % (2.0 * math.pi) - math.pi


def _ramp_integral(x):
    """integral of S from 0 to x (x in [0, 1]): 5/2 x^4 - 3 x^5 + x^6."""
    x2 = x * x
    return x2 * x2 * (2.5 - 3.0 * x + x2)


# ---------------------------------------------------------------------------- reference
class LegPath:
    """The reference of one leg: path from ``p0`` (heading ``psi0``) to the leg's end,
    timed over [ts, ts + D] (module docstring); eta_d and two derivatives as lists."""

    def __init__(self, leg: Leg, p0, psi0: float, ts: float, D: float, ramp: float = 10.0):
        self.leg, self.ramp = leg, float(ramp)
        self.p0 = tuple(float(x) for x in p0)
        self.p1 = tuple(float(x) for x in leg.position)
        self.arc = leg.type == "arc"
        if self.arc:
            cn, ce = leg.arc.center
            self.c = (cn, ce)
            self.R0 = math.hypot(self.p0[0] - cn, self.p0[1] - ce)
            self.R1 = math.hypot(self.p1[0] - cn, self.p1[1] - ce)
            self.th0 = math.atan2(self.p0[1] - ce, self.p0[0] - cn)
            self.sweep = arc_sweep(leg, self.p0)
            self.sign = 1.0 if self.sweep > 0 else -1.0
            self.length = math.hypot(abs(self.sweep) * 0.5 * (self.R0 + self.R1), self.p1[2] - self.p0[2])
            base0 = self.th0 + self.sign * 0.5 * math.pi
            base1 = self.th0 + self.sweep + self.sign * 0.5 * math.pi
        else:
            self.delta = tuple(b - a for a, b in zip(self.p0, self.p1))
            self.length = math.dist(self.p0, self.p1)
            dn, de = self.delta[0], self.delta[1]
            self.bearing = math.atan2(de, dn) if math.hypot(dn, de) > 1e-6 else psi0
            base0 = base1 = self.bearing
        self.psi0 = float(psi0)
        self.d0 = _wrap(self.psi0 - base0)
        self.d1 = _wrap(math.radians(leg.heading_deg) - base1) if leg.heading_deg is not None else 0.0
        self.base0 = base0
        self.psi_end = base1 + self.d1
        self._time(ts, D)

    def retimed(self, ts: float, D: float) -> "LegPath":
        p = object.__new__(LegPath)
        p.__dict__.update(self.__dict__)
        p._time(ts, D)
        return p

    def _time(self, ts: float, D: float) -> None:
        """Timing over [ts, ts + D]: ramps of Ta = min(D / 2, ramp) at both ends, cruise V."""
        self.ts, self.D = float(ts), float(D)
        self.Ta = min(0.5 * self.D, self.ramp)
        self.V = self.length / (self.D - self.Ta) if self.D > self.Ta else 0.0

    @staticmethod
    def min_duration(length: float, speed: float, ramp: float) -> float:
        """The shortest D whose cruise speed L / (D - Ta) is within ``speed``."""
        D = length / speed + ramp
        return D if D >= 2.0 * ramp else 2.0 * length / speed

    def progress(self, t: float):
        """(f, f', f'') of the timing at t: the share of the path flown and its rates (1/s)."""
        L = self.length
        if self.D <= 0.0 or L <= 0.0:
            return 1.0, 0.0, 0.0
        u = t - self.ts
        D, Ta = self.D, self.Ta
        if u <= 0.0:
            return 0.0, 0.0, 0.0
        if u >= D:
            return 1.0, 0.0, 0.0
        V = self.V / L
        if u < Ta:
            x = u / Ta
            s, ds, _ = smoothstep5(x)
            return V * Ta * _ramp_integral(x), V * s, V * ds / Ta
        if u <= D - Ta:
            return V * (0.5 * Ta + (u - Ta)), V, 0.0
        x = (D - u) / Ta
        s, ds, _ = smoothstep5(x)
        return 1.0 - V * Ta * _ramp_integral(x), V * s, -V * ds / Ta

    def progress_grid(self) -> np.ndarray:
        """f on the grid tau = (t - ts) / D in _GRID."""
        L, D, Ta = self.length, self.D, self.Ta
        if D <= 0.0 or L <= 0.0:
            return np.ones_like(_GRID)
        u = _GRID * D
        V = self.V / L
        x1 = np.clip(u / Ta, 0.0, 1.0)
        x3 = np.clip((D - u) / Ta, 0.0, 1.0)
        f = np.where(u < Ta, V * Ta * _ramp_integral(x1),
                     np.where(u <= D - Ta, V * (0.5 * Ta + (u - Ta)), 1.0 - V * Ta * _ramp_integral(x3)))
        return np.clip(f, 0.0, 1.0)

    def lists(self, t: float):
        """eta_d, eta_d_dot, eta_d_ddot at t (lists of six floats)."""
        f, f1, f2 = self.progress(t)
        if self.arc:
            cn, ce = self.c
            dR = self.R1 - self.R0
            r, r1, r2 = self.R0 + dR * f, dR * f1, dR * f2
            th, th1, th2 = self.th0 + self.sweep * f, self.sweep * f1, self.sweep * f2
            c, s = math.cos(th), math.sin(th)
            dz = self.p1[2] - self.p0[2]
            pos = [cn + r * c, ce + r * s, self.p0[2] + dz * f]
            vel = [r1 * c - r * s * th1, r1 * s + r * c * th1, dz * f1]
            acc = [r2 * c - 2.0 * r1 * s * th1 - r * c * th1 * th1 - r * s * th2,
                   r2 * s + 2.0 * r1 * c * th1 - r * s * th1 * th1 + r * c * th2, dz * f2]
            base, base1, base2 = th + self.sign * 0.5 * math.pi, th1, th2
        else:
            d = self.delta
            pos = [a + b * f for a, b in zip(self.p0, d)]
            vel = [b * f1 for b in d]
            acc = [b * f2 for b in d]
            base, base1, base2 = self.bearing, 0.0, 0.0
        # Heading blends: g0 turns off the start offset, g1 turns on the end offset.
        tau = (t - self.ts) / self.D if self.D > 0.0 else 1.0
        h = HEADING_SHARE
        g0, g01, g02 = smoothstep5(tau / h)
        g1, g11, g12 = smoothstep5((tau - (1.0 - h)) / h)
        k1, k2 = 1.0 / (h * self.D), 1.0 / (h * self.D) ** 2
        psi = base + (1.0 - g0) * self.d0 + g1 * self.d1
        dpsi = base1 - g01 * k1 * self.d0 + g11 * k1 * self.d1
        ddpsi = base2 - g02 * k2 * self.d0 + g12 * k2 * self.d1
        return pos + [0.0, 0.0, psi], vel + [0.0, 0.0, dpsi], acc + [0.0, 0.0, ddpsi]

    def __call__(self, t: float):
        return tuple(np.array(x) for x in self.lists(t))

    def distances(self) -> np.ndarray:
        """The reference's distance to the leg's end on the progress grid _GRID (tau)."""
        f = self.progress_grid()
        if self.arc:
            cn, ce = self.c
            r = self.R0 + (self.R1 - self.R0) * f
            th = self.th0 + self.sweep * f
            pts = np.stack([cn + r * np.cos(th), ce + r * np.sin(th),
                            self.p0[2] + (self.p1[2] - self.p0[2]) * f], axis=1)
        else:
            pts = np.array(self.p0) + np.outer(f, self.delta)
        return np.linalg.norm(pts - np.array(self.p1), axis=1)

    def path_point(self, x: float, y: float):
        """The reference's own point (missions fly without LOS guidance)."""
        return self.p1[0], self.p1[1], self.psi_end, 0.0


# ---------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class LegPlan:
    """The verdict of one plan (module docstring); times are mission time (s)."""

    leg: int
    t_plan: float
    ts: float
    D: float
    T: float
    T2: float
    settle_bound: float        # B (s after t_plan)
    feasible: bool
    guaranteed: bool
    reason: str
    detail: str
    window: tuple              # (earliest, latest or None), mission time
    predicted: float
    bound: float               # a_hi (0 when none)
    earliest: float            # earliest arrival it can guarantee (0 when none)
    r_plan: float
    band: float                # b, weighted
    premise: str = ""

    def envelope(self, t: float) -> float:
        return (self.r_plan + self.band) if t < self.t_plan + self.settle_bound else self.band

    def as_dict(self) -> dict:
        return {"leg": self.leg, "t_plan_s": self.t_plan, "start_s": self.ts, "duration_s": self.D,
                "T_s": self.T, "T2_s": self.T2, "settle_bound_s": self.settle_bound,
                "feasible": self.feasible, "guaranteed": self.guaranteed, "reason": self.reason,
                "detail": self.detail, "window_s": list(self.window),
                "predicted_arrival_s": self.predicted, "bound_s": self.bound,
                "earliest_guaranteed_s": self.earliest}


class Planner:
    """Plans of legs for one controller design (the check built once)."""

    def __init__(self, params, nominal, law):
        self.check = FastCheck.from_params(params, nominal)
        self.check.auto = True
        self.T_range, self.T2_max = self.check.T_range, self.check.T2_max
        self.law = law
        lam = params.vector("Lambda", 6)
        self.lam_pos = min(lam[:3])
        self.band0 = params["settling_band"]
        self.kappa = params["mission_envelope"]
        self.params = params

    def band_limited_T(self, r_acc: float) -> float:
        """The largest T whose practical band fits the acceptance radius: the band r_b solves
        r g(r) = c (bounds.surface_speed_inverse; c = boundary_layer sqrt 6), i.e.
        T = r^(1-a) exp(r^a) / (a c), and the leg needs mission_envelope x r_b / Lambda_xyz <
        r_acc. Inf without a boundary layer."""
        p = self.params
        if p["switching"] not in ("sat", "tanh"):
            return math.inf
        c = p["boundary_layer"] * math.sqrt(6.0)
        r = 0.95 * r_acc * self.lam_pos / self.kappa        # 5 % inside: the band must fit
        a = p["a"]
        return r ** (1.0 - a) * math.exp(r ** a) / (a * c) if r > 0.0 else 0.0

    def run_check(self, e0, edot0, path: LegPath, t_plan: float, deadline=None,
                  r_acc=None) -> dict:
        """The check along the leg's reference from t_plan. The T search stops where no T
        could give a guarantee: at the time left before the deadline (B >= T, and
        T2 / lambda <= B) and where the practical band outgrows the acceptance radius
        (band_limited_T); the search through long reaching phases is what a re-plan can
        least afford."""
        def traj(t, _p=path, _t0=t_plan):
            return _p(_t0 + t)
        chk = self.check
        lo, hi = self.T_range
        t2max = self.T2_max
        if r_acc is not None:
            hi = min(hi, max(lo, self.band_limited_T(r_acc)))
        if deadline is not None:
            room = deadline - t_plan
            hi = min(hi, max(lo, room))
            t2max = min(t2max, max(self.law.T2, room * max(chk.lambda_, 0.0)))
        chk.T_range, chk.T2_max = (lo, hi), t2max
        return chk.run(e0, edot0, self.law, traj)

    def _assess(self, e0, edot0, path: LegPath, t_plan: float, window: tuple, r_acc: float) -> tuple:
        """The check along ``path`` from t_plan and the approach to the leg's end it implies
        (module docstring: r_p, b, delta): (report, _Timing, B, b)."""
        rep = self.run_check(e0, edot0, path, t_plan, window[1], r_acc)
        B = float(rep["bound_s"]) if math.isfinite(rep["bound_s"]) else math.inf
        band = self.kappa * max(self.band0, float(rep.get("practical_band", 0.0)))
        r_p = float(np.linalg.norm(e0))
        timing = _Timing(path, r_acc, (r_p + band) / self.lam_pos, band / self.lam_pos, t_plan + B,
                         window[0])
        return rep, timing, B, band

    def plan(self, k: int, leg: Leg, r_acc: float, window: tuple, path: LegPath, t_plan: float,
             e0, edot0, retime: bool, speed: float) -> tuple:
        """(LegPlan, path) for leg ``k`` planned at ``t_plan`` from (e0, edot0); ``retime``:
        choose the timing D (the leg's start), else keep ``path``'s (a re-plan).

        The check follows the reference it is given over the reaching phase, so it must see
        the timing that is flown: at a leg's start the timing is searched with the check of
        the fastest timing the speed limit allows (D_v), and the verdict is the check of the
        chosen timing. (The check once saw the placeholder timing of the leg's start, D = 1 s:
        a 6 m leg in 1 s asked 985 N of a 51 N vehicle, and every leg on ArduSub SITL was
        refused as infeasible, then restored by the 1 s re-check of the timing flown.)"""
        E, Lt = window
        ts = path.ts
        r_p = float(np.linalg.norm(e0))
        search, earliest = [], None      # the timing search's verdict; its earliest arrival
        if retime:
            D_v = LegPath.min_duration(path.length, speed, path.ramp)
            path = path.retimed(ts, D_v)
            rep, timing, B, band = self._assess(e0, edot0, path, t_plan, window, r_acc)

            def a_hi(D):
                return max(t_plan + B, timing.last_entry(D))

            D_early = _smallest(timing.early_ok, D_v)
            if Lt is None or math.isinf(D_early):
                D_late = math.inf if Lt is None else -math.inf
            elif a_hi(D_early) > Lt:
                D_late = -math.inf
            else:
                D_late = _largest(lambda D: a_hi(D) <= Lt, D_early)
            if math.isinf(D_early):
                search.append(("early", "no timing keeps the vehicle out of the acceptance radius "
                                        f"before the window opens ({E:g} s)"))
                D = D_v
            elif D_early > D_late:
                D = D_early
                search.append(("late", f"the earliest arrival it can guarantee, {a_hi(D_early):.1f} s, "
                                       f"is after the window closes ({Lt:g} s)"))
            elif Lt is None:
                D = D_early
            else:
                target = 0.5 * (max(E, ts) + Lt)
                D = D_early if timing.first_entry(D_early) >= target else _largest(
                    lambda D: timing.first_entry(D) <= target, D_early, D_late)
            earliest = a_hi(D_early) if math.isfinite(D_early) and math.isfinite(B) else 0.0
            if D != D_v:
                # the verdict is the check of the timing flown
                path = path.retimed(ts, D)
                rep, timing, B, band = self._assess(e0, edot0, path, t_plan, window, r_acc)
        else:
            rep, timing, B, band = self._assess(e0, edot0, path, t_plan, window, r_acc)
        D = path.D
        settle_at = t_plan + B
        T, T2 = float(rep["T_s"]), float(rep["T2_s"])
        d_after = timing.da

        def a_hi_final(D):
            return max(settle_at, timing.last_entry(D))

        reasons = []
        if not rep["feasible"]:
            reasons.append(("infeasible", "; ".join(rep["reasons"]) or "refused"))
        if r_acc <= d_after:
            reasons.append(("radius", f"acceptance radius {r_acc:g} m within the tracking band "
                                      f"{d_after:.3g} m"))
        reasons += search
        if not search:
            if not timing.early_ok(D):
                reasons.append(("early", "settling is no longer guaranteed before the reference "
                                         "comes within reach of the end ahead of the window"))
            if Lt is not None and a_hi_final(D) > Lt:
                reasons.append(("late", f"the earliest arrival it can guarantee from here, "
                                        f"{a_hi_final(D):.1f} s, is after the window closes ({Lt:g} s)"))
        if earliest is None:
            earliest = a_hi_final(D) if math.isfinite(B) else 0.0
        bound = a_hi_final(D) if math.isfinite(B) else 0.0
        guaranteed = not reasons
        reason, detail = ("ok", "") if guaranteed else reasons[0]
        plan = LegPlan(k, t_plan, ts, D, T, T2, B, bool(rep["feasible"]), guaranteed, reason,
                       detail, (E, Lt), timing.first_entry(D, r_acc), bound, earliest, r_p, band)
        return plan, path


class _Timing:
    """The reference's approach to the leg's end as a function of the timing D (grid in tau;
    the grid's spacing in distance is added to every margin, so that a grid point standing
    for its neighbourhood errs on the safe side)."""

    def __init__(self, path: LegPath, r_acc, d_before, d_after, settle_at, earliest):
        self.path, self.r, self.db, self.da = path, r_acc, d_before, d_after
        self.settle_at, self.E = settle_at, earliest
        self._cache = {}

    def _grid(self, D):
        got = self._cache.get(D)
        if got is None:
            p = self.path.retimed(self.path.ts, D)
            dist = p.distances()
            slack = (p.V * D / (len(_GRID) - 1)) if p.V > 0.0 else 0.0
            got = self._cache[D] = (self.path.ts + _GRID * D, dist, slack)
        return got

    def last_entry(self, D) -> float:
        """The time after which the reference stays within r_acc - delta_after of the end."""
        t, dist, slack = self._grid(D)
        outside = np.nonzero(dist > self.r - self.da - slack)[0]
        if len(outside) == 0:
            return float(t[0])
        i = outside[-1] + 1
        return float(t[i]) if i < len(t) else float(t[-1])

    def first_entry(self, D, radius=None) -> float:
        """The first time the reference is within ``radius`` (default r_acc) of the end."""
        t, dist, _ = self._grid(D)
        idx = np.nonzero(dist <= (self.r if radius is None else radius))[0]
        return float(t[idx[0]]) if len(idx) else float(t[-1])

    def early_ok(self, D) -> bool:
        """No instant before the window opens at which the vehicle, within its envelope of
        the reference, could be inside the acceptance radius."""
        t, dist, slack = self._grid(D)
        if self.E <= t[0]:
            return True
        delta = np.where(t < self.settle_at, self.db, self.da)
        return not bool(((t < self.E) & (dist <= self.r + delta + slack)).any())


def _smallest(ok, lo: float, rel: float = 1e-3) -> float:
    """The smallest D >= lo with ok(D) (ok monotone: false then true); inf if none < lo 2^30."""
    if ok(lo):
        return lo
    hi = lo
    for _ in range(30):
        lo, hi = hi, hi * 2.0
        if ok(hi):
            break
    else:
        return math.inf
    while hi - lo > rel * hi:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return hi


def _largest(ok, lo: float, hi: float = math.inf, rel: float = 1e-3) -> float:
    """The largest D in [lo, hi] with ok(D) (ok monotone: true then false; ok(lo) holds)."""
    if math.isinf(hi):
        hi = lo
        for _ in range(30):
            hi *= 2.0
            if not ok(hi):
                break
        else:
            return hi
    elif ok(hi):
        return hi
    while hi - lo > rel * hi:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


# ---------------------------------------------------------------------------- supervisor
class MissionSupervisor:
    """The mission as the controller flies it: legs in order, plans, monitor, outputs."""

    def __init__(self, mission: Mission, ctl):
        self.mission = mission
        self.ctl = ctl
        p = ctl.params
        self.planner = Planner(p, ctl.nominal, ctl.law)
        self.ramp = p["mission_ramp"]
        self.residual_limit = p["mission_residual"]
        self.residual_hold = p["mission_residual_hold"]
        self.recheck = p["mission_recheck"]
        self.residual_tau = p["mission_residual_tau"]
        self.records = []          # per leg: dict for mission.json (as flown)
        self._msgs = []
        self.reset()

    @classmethod
    def from_params(cls, p, ctl) -> "MissionSupervisor":
        return cls(Mission.from_params(p), ctl)

    def reset(self) -> None:
        self.k = 0                 # 0-based leg index (started legs: k < len)
        self.started = False
        self.done = False
        self.path = None
        self.plan = None
        self.first_plan = None
        self.arrival = None
        self.leg_end = None
        self.replans = 0
        self.lost_at = None
        self.over_since = None
        self.premise = False
        self.preview = []
        self.records = []
        self.residual = 0.0
        self.cause, self.next_check = "ok", 0.0
        self._prev, self._dist = None, None

    # ------------------------------------------------------------------ state
    def snapshot(self) -> tuple:
        return (dict(self.__dict__), len(self._msgs), [dict(r) for r in self.records])

    def restore(self, snap) -> None:
        d, n, records = snap
        msgs = self._msgs
        self.__dict__.update(d)
        self._msgs = msgs
        del self._msgs[n:]
        self.records = records

    def get_state(self) -> dict:
        """The mission's progress, JSON-safe (the FMU state carries it, tracking.get_state)."""
        def path(p):
            return None if p is None else {"k": self.mission.legs.index(p.leg), "p0": list(p.p0),
                                           "psi0": p.psi0, "ts": p.ts, "D": p.D, "ramp": p.ramp}

        def plan(x):
            return None if x is None else {**x.__dict__, "window": list(x.window)}
        return {"k": self.k, "started": self.started, "done": self.done, "path": path(self.path),
                "plan": plan(self.plan), "first_plan": plan(self.first_plan),
                "preview": [plan(x) for x in self.preview], "arrival": self.arrival,
                "leg_end": self.leg_end, "replans": self.replans, "lost_at": self.lost_at,
                "over_since": self.over_since, "premise": self.premise, "residual": self.residual,
                "cause": self.cause, "next_check": self.next_check,
                "prev": None if self._prev is None else [self._prev[0], list(self._prev[1]),
                                                         self._prev[2]],
                "dist": self._dist, "records": [dict(r) for r in self.records]}

    def set_state(self, st: dict) -> None:
        def path(d):
            if d is None:
                return None
            return LegPath(self.mission.legs[d["k"]], d["p0"], d["psi0"], d["ts"], d["D"], d["ramp"])

        def plan(d):
            return None if d is None else LegPlan(**{**d, "window": tuple(d["window"])})
        self.k, self.started, self.done = int(st["k"]), bool(st["started"]), bool(st["done"])
        self.path, self.plan, self.first_plan = path(st["path"]), plan(st["plan"]), plan(st["first_plan"])
        self.preview = [plan(x) for x in st["preview"]]
        self.arrival, self.leg_end, self.replans = st["arrival"], st["leg_end"], int(st["replans"])
        self.lost_at, self.over_since, self.premise = st["lost_at"], st["over_since"], bool(st["premise"])
        self.residual, self.cause, self.next_check = st["residual"], st["cause"], st["next_check"]
        prev = st["prev"]
        self._prev = None if prev is None else (prev[0], list(prev[1]), prev[2])
        self._dist = st["dist"]
        self.records = [dict(r) for r in st["records"]]

    def take_messages(self) -> list:
        out, self._msgs[:] = list(self._msgs), []
        return out

    def log(self, t: float, text: str) -> None:
        self._msgs.append(f"t = {t:.2f} s: mission {self.mission.name!r}: {text}")

    # ------------------------------------------------------------------ legs
    def _window(self, k: int, leg_start: float) -> tuple:
        leg = self.mission.legs[k]
        E, Lt = leg.window
        off = leg_start if leg.window_ref == "previous" else 0.0
        return (E + off, None if Lt is None else Lt + off)

    def _start_pose(self, k: int, eta, prev_path):
        leg = self.mission.legs[k]
        m = self.mission
        if leg.type == "waypoint" or (k == 0 and m.start is None):
            p0 = (float(eta[0]), float(eta[1]), float(eta[2]))
        elif k == 0:
            p0 = m.start.position
        else:
            p0 = m.legs[k - 1].position
        if prev_path is not None:
            psi0 = prev_path.psi_end
        elif k == 0 and m.start is not None and leg.type != "waypoint":
            psi0 = math.radians(m.start.heading_deg)
        else:
            psi0 = float(eta[5])
        return p0, psi0

    def _errors(self, eta, nu, path, t):
        ctl = self.ctl
        eta_d, deta_d, _ = path(t)
        eta, nu = ctl._law_state(list(eta), list(nu))
        e, ed = ctl.errors(eta, nu, eta_d, deta_d)
        if ctl._emask is not None:
            e, ed = e * ctl._emask, ed * ctl._emask
        return e, ed

    def _geometry_ok(self, k: int, p0) -> str:
        leg = self.mission.legs[k]
        if leg.type != "arc":
            return ""
        cn, ce = leg.arc.center
        r0 = math.hypot(p0[0] - cn, p0[1] - ce)
        r1 = math.hypot(leg.position[0] - cn, leg.position[1] - ce)
        if abs(r0 - r1) > max(0.5, 0.01 * max(r0, r1)):
            return (f"the arc starts {r0:.3g} m from its centre and ends {r1:.3g} m from it: not one "
                    "circle (flown as a spiral)")
        return ""

    def _begin_leg(self, k: int, t: float, eta, nu) -> None:
        m = self.mission
        leg = m.legs[k]
        prev = self.path
        p0, psi0 = self._start_pose(k, eta, prev)
        path = LegPath(leg, p0, psi0, t, 1.0, self.ramp)
        window = self._window(k, t)
        e, ed = self._errors(eta, nu, path, t)
        plan, path = self.planner.plan(k + 1, leg, leg.radius(m), window, path, t, e, ed, True,
                                       leg.speed_limit)
        geo = self._geometry_ok(k, p0)
        if geo:
            plan = replace(plan, guaranteed=False, reason="geometry", detail=geo)
        self.k, self.path, self.plan, self.first_plan = k, path, plan, plan
        self.arrival, self.leg_end, self.replans, self.lost_at = None, None, 0, None
        # The premise is about the plant, not the leg: a residual already over the declared
        # bound refuses the guarantee from the start (and a re-check restores it once back).
        if self.premise and plan.guaranteed:
            plan = replace(plan, guaranteed=False, reason="premise",
                           detail=f"observed residual {self.residual:.4g} N > declared "
                                  f"{self.residual_limit:.4g} N")
            self.plan = self.first_plan = plan
        self.cause, self.next_check = ("ok" if plan.guaranteed else plan.reason), t + self.recheck
        self._use_plan(plan)
        self.records.append({"leg": k + 1, "type": leg.type, "start_s": t,
                             "guaranteed": plan.guaranteed, "window_s": list(window),
                             "predicted_arrival_s": plan.predicted, "bound_s": plan.bound,
                             "earliest_guaranteed_s": plan.earliest, "settle_bound_s": plan.settle_bound,
                             "T_s": plan.T, "T2_s": plan.T2, "duration_s": plan.D,
                             "reason": plan.reason, "detail": plan.detail, "arrival_s": None,
                             "replans": 0, "lost_at_s": None, "in_window": None,
                             "guaranteed_at_arrival": None, "missed": False,
                             "premise_exceeded_at_s": None})
        if plan.guaranteed:
            self.log(t, f"leg {k + 1} ({leg.type}): guaranteed, predicted arrival "
                        f"{plan.predicted:.1f} s, bound {plan.bound:.1f} s, window "
                        f"[{window[0]:.1f}, {_fmt(window[1])}] s (T = {plan.T:.3g} s, T2 = "
                        f"{plan.T2:.3g} s, settling bound {plan.settle_bound:.1f} s)")
        else:
            self.log(t, f"leg {k + 1} ({leg.type}): NOT guaranteed ({plan.reason}: {plan.detail}); "
                        f"earliest guaranteed arrival {_fmt(plan.earliest or None)} s, window "
                        f"[{window[0]:.1f}, {_fmt(window[1])}] s")

    def _use_plan(self, plan: LegPlan) -> None:
        ctl = self.ctl
        if (plan.T, plan.T2) != (ctl.law.T, ctl.law.T2):
            # From the design's law (the planner's): T and T2 are chosen afresh each time.
            ctl.law = self.planner.law.with_T(plan.T, plan.T2)
        ctl.out["T_used"], ctl.out["T2_used"] = ctl.law.T, ctl.law.T2
        ctl.out["bound_s"] = plan.settle_bound if math.isfinite(plan.settle_bound) else 0.0
        ctl.out["bound_guaranteed"] = 1.0 if plan.feasible else 0.0

    def _preview(self, t: float, eta, nu) -> None:
        """The whole mission checked before the vehicle moves: each leg's verdict, the legs
        after the first planned from rest on the previous end at its predicted end time."""
        m = self.mission
        prev, ts = None, t
        verdicts = []
        for k, leg in enumerate(m.legs):
            if k == 0:
                p0, psi0 = self._start_pose(0, eta, None)
            else:
                p0, psi0 = m.legs[k - 1].position, prev.psi_end
            path = LegPath(leg, p0, psi0, ts, 1.0, self.ramp)
            window = self._window(k, ts)
            if k == 0:
                e, ed = self._errors(eta, nu, path, ts)
            else:
                e, ed = np.zeros(6), np.zeros(6)
            plan, path = self.planner.plan(k + 1, leg, leg.radius(m), window, path, ts, e, ed, True,
                                           leg.speed_limit)
            geo = self._geometry_ok(k, p0)
            if geo:
                plan = replace(plan, guaranteed=False, reason="geometry", detail=geo)
            verdicts.append(plan)
            self.log(t, f"check: leg {k + 1}: " + (
                f"guaranteed, arrival by {plan.bound:.1f} s in [{window[0]:.1f}, {_fmt(window[1])}]"
                if plan.guaranteed else f"not guaranteed ({plan.reason}: {plan.detail})"))
            prev = path
            ts = ts + path.D + leg.hold_s
        self.preview = verdicts

    # ------------------------------------------------------------------ per step
    def reference(self, t: float, eta, nu):
        """eta_d and derivatives at t (lists); starts, ends and switches legs."""
        if not self.started:
            self.started = True
            self._preview(t, eta, nu)
            self._begin_leg(0, t, eta, nu)
        elif not self.done and self.leg_end is not None and t >= self.leg_end - 1e-9:
            if self.k + 1 < len(self.mission.legs):
                self._begin_leg(self.k + 1, t, eta, nu)
            else:
                self.done = True
                self.log(t, "mission complete")
        return self.path.lists(t)

    def monitor(self, t: float, eta, nu, e_norm: float, disturbance, tau=None) -> None:
        """Arrival, envelope and premise checks after the law's step at t (``tau``: the wrench
        applied over the coming step); the outputs."""
        leg = self.mission.legs[self.k]
        rec = self.records[-1]
        if self.residual_limit > 0.0:
            if disturbance is None:
                disturbance = self._model_residual(t, eta, nu, tau)
            self._premise(t, disturbance, rec)
        plan = self.plan
        if self.arrival is None and not self.done:
            d = math.dist((float(eta[0]), float(eta[1]), float(eta[2])), leg.position)
            E, Lt = plan.window
            if d <= leg.radius(self.mission):
                self.arrival = t
                ok = t >= E - 1e-9 and (Lt is None or t <= Lt + 1e-9)
                rec["arrival_s"], rec["in_window"] = t, ok
                rec["guaranteed_at_arrival"] = plan.guaranteed
                rec["missed"] = plan.guaranteed and not ok
                self.leg_end = max(t, self.path.ts + self.path.D) + leg.hold_s
                self.log(t, f"leg {self.k + 1}: arrived at {t:.2f} s, "
                            + ("in" if ok else "OUTSIDE") + f" its window [{E:.1f}, {_fmt(Lt)}] s"
                            + (" (guaranteed)" if plan.guaranteed else ""))
            elif plan.guaranteed:
                if Lt is not None and t > Lt + 1e-9:
                    rec["missed"] = True
                    self._lose(t, "lost", "the window closed before arrival: a guaranteed leg missed")
                elif e_norm > plan.envelope(t):
                    self._replan(t, eta, nu, e_norm)
            elif (self.recheck > 0.0 and t >= self.next_check and not self.premise
                  and self.cause in RECHECKABLE and (Lt is None or t < Lt)):
                self._recheck(t, eta, nu)
        self._publish()

    def _model_residual(self, t, eta, nu, tau):
        """The lumped disturbance seen from outside the law: d = tau - (M nu_dot + C nu + D nu +
        g) of the nominal model, with the wrench applied over the last step and nu_dot its
        finite difference, low-passed over mission_residual_tau. (The network's estimate is
        not used: it learns from s, which the sliding mode holds near 0, and under-reads a
        steady disturbance by orders of magnitude: measured 1 N against about 1 kN of current
        force at 0.8 m/s.)"""
        prev = self._prev
        nu = [float(x) for x in nu]
        self._prev = (t, nu, None if tau is None else list(tau))
        if prev is None or prev[2] is None or t <= prev[0]:
            return self._dist
        dt = t - prev[0]
        nom = self.ctl.nominal
        acc = [(a - b) / dt for a, b in zip(nu, prev[1])]
        m = nom.M_times(acc)
        b = nom.bias(np.asarray(eta, dtype=float), np.asarray(nu)).tolist()
        raw = [f - x - y for f, x, y in zip(prev[2], m, b)]
        alpha = min(1.0, dt / self.residual_tau) if self.residual_tau > 0.0 else 1.0
        d = self._dist
        self._dist = raw if d is None else [a + alpha * (r - a) for a, r in zip(d, raw)]
        return self._dist

    def _premise(self, t, disturbance, rec) -> None:
        """The observed lumped disturbance against the declared bound (module docstring)."""
        if self.residual_limit <= 0.0 or disturbance is None:
            return
        r = math.hypot(float(disturbance[0]), float(disturbance[1]), float(disturbance[2]))
        self.residual = r
        if r > self.residual_limit:
            if self.over_since is None:
                self.over_since = t
            if not self.premise and t - self.over_since >= self.residual_hold:
                self.premise = True
                if rec.get("premise_exceeded_at_s") is None:
                    rec["premise_exceeded_at_s"] = t
                self.log(t, f"leg {self.k + 1}: observed residual {r:.4g} N exceeds the declared "
                            f"{self.residual_limit:.4g} N: the premise of the guarantee is false")
                if self.plan.guaranteed and self.arrival is None:
                    self._lose(t, "premise", f"observed residual {r:.4g} N > declared "
                                             f"{self.residual_limit:.4g} N", cause="premise")
        else:
            self.over_since = None
            if self.premise:
                self.premise = False
                self.log(t, f"leg {self.k + 1}: observed residual {r:.4g} N back within the declared "
                            f"{self.residual_limit:.4g} N")

    def _replan(self, t, eta, nu, e_norm) -> None:
        """The error left the envelope: the check from here, a new T, the guarantee kept or lost."""
        k = self.k
        leg = self.mission.legs[k]
        old = self.plan
        e, ed = self._errors(eta, nu, self.path, t)
        plan, _ = self.planner.plan(k + 1, leg, leg.radius(self.mission), old.window, self.path, t,
                                    e, ed, False, leg.speed_limit)
        self.replans += 1
        rec = self.records[-1]
        rec["replans"] = self.replans
        self._use_plan(plan)
        self.plan = plan
        if plan.guaranteed:
            rec["bound_s"] = plan.bound
            self.log(t, f"leg {k + 1}: error {e_norm:.3g} left the envelope {old.envelope(t):.3g}: "
                        f"re-planned T = {plan.T:.3g} s, still guaranteed, bound {plan.bound:.1f} s")
        else:
            self._lose(t, "lost", f"error {e_norm:.3g} left the envelope {old.envelope(t):.3g}; "
                                  f"{plan.reason}: {plan.detail}", cause=plan.reason)

    def _recheck(self, t, eta, nu) -> None:
        """A leg without a guarantee (the check refused the state): the check again from here;
        the guarantee restored if it passes now (sound: the bound holds from any state the
        check accepts)."""
        k = self.k
        leg = self.mission.legs[k]
        e, ed = self._errors(eta, nu, self.path, t)
        plan, _ = self.planner.plan(k + 1, leg, leg.radius(self.mission), self.plan.window, self.path,
                                    t, e, ed, False, leg.speed_limit)
        rec = self.records[-1]
        rec["rechecks"] = rec.get("rechecks", 0) + 1
        self.next_check = t + self.recheck
        if plan.guaranteed:
            self._use_plan(plan)
            self.plan = plan
            rec["restored_at_s"] = rec.get("restored_at_s", []) + [t]   # a new list: undo-safe
            rec["bound_s"] = plan.bound
            self.cause = "ok"
            self.log(t, f"leg {k + 1}: guarantee restored (T = {plan.T:.3g} s, bound "
                        f"{plan.bound:.1f} s)")
        elif plan.reason not in RECHECKABLE:
            self.cause = plan.reason     # e.g. now too late: no later check can help

    def _lose(self, t, reason, detail, cause="") -> None:
        self.plan = replace(self.plan, guaranteed=False, reason=reason, detail=detail)
        self.cause = cause or reason
        self.next_check = t + self.recheck
        rec = self.records[-1]
        if rec.get("lost_at_s") is None:
            self.lost_at = t
            rec["lost_at_s"] = t
            rec["lost_reason"] = reason
            rec["lost_detail"] = detail
        rec["withdrawn"] = rec.get("withdrawn", 0) + 1
        self.log(t, f"leg {self.k + 1}: deadline LOST ({reason}: {detail}); earliest guaranteed "
                    f"arrival {_fmt(self.plan.earliest or None)} s")

    def _publish(self) -> None:
        plan = self.plan
        out = self.ctl.out
        out["mission_leg"] = float(self.k + 1)
        out["mission_done"] = 1.0 if self.done else 0.0
        out["mission_guaranteed_legs"] = float(sum(1 for p in self.preview if p.guaranteed))
        out["leg_guaranteed"] = 1.0 if plan.guaranteed else 0.0
        out["leg_predicted_s"] = plan.predicted
        out["leg_bound_s"] = plan.bound
        out["leg_earliest_s"] = plan.earliest
        out["leg_window_open_s"] = plan.window[0]
        out["leg_window_close_s"] = plan.window[1] if plan.window[1] is not None else 0.0
        out["leg_arrival_s"] = self.arrival if self.arrival is not None else 0.0
        out["leg_replans"] = float(self.replans)
        out["leg_reason"] = float(REASON_CODES[plan.reason])
        out["residual_obs"] = self.residual
        out["premise_exceeded"] = 1.0 if self.premise else 0.0

    def initial_outputs(self) -> dict:
        return {key: 0.0 for key, *_ in MISSION_OUTPUTS}


def _fmt(x) -> str:
    return "none" if x is None else f"{x:.1f}"


