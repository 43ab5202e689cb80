"""ArduSub's vectored frame: thruster PWMs -> body wrench, for the SITL JSON physics.

The six-thruster "vectored" frame (BlueROV2 layout: four horizontal thrusters vectored
at 45 deg, two vertical ones). The motor factors are ArduPilot's: ``AP_Motors6DOF::
setup_motors``, case ``SUB_FRAME_VECTORED`` (libraries/AP_Motors/AP_Motors6DOF.cpp, as
found in the bluerobotics/ardupilot and ArduPilot/ardupilot repositories), columns
roll, pitch, yaw, throttle, forward, lateral:

====  ====  =====  ====  ========  =======  =======
motor roll  pitch  yaw   throttle  forward  lateral
====  ====  =====  ====  ========  =======  =======
1     0     0      +1    0         -1       +1
2     0     0      -1    0         -1       -1
3     0     0      -1    0         +1       +1
4     0     0      +1    0         +1       -1
5     +1    0      0     -1        0        0
6     -1    0      0     -1        0        0
====  ====  =====  ====  ========  =======  =======

The autopilot mixes its commands with these factors into a thrust per motor in [-1, 1]
and writes PWM = 1500 + 400 thrust. The physics side inverts that exactly as ArduPilot's
own submarine simulator does (libraries/SITL/SIM_Submarine.{h,cpp}: ``Thruster`` has
``linear = (forward, lateral, -throttle)`` and ``rotational = (roll, pitch, yaw)``;
output = (pwm - 1500) / 400 outside the ESC dead band 1475..1525 us and inside
1000..2000 us; thrust = output |output| T_max), giving the body wrench

    F = sum_i linear_i thrust_i,     M = sum_i rotational_i thrust_i r_mount.

So with these factors a positive motor-5/6 output pushes down (+Z, NED) and ArduSub's
"throttle up" drives them negative; the frame has no pitch authority (pitch column 0).
T_max and r_mount default to the NPS AUV scale (5 kN, 1 m) rather than a BlueROV's.
"""
from __future__ import annotations

import numpy as np

#: (roll, pitch, yaw, throttle, forward, lateral) per motor, SUB_FRAME_VECTORED.
VECTORED_FACTORS = np.array([
    [0.0, 0.0, 1.0, 0.0, -1.0, 1.0],
    [0.0, 0.0, -1.0, 0.0, -1.0, -1.0],
    [0.0, 0.0, -1.0, 0.0, 1.0, 1.0],
    [0.0, 0.0, 1.0, 0.0, 1.0, -1.0],
    [1.0, 0.0, 0.0, -1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0, -1.0, 0.0, 0.0],
])
DEAD_BAND_US = (1475, 1525)
VALID_PWM_US = (1000, 2000)


class VectoredFrame:
    """PWM -> body wrench [X Y Z K M N] (N, N m) of ArduSub's vectored frame.

    Parameters
    ----------
    max_thrust : float
        Thrust of one thruster at full output, N.
    mount_radius : float
        Moment arm of every thruster about the centre, m (SITL's thruster_mount_radius).
    curve : {"quadratic", "linear"}
        thrust = T_max out |out| (ArduPilot SITL's approximation) or T_max out.
    dead_band : bool
        Zero thrust inside 1475..1525 us, as SITL's ESC model.
    """

    def __init__(self, max_thrust: float = 5000.0, mount_radius: float = 1.0,
                 curve: str = "quadratic", dead_band: bool = True):
        if not max_thrust > 0.0:
            raise ValueError(f"max_thrust must be > 0 N, got {max_thrust!r}")
        if not mount_radius > 0.0:
            raise ValueError(f"mount_radius must be > 0 m, got {mount_radius!r}")
        if curve not in ("quadratic", "linear"):
            raise ValueError(f"curve must be 'quadratic' or 'linear', got {curve!r}")
        self.max_thrust, self.mount_radius = float(max_thrust), float(mount_radius)
        self.curve, self.dead_band = curve, bool(dead_band)
        f = VECTORED_FACTORS
        # Columns of the allocation matrix B (6 x motors): wrench = B thrust.
        linear = np.column_stack([f[:, 4], f[:, 5], -f[:, 3]]).T           # (3, n)
        rotational = f[:, 0:3].T * self.mount_radius                       # (3, n)
        self.B = np.vstack([linear, rotational])
        self.n_motors = f.shape[0]

    def outputs(self, pwm) -> np.ndarray:
        """Normalized motor outputs in [-1, 1] from the first ``n_motors`` PWMs (us)."""
        p = np.asarray(pwm[: self.n_motors], dtype=float)
        out = np.clip((p - 1500.0) / 400.0, -1.0, 1.0)
        valid = (p > VALID_PWM_US[0]) & (p < VALID_PWM_US[1])
        if self.dead_band:
            valid &= (p < DEAD_BAND_US[0]) | (p > DEAD_BAND_US[1])
        return np.where(valid, out, 0.0)

    def thrusts(self, pwm) -> np.ndarray:
        """Thrust of each motor, N."""
        out = self.outputs(pwm)
        shape = out * np.abs(out) if self.curve == "quadratic" else out
        return shape * self.max_thrust

    def wrench(self, pwm) -> np.ndarray:
        """Body wrench [X Y Z K M N] (N, N m) of the thrusters driven by ``pwm``."""
        return self.B @ self.thrusts(pwm)

    def pwm_for(self, roll=0.0, pitch=0.0, yaw=0.0, throttle=0.0, forward=0.0, lateral=0.0) -> np.ndarray:
        """The PWMs ArduSub's mixer writes for these normalized inputs (no saturation
        handling beyond the clip): 1500 + 400 clip(sum of factor x input). For tests and
        demos of the physics side without an autopilot."""
        cmd = np.array([roll, pitch, yaw, throttle, forward, lateral], dtype=float)
        thrust = np.clip(VECTORED_FACTORS @ cmd, -1.0, 1.0)
        return np.round(1500.0 + 400.0 * thrust).astype(int)
