"""Reference trajectories eta_d(t) with analytic first and second derivatives (DESIGN §8).

Every trajectory returns ``(eta_d, eta_d_dot, eta_d_ddot)`` as numpy 6-vectors in NED
(x y z phi theta psi); ``lists(t)`` returns the same numbers as lists of floats (the
controller step's form, issue 20). Heading is tangent to the horizontal path and is *not* wrapped
(it winds up past 2 pi on a circle); tracking errors wrap it (DESIGN §3).

The paper scenario's path (the paper does not give one; fixed here and documented in
docs/controller.md): a horizontal circle of radius 50 m flown clockwise (seen from
above) at 1.5 m/s, starting at the origin heading north, with a smooth 10 m descent
over the first 60 s (quintic smoothstep, so the depth reference is C2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import Param


def smoothstep5(tau: float):
    """S(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 on [0, 1] and its first two derivatives."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    return (t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
            30.0 * t2 * (1.0 - tau) ** 2,
            60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau))


@dataclass(frozen=True)
class DepthProfile:
    """z_d(t) = z0 + dz S(t / T): a C2 depth change of ``dz`` metres over ``T`` seconds."""

    z0: float = 0.0
    dz: float = 0.0
    T: float = 60.0

    def __post_init__(self):
        # Per-call constants, computed once with the same expressions (the controller step's
        # hot path, issue 20): T^2, and the whole result before and after the change, where
        # S and its derivatives are the constants smoothstep5 returns there.
        flat = self.dz == 0.0 or self.T <= 0.0
        object.__setattr__(self, "_flat", flat)
        if not flat:
            T2 = self.T ** 2
            object.__setattr__(self, "_T2", T2)
            object.__setattr__(self, "_before", self._at(0.0, 0.0, 0.0))
            object.__setattr__(self, "_after", self._at(1.0, 0.0, 0.0))

    def _at(self, s, ds, dds):
        return self.z0 + self.dz * s, self.dz * ds / self.T, self.dz * dds / self._T2

    def __call__(self, t: float):
        if self._flat:
            return self.z0, 0.0, 0.0
        tau = t / self.T
        if tau <= 0.0:
            return self._before
        if tau >= 1.0:
            return self._after
        # smoothstep5 on (0, 1), written out
        t2 = tau * tau
        dz, T = self.dz, self.T
        return (self.z0 + dz * (t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)),
                dz * (30.0 * t2 * (1.0 - tau) ** 2) / T,
                dz * (60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)) / self._T2)


@dataclass(frozen=True)
class CircleTrajectory:
    """Horizontal circle at constant speed; radius > 0 turns right (clockwise from above)."""

    x0: float = 0.0
    y0: float = 0.0
    heading0: float = 0.0
    radius: float = 50.0
    speed: float = 1.5
    depth: DepthProfile = DepthProfile()

    def __call__(self, t: float):
        return tuple(map(np.array, self.lists(t)))

    def __post_init__(self):
        # sin and cos of the start heading and the turn rate V / R, once (the same values
        # each call would compute).
        object.__setattr__(self, "_sc0", (math.sin(self.heading0), math.cos(self.heading0)))
        object.__setattr__(self, "_w", self.speed / self.radius if self.radius != 0.0 else None)

    def lists(self, t: float):
        """:meth:`__call__` as three lists of floats (the same arithmetic)."""
        V, R, w = self.speed, self.radius, self._w
        if w is None:                   # radius 0: the division raises, as it always did
            w = V / R
        psi = self.heading0 + w * t
        s0, c0 = self._sc0
        s, c = math.sin(psi), math.cos(psi)
        z, zd, zdd = self.depth(t)
        return ([self.x0 + R * (s - s0), self.y0 - R * (c - c0), z, 0.0, 0.0, psi],
                [V * c, V * s, zd, 0.0, 0.0, w], [-V * w * s, V * w * c, zdd, 0.0, 0.0, 0.0])

    def path_point(self, x: float, y: float):
        """Closest point of the circle to (x, y), the path's heading there and its signed
        curvature (1/R, > 0 turning right): (px, py, heading, curvature)."""
        R = self.radius
        # Centre: to the right of the start heading for R > 0.
        cx = self.x0 - R * math.sin(self.heading0)
        cy = self.y0 + R * math.cos(self.heading0)
        dx, dy = x - cx, y - cy
        d = math.hypot(dx, dy)
        if d < 1e-9:                       # at the centre every point is closest: take the start
            dx, dy, d = self.x0 - cx, self.y0 - cy, abs(R)
        ax, ay = dx / d, dy / d           # outward radial unit vector
        # Travel direction: clockwise seen from above (R > 0) is (-ay, ax) in (north, east).
        heading = math.atan2(ax, -ay) if R > 0 else math.atan2(-ax, ay)
        return cx + abs(R) * ax, cy + abs(R) * ay, heading, 1.0 / R


@dataclass(frozen=True)
class LineTrajectory:
    """Straight leg at constant speed and heading."""

    x0: float = 0.0
    y0: float = 0.0
    heading0: float = 0.0
    speed: float = 1.5
    depth: DepthProfile = DepthProfile()

    def __call__(self, t: float):
        return tuple(map(np.array, self.lists(t)))

    def lists(self, t: float):
        """:meth:`__call__` as three lists of floats (the same arithmetic)."""
        c, s = math.cos(self.heading0), math.sin(self.heading0)
        z, zd, zdd = self.depth(t)
        return ([self.x0 + self.speed * c * t, self.y0 + self.speed * s * t, z,
                 0.0, 0.0, self.heading0], [self.speed * c, self.speed * s, zd, 0.0, 0.0, 0.0],
                [0.0, 0.0, zdd, 0.0, 0.0, 0.0])

    def path_point(self, x: float, y: float):
        """Closest point of the line to (x, y), its heading, curvature 0."""
        c, s = math.cos(self.heading0), math.sin(self.heading0)
        along = (x - self.x0) * c + (y - self.y0) * s
        return self.x0 + along * c, self.y0 + along * s, self.heading0, 0.0


@dataclass(frozen=True)
class StationTrajectory:
    """Hold a fixed pose (dynamic positioning), optionally with a depth change."""

    x0: float = 0.0
    y0: float = 0.0
    heading0: float = 0.0
    depth: DepthProfile = DepthProfile()

    def __call__(self, t: float):
        return tuple(map(np.array, self.lists(t)))

    def lists(self, t: float):
        """:meth:`__call__` as three lists of floats."""
        z, zd, zdd = self.depth(t)
        return ([self.x0, self.y0, z, 0.0, 0.0, self.heading0], [0.0, 0.0, zd, 0.0, 0.0, 0.0],
                [0.0, 0.0, zdd, 0.0, 0.0, 0.0])

    def path_point(self, x: float, y: float):
        """The station itself, its heading, curvature 0."""
        return self.x0, self.y0, self.heading0, 0.0


@dataclass(frozen=True)
class LawnmowerTrajectory:
    """A lawn-mower survey at constant speed: ``legs`` straight legs of ``leg`` metres,
    ``spacing`` apart, joined by half circles of radius spacing / 2, the first turn to the
    right (the legs stack to the right of the start heading). Parameterized by arc length
    s = speed t; past the end the last leg continues straight. The heading is continuous
    (it alternates between heading0 and heading0 + pi, not wrapped)."""

    x0: float = 0.0
    y0: float = 0.0
    heading0: float = 0.0
    speed: float = 1.5
    leg: float = 100.0
    spacing: float = 20.0
    legs: int = 4
    depth: DepthProfile = DepthProfile()

    def __post_init__(self):
        if not (self.leg > 0.0 and self.spacing > 0.0 and self.legs >= 1):
            raise ValueError("a lawn-mower needs traj_leg_length > 0, traj_spacing > 0, traj_legs >= 1")
        segs, s0 = [], 0.0
        x, y, psi, R = self.x0, self.y0, self.heading0, 0.5 * self.spacing
        for k in range(int(self.legs)):
            segs.append(("line", s0, self.leg, (x, y, psi)))
            x, y, s0 = x + self.leg * math.cos(psi), y + self.leg * math.sin(psi), s0 + self.leg
            if k == int(self.legs) - 1:
                break
            sigma = 1.0 if k % 2 == 0 else -1.0         # right, left, right, ...
            cx, cy = x - sigma * R * math.sin(psi), y + sigma * R * math.cos(psi)
            segs.append(("arc", s0, math.pi * R, (cx, cy, psi, sigma, R)))
            s0 += math.pi * R
            psi += sigma * math.pi
            x, y = cx + sigma * R * math.sin(psi), cy - sigma * R * math.cos(psi)
        object.__setattr__(self, "_segs", tuple(segs))
        object.__setattr__(self, "length", s0)

    def __call__(self, t: float):
        return tuple(map(np.array, self.lists(t)))

    def _at(self, seg, ds: float):
        """(x, y, heading, curvature) at ``ds`` metres into segment ``seg``."""
        kind, _, _, q = seg
        if kind == "line":
            x, y, psi = q
            return x + ds * math.cos(psi), y + ds * math.sin(psi), psi, 0.0
        cx, cy, psi0, sigma, R = q
        psi = psi0 + sigma * ds / R
        return cx + sigma * R * math.sin(psi), cy - sigma * R * math.cos(psi), psi, sigma / R

    def lists(self, t: float):
        """(eta_d, eta_d_dot, eta_d_ddot) at time t, as lists of floats."""
        V = self.speed
        s = V * t
        seg = self._segs[-1]
        for cand in self._segs:
            if s < cand[1] + cand[2]:
                seg = cand
                break
        x, y, psi, kappa = self._at(seg, s - seg[1])
        c, sn = math.cos(psi), math.sin(psi)
        z, zd, zdd = self.depth(t)
        w = V * kappa
        return ([x, y, z, 0.0, 0.0, psi], [V * c, V * sn, zd, 0.0, 0.0, w],
                [-V * w * sn, V * w * c, zdd, 0.0, 0.0, 0.0])

    def path_point(self, x: float, y: float):
        """Closest point of the survey path to (x, y), the path's heading there and its signed
        curvature (> 0 turning right): (px, py, heading, curvature). The first leg extends
        backwards and the last one forwards without end."""
        best, best_d = None, math.inf
        last = len(self._segs) - 1
        for i, seg in enumerate(self._segs):
            kind, _, length, q = seg
            if kind == "line":
                x0, y0, psi = q
                a = (x - x0) * math.cos(psi) + (y - y0) * math.sin(psi)
                lo = -math.inf if i == 0 else 0.0
                hi = math.inf if i == last else length
                ds = min(max(a, lo), hi)
            else:
                cx, cy, psi0, sigma, R = q
                # the heading whose radial sigma (sin psi, -cos psi) points at (x, y), as the
                # swept angle (-pi, pi], clamped to the half circle at its nearer end
                psi = math.atan2(sigma * (x - cx), -sigma * (y - cy))
                ang = math.remainder(sigma * (psi - psi0), 2.0 * math.pi)
                if ang < 0.0:
                    ang = 0.0 if ang > -0.5 * math.pi else math.pi
                ds = ang * R
            px, py, heading, kappa = self._at(seg, ds)
            d = math.hypot(x - px, y - py)
            if d < best_d:
                best, best_d = (px, py, heading, kappa), d
        return best


TRAJECTORY_TYPES = ("circle", "line", "station", "lawnmower")


def make_trajectory(kind: str, *, x0=0.0, y0=0.0, z0=0.0, heading0=0.0, speed=1.5,
                    radius=50.0, depth_change=0.0, depth_time=60.0, leg_length=100.0, spacing=20.0,
                    legs=4):
    """Build a trajectory from the controller's ``traj_*`` parameters."""
    depth = DepthProfile(z0, depth_change, depth_time)
    if kind == "circle":
        if radius == 0.0:
            raise ValueError("traj_radius must be non-zero for a circle")
        return CircleTrajectory(x0, y0, heading0, radius, speed, depth)
    if kind == "line":
        return LineTrajectory(x0, y0, heading0, speed, depth)
    if kind == "station":
        return StationTrajectory(x0, y0, heading0, depth)
    if kind == "lawnmower":
        return LawnmowerTrajectory(x0, y0, heading0, speed, leg_length, spacing, int(legs), depth)
    raise ValueError(f"traj_type must be one of {', '.join(TRAJECTORY_TYPES)}, got {kind!r}")


TRAJECTORY_PARAMETERS = [
    Param("traj_type", "circle", "", "Reference trajectory", kind="string", choices=TRAJECTORY_TYPES),
    Param("traj_x0", 0.0, "m", "Reference start, north"),
    Param("traj_y0", 0.0, "m", "Reference start, east"),
    Param("traj_z0", 0.0, "m", "Reference start depth"),
    Param("traj_heading0", 0.0, "rad", "Reference start heading"),
    Param("traj_speed", 1.5, "m/s", "Reference speed along the path", lo=0.0, hi=20.0),
    Param("traj_radius", 50.0, "m", "Circle radius (> 0 turns right)", lo=-1e5, hi=1e5),
    Param("traj_depth_change", 10.0, "m", "Depth change along the reference (positive down)"),
    Param("traj_depth_time", 60.0, "s", "Duration of the depth change", lo=0.0, lo_open=True),
    Param("traj_leg_length", 100.0, "m", "Lawn-mower: length of a survey leg", lo=0.0, lo_open=True, hi=1e5),
    Param("traj_spacing", 20.0, "m", "Lawn-mower: distance between legs (turn radius = half of it)",
          lo=0.0, lo_open=True, hi=1e4),
    Param("traj_legs", 4, "", "Lawn-mower: number of legs", lo=1, hi=1000, kind="integer"),
]


def trajectory_from_params(p):
    """The reference a parameter set describes (TRAJECTORY_PARAMETERS)."""
    return make_trajectory(p["traj_type"], x0=p["traj_x0"], y0=p["traj_y0"], z0=p["traj_z0"],
                           heading0=p["traj_heading0"], speed=p["traj_speed"],
                           radius=p["traj_radius"], depth_change=p["traj_depth_change"],
                           depth_time=p["traj_depth_time"], leg_length=p["traj_leg_length"],
                           spacing=p["traj_spacing"], legs=p["traj_legs"])
