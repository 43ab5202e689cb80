"""Defaults shared by the MAVLink side and its CLI (plain Python: cheap to import).

The wrench axes and the default full-scale wrench of the NPS AUV (DESIGN §10 mapping,
see :mod:`.profiles`): N for X Y Z, N m for K M N. The default is above the steady
demand of the paper scenario (a few kN) so that 1/1000 of it, the MANUAL_CONTROL
resolution, is a small fraction of what the controller asks for.
"""

AXES = ("X", "Y", "Z", "K", "M", "N")
WRENCH_UNITS = ("N", "N", "N", "N.m", "N.m", "N.m")
DEFAULT_MAX_WRENCH = (20000.0, 20000.0, 20000.0, 10000.0, 20000.0, 10000.0)
