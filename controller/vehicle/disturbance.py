"""Seeded sea-state disturbance: a band-limited generalized body force (DESIGN §4).

Each of the six axes is an independent first-order Gauss-Markov process
    d b/dt = -b / T_c + w,   stationary standard deviation sigma_i = level * SIGMA_UNIT_i,
sampled exactly at the communication step (b_{k+1} = a b_k + sqrt(1 - a^2) sigma xi_k,
a = exp(-h / T_c)) and held over the step, so the force is deterministic for a seed and a
step size. ``level = 0`` (the default) gives exactly zero force and draws no numbers.
"""
from __future__ import annotations

import math

import numpy as np

#: Standard deviation per unit level: [X Y Z] in N, [K M N] in N m.
#: Level 1 is a moderate sea for a 5.4 t, 5.3 m vehicle near the surface
#: (about 5 % of the hull's peak propulsive force per axis).
SIGMA_UNIT = (250.0, 250.0, 250.0, 50.0, 250.0, 250.0)


class GaussMarkovDisturbance:
    """Six independent first-order Gauss-Markov force channels with a seeded generator."""

    def __init__(self, level: float = 0.0, time_constant: float = 10.0, seed: int = 0):
        self.level = float(level)
        self.time_constant = float(time_constant)
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.value = [0.0] * 6
        self._started = False

    def step(self, h: float) -> list:
        """Advance by h seconds and return the force held over the next step."""
        if self.level <= 0.0:
            self.value = [0.0] * 6
            return self.value
        sig = [self.level * s for s in SIGMA_UNIT]
        if not self._started:
            # Start in the stationary distribution so there is no spin-up transient.
            xi = self.rng.standard_normal(6)
            self.value = [s * float(z) for s, z in zip(sig, xi)]
            self._started = True
            return self.value
        a = math.exp(-h / self.time_constant)
        b = math.sqrt(max(0.0, 1.0 - a * a))
        xi = self.rng.standard_normal(6)
        self.value = [a * v + b * s * float(z) for v, s, z in zip(self.value, sig, xi)]
        return self.value

    def get_state(self) -> dict:
        return {"value": list(self.value), "started": self._started,
                "rng": self.rng.bit_generator.state}

    def set_state(self, state: dict) -> None:
        self.value = [float(v) for v in state["value"]]
        self._started = bool(state["started"])
        self.rng.bit_generator.state = state["rng"]
